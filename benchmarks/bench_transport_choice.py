"""Raw wake-up mechanisms for a hub-less bus, compared by a two-process ping-pong.

Usage::

    python benchmarks/bench_transport_choice.py [--rounds 20000] [--repeats 5]

Each row is one candidate transport for the embedded bus: a 96-byte frame goes from process A
to process B and back, ``--rounds`` times; the figure is the median round trip over
``--repeats`` runs (and the median of the per-run 99th percentiles). Candidates:

- ``hub (stream)``: today's transport, A -> hub -> B -> hub -> A over UNIX stream sockets;
- ``dgram``: each endpoint binds a UNIX datagram socket, a send is one ``sendto`` per peer;
- ``shm ring + futex``: one shared-memory ring per channel, the reader sleeps on a futex on
  the ring's write counter, the writer wakes it after each frame.

Each runs sleeping (blocking receive) and spinning (non-blocking polls with ``sched_yield``
for up to 200 us, then sleeping, as the bus does), and unpinned or with both processes
pinned to one CPU (not spinning there: a spinner on the CPU of the process it waits for only
delays it). Only the standard library is used, so the
figures are the mechanisms' own cost, not the bus classes'.
"""

from __future__ import annotations

import argparse
import ctypes
import mmap
import os
import socket
import statistics
import struct
import sys
import tempfile
import time
from pathlib import Path

FRAME = bytes(96)
SPIN_S = 200e-6
_SYS_FUTEX = 202  # x86-64
_FUTEX_WAIT, _FUTEX_WAKE = 0, 1
_libc = ctypes.CDLL(None, use_errno=True)
_libc.syscall.restype = ctypes.c_long


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _pin(cpu: int | None) -> None:
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})


# ---------------------------------------------------------------- datagram sockets
def dgram_side(d: Path, me: str, peer: str, rounds: int, first: bool, spin: bool) -> list[float]:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(str(d / me))
    target = str(d / peer)
    while not os.path.exists(target):
        time.sleep(0.001)
    time.sleep(0.05)
    lat = []

    def recv() -> None:
        if spin:
            end = time.perf_counter() + SPIN_S
            while time.perf_counter() < end:
                try:
                    s.recv(256, socket.MSG_DONTWAIT)
                    return
                except BlockingIOError:
                    os.sched_yield()
        s.recv(256)

    for _ in range(rounds):
        if first:
            t0 = time.perf_counter()
            s.sendto(FRAME, target)
            recv()
            lat.append(time.perf_counter() - t0)
        else:
            recv()
            s.sendto(FRAME, target)
    s.close()
    return lat


# ---------------------------------------------------------------- hub (stream sockets)
def hub_main(path: Path) -> None:
    lst = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    lst.bind(str(path))
    lst.listen(2)
    a, _ = lst.accept()
    b, _ = lst.accept()
    import select

    p = select.poll()
    p.register(a.fileno(), select.POLLIN)
    p.register(b.fileno(), select.POLLIN)
    peers = {a.fileno(): b, b.fileno(): a}
    socks = {a.fileno(): a, b.fileno(): b}
    while True:
        for fd, _ev in p.poll():
            data = socks[fd].recv(65536)
            if not data:
                return
            peers[fd].sendall(data)


def hub_side(path: Path, rounds: int, first: bool, spin: bool) -> list[float]:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    while True:
        try:
            s.connect(str(path))
            break
        except OSError:
            time.sleep(0.001)
    time.sleep(0.1)
    lat = []

    def recv() -> None:
        got = 0
        end = time.perf_counter() + SPIN_S
        while got < len(FRAME):
            if spin and time.perf_counter() < end:
                try:
                    got += len(s.recv(len(FRAME) - got, socket.MSG_DONTWAIT))
                except BlockingIOError:
                    os.sched_yield()
            else:
                got += len(s.recv(len(FRAME) - got))

    for _ in range(rounds):
        if first:
            t0 = time.perf_counter()
            s.sendall(FRAME)
            recv()
            lat.append(time.perf_counter() - t0)
        else:
            recv()
            s.sendall(FRAME)
    s.close()
    return lat


# ---------------------------------------------------------------- shared-memory ring
def shm_side(path: Path, rounds: int, first: bool, spin: bool) -> list[float]:
    """Two 'rings' of one slot each: counter word (u32 futex) + payload; enough for ping-pong."""
    fd = os.open(path, os.O_RDWR)
    mm = mmap.mmap(fd, 4096)
    base = ctypes.addressof(ctypes.c_char.from_buffer(mm))
    mine, theirs = (0, 256) if first else (256, 0)
    seen = 0
    lat = []
    unpack = struct.Struct("<I").unpack_from
    pack = struct.Struct("<I").pack_into
    sent = 0

    def send() -> None:
        nonlocal sent
        mm[mine + 8: mine + 8 + len(FRAME)] = FRAME
        sent += 1
        pack(mm, mine, sent)
        _libc.syscall(_SYS_FUTEX, ctypes.c_void_p(base + mine), _FUTEX_WAKE, 1, None, None, 0)

    def recv() -> None:
        nonlocal seen
        end = time.perf_counter() + SPIN_S if spin else 0.0
        while True:
            v = unpack(mm, theirs)[0]
            if v != seen:
                bytes(mm[theirs + 8: theirs + 8 + len(FRAME)])
                seen = v
                return
            if time.perf_counter() < end:
                os.sched_yield()
            else:
                _libc.syscall(_SYS_FUTEX, ctypes.c_void_p(base + theirs), _FUTEX_WAIT, v, None, None, 0)

    time.sleep(0.1)
    for _ in range(rounds):
        if first:
            t0 = time.perf_counter()
            send()
            recv()
            lat.append(time.perf_counter() - t0)
        else:
            recv()
            send()
    return lat


def run_pair(kind: str, rounds: int, spin: bool, cpu: int | None) -> tuple[float, float]:
    d = Path(tempfile.mkdtemp(prefix="rb-choice-"))
    hub_pid = None
    if kind == "shm":
        (d / "ring").write_bytes(bytes(4096))
    if kind == "hub":
        hub_pid = os.fork()
        if hub_pid == 0:
            _pin(cpu)
            hub_main(d / "hub")
            os._exit(0)
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        _pin(cpu)
        os.close(r)
        if kind == "dgram":
            dgram_side(d, "b", "a", rounds, False, spin)
        elif kind == "hub":
            hub_side(d / "hub", rounds, False, spin)
        else:
            shm_side(d / "ring", rounds, False, spin)
        os._exit(0)
    os.close(w)
    _pin(cpu)
    if kind == "dgram":
        lat = dgram_side(d, "a", "b", rounds, True, spin)
    elif kind == "hub":
        lat = hub_side(d / "hub", rounds, True, spin)
    else:
        lat = shm_side(d / "ring", rounds, True, spin)
    os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))
    os.waitpid(pid, 0)
    if hub_pid is not None:
        os.waitpid(hub_pid, 0)
    for p in d.iterdir():
        p.unlink()
    d.rmdir()
    lat.sort()
    return statistics.median(lat), lat[int(0.99 * len(lat))]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--only", choices=("hub", "dgram", "shm"), help="measure one candidate")
    args = ap.parse_args()
    print(f"{os.cpu_count()} CPUs, 1-min load {os.getloadavg()[0]:.2f} at start")
    print("| transport | wait | CPUs | RT median [us] | RT p99 [us] |")
    print("|---|---|---|---:|---:|")
    for kind, label in (("hub", "hub (stream)"), ("dgram", "dgram"), ("shm", "shm ring + futex")):
        if args.only and kind != args.only:
            continue
        for spin in (False, True):
            for cpu in (None, max(os.sched_getaffinity(0))):
                if spin and cpu is not None:
                    continue  # two spinners on one CPU only measure the scheduler's time slice
                res = [run_pair(kind, args.rounds, spin, cpu) for _ in range(args.repeats)]
                med = statistics.median(x[0] for x in res) * 1e6
                p99 = statistics.median(x[1] for x in res) * 1e6
                print(f"| {label} | {'spin' if spin else 'sleep'} | {'1 (pinned)' if cpu is not None else 'any'}"
                      f" | {med:.1f} | {p99:.1f} |", flush=True)
    print(f"1-min load {os.getloadavg()[0]:.2f} at end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
