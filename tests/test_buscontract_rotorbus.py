"""The embedded software bus (python-can interface "rotorbus"): vcan semantics, loss reporting, lifetime."""

from __future__ import annotations

import json
import os
import signal
import socket
import stat
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest
from _bus_fixtures import bus_dir, finish, frame_path, python

from buscontract.busconfig import BusUnavailableError, open_bus, resolve_bus_config
from buscontract.rotorbus import CAN_ERR_CRTL, CAN_ERR_CRTL_RX_OVERFLOW, RotorBus

__all__ = ["bus_dir", "frame_path"]  # the fixtures are used by name
# every test runs on both frame paths (the pure-Python ring is the oracle of the compiled one)
pytestmark = pytest.mark.usefixtures("frame_path")


def frame(sender: int, seq: int) -> can.Message:
    """Deterministic mix: FD 64 bytes with BRS, extended, remote, short classic."""
    kind = seq % 4
    if kind == 0:
        return can.Message(arbitration_id=0x100 + sender, is_extended_id=False, is_fd=True,
                           bitrate_switch=True, data=bytes((seq + i) & 0xFF for i in range(64)))
    if kind == 1:
        return can.Message(arbitration_id=0x1ABC000 + seq, is_extended_id=True,
                           data=seq.to_bytes(4, "little") + bytes([sender] * 4))
    if kind == 2:
        return can.Message(arbitration_id=0x200 + sender, is_extended_id=False,
                           is_remote_frame=True, dlc=3)
    return can.Message(arbitration_id=0x300 + sender, is_extended_id=False,
                       data=bytes([sender, seq & 0xFF, seq >> 8])[: seq % 9])


def key(m: can.Message) -> tuple:
    return (m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.is_error_frame, m.is_fd,
            m.bitrate_switch, m.dlc, bytes(m.data))


def test_frames_reach_every_other_bus_not_the_sender(bus_dir: Path) -> None:
    """Oracle: vcan semantics — others receive, sender only with receive_own_messages."""
    a = RotorBus("sem")
    b = RotorBus("sem")
    c = RotorBus("sem", receive_own_messages=True)
    try:
        t0 = time.time()
        sent = [frame(1, i) for i in range(8)]
        for m in sent:
            a.send(m)
        for bus in (b, c):
            got = [bus.recv(2.0) for _ in sent]
            assert [key(m) for m in got] == [key(m) for m in sent]
            assert all(m.is_rx and m.channel == "sem" for m in got)
            stamps = [m.timestamp for m in got]
            assert stamps == sorted(stamps) and t0 - 0.01 <= stamps[0] <= time.time() + 0.01
        assert a.recv(0.05) is None  # not its own frames
        err = can.Message(arbitration_id=0x00000004, is_error_frame=True, dlc=8, data=bytes(8))
        c.send(err)
        own = c.recv(2.0)
        assert own is not None and not own.is_rx and own.is_error_frame and key(own) == key(err)
        for bus in (a, b):
            m = bus.recv(2.0)
            assert m is not None and m.is_rx and m.is_error_frame
    finally:
        for bus in (a, b, c):
            bus.shutdown()


def test_invalid_frames_refused_on_send(bus_dir: Path) -> None:
    """Oracle: CAN limits — classic <= 8 bytes, FD <= 64, 11-bit id <= 0x7FF."""
    with RotorBus("lim") as a:
        with pytest.raises(can.CanOperationError, match="classic CAN"):
            a.send(can.Message(arbitration_id=1, is_extended_id=False, data=bytes(12)))
        with pytest.raises(can.CanOperationError, match="CAN FD"):
            a.send(can.Message(arbitration_id=1, is_fd=True, data=bytes(65)))
        with pytest.raises(can.CanOperationError, match="out of range"):
            a.send(can.Message(arbitration_id=0x800, is_extended_id=False))


def test_software_filters_apply(bus_dir: Path) -> None:
    """Oracle: python-can filter semantics (id & mask)."""
    with RotorBus("flt") as a, RotorBus("flt", can_filters=[
            {"can_id": 0x123, "can_mask": 0x7FF, "extended": False}]) as b:
        a.send(can.Message(arbitration_id=0x100, is_extended_id=False))
        a.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=b"x"))
        got = b.recv(2.0)
        assert got is not None and got.arbitration_id == 0x123
        assert b.recv(0.05) is None


def test_ring_lives_while_used_and_goes_with_the_last_bus(bus_dir: Path) -> None:
    """Oracle: lifetime contract — ring file 0600 in a 0700 dir while used, removed by the last bus."""
    ring = bus_dir / "life.ring"
    assert not ring.exists()
    bus = RotorBus("life")
    assert stat.S_IMODE(os.stat(bus_dir).st_mode) == 0o700
    st = os.stat(ring)
    assert stat.S_ISREG(st.st_mode) and stat.S_IMODE(st.st_mode) == 0o600
    second = RotorBus("life")
    assert {"interface": "rotorbus", "channel": "life"} in can.detect_available_configs(interfaces=["rotorbus"])
    bus.shutdown()
    assert ring.exists()  # one bus still attached
    bus.shutdown()  # a second shutdown is harmless
    second.shutdown()
    assert not ring.exists()
    assert can.detect_available_configs(interfaces=["rotorbus"]) == []


def test_channel_outlives_the_process_that_opened_it(bus_dir: Path) -> None:
    """Oracle: vcan semantics — the device persists for the others when its first user exits."""
    child = python(
        "import sys; from buscontract.rotorbus import RotorBus\n"
        "b = RotorBus('keep'); print('up', flush=True); sys.stdin.readline(); b.shutdown()",
        stdin=subprocess.PIPE,
    )
    assert child.stdout.readline().strip() == "up"
    b = RotorBus("keep")
    child.stdin.write("bye\n")
    child.stdin.flush()
    finish(child)
    assert child.returncode == 0
    try:
        with RotorBus("keep") as c:
            b.send(can.Message(arbitration_id=0x42, is_extended_id=False, data=b"ok"))
            got = c.recv(2.0)
            assert got is not None and bytes(got.data) == b"ok"
    finally:
        b.shutdown()
    assert not (bus_dir / "keep.ring").exists()


def test_a_killed_process_leaves_nothing_that_blocks_the_channel(bus_dir: Path) -> None:
    """Oracle: crash safety — after SIGKILL mid-run the channel works and its leftover ring is removed.

    The child holds the ring (and may hold the writer lock) when it dies; the kernel drops its
    locks, so the next bus of the directory finds the ring unheld and replaces it.
    """
    child = python(
        "import can\nfrom buscontract.rotorbus import RotorBus\n"
        "b = RotorBus('crash'); print('up', flush=True)\n"
        "while True: b.send(can.Message(arbitration_id=1, is_extended_id=False, data=b'x'))",
    )
    assert child.stdout.readline().strip() == "up"
    time.sleep(0.2)
    child.kill()
    finish(child)
    assert (bus_dir / "crash.ring").exists()  # left by the dead process, held by nobody
    with RotorBus("crash") as a, RotorBus("crash") as b:
        assert b.recv(0.05) is None  # a fresh ring: nothing of the dead sender's
        a.send(can.Message(arbitration_id=7, is_extended_id=False))
        got = b.recv(2.0)
        assert got is not None and got.arbitration_id == 7
    assert not (bus_dir / "crash.ring").exists()
    child = python("from buscontract.rotorbus import RotorBus\nimport os\nb = RotorBus('other'); os._exit(0)")
    finish(child)
    assert (bus_dir / "other.ring").exists()
    RotorBus("third").shutdown()  # any bus of the directory prunes the rings nobody holds
    assert not (bus_dir / "other.ring").exists()


def test_a_writer_killed_holding_the_writers_lock_does_not_block_the_channel(bus_dir: Path) -> None:
    """Oracle: crash safety of the ring's robust writers' lock -- a writer SIGKILLed mid-frame (lock held,
    its slot marked invalid and half written, the counter not advanced) costs nothing: the next append
    takes the lock over, overwrites that slot, and readers see exactly the frames that were published."""
    import threading

    child = python(
        "import os, signal, can\nfrom buscontract import ring\nfrom buscontract.rotorbus import RotorBus\n"
        "b = RotorBus('dead'); b.send(can.Message(arbitration_id=1, is_extended_id=False, data=b'a'))\n"
        "rg = b._ring; rg._lock_writers(); seq = rg._words[ring._WRITE_WORD]\n"
        "off = ring.HEADER_SIZE + (seq % rg.slots) * ring.SLOT_SIZE\n"
        "rg._words[off >> 3] = ring._INVALID; rg._mm[off + 8:off + 40] = b'half a frame of a dying writer!!'\n"
        "print('holding', flush=True); os.kill(os.getpid(), signal.SIGKILL)",
    )
    with RotorBus("dead") as a, RotorBus("dead") as r:
        assert child.stdout.readline().strip() == "holding"
        finish(child)
        assert child.returncode == -signal.SIGKILL
        done = threading.Event()

        def send() -> None:
            a.send(can.Message(arbitration_id=2, is_extended_id=False, data=b"after"))
            done.set()

        threading.Thread(target=send, daemon=True).start()
        assert done.wait(5.0), "the dead writer's lock blocks the channel"
        got = [r.recv(2.0), r.recv(2.0)]
        assert [(m.arbitration_id, bytes(m.data)) for m in got] == [(1, b"a"), (2, b"after")]
        assert r.recv(0.05) is None and r.frames_lost == 0


def test_refuses_a_non_private_directory(bus_dir: Path) -> None:
    """Oracle: security requirement — the socket directory must be mode 0700 and ours."""
    bus_dir.mkdir(mode=0o700, exist_ok=True)
    os.chmod(bus_dir, 0o755)
    with pytest.raises(can.CanInitializationError, match="needs 700"):
        RotorBus("x")
    os.chmod(bus_dir, 0o700)
    with pytest.raises(can.CanInitializationError, match="invalid"):
        RotorBus("../escape")


def test_late_reader_within_a_ring_loses_nothing_and_does_not_stall_the_sender(bus_dir: Path) -> None:
    """Oracle: 'none lost' up to the ring's size — 30000 frames kept for a reader that starts late."""
    n = 30000
    with RotorBus("slow") as a, RotorBus("slow") as b, RotorBus("slow"):
        t0 = time.monotonic()
        for i in range(n):
            a.send(can.Message(arbitration_id=0x10, is_extended_id=False,
                               data=i.to_bytes(4, "little")))
        assert time.monotonic() - t0 < 15.0
        got = [int.from_bytes(b.recv(5.0).data, "little") for _ in range(n)]
        assert got == list(range(n))
        assert b.frames_lost == 0 and b.recv(0.0) is None


def test_reader_a_ring_behind_gets_an_overflow_error_frame_and_the_exact_count(bus_dir: Path) -> None:
    """Oracle: counting — frames 0..n-1 sent into a ring of s slots; the reader gets an RX-overflow
    error frame, ``frames_lost`` equals the sequence numbers it never saw, the rest arrive in order."""
    slots, n = 64, 200
    with RotorBus("ovf", ring_slots=slots) as a, RotorBus("ovf") as b:
        for i in range(n):
            a.send(can.Message(arbitration_id=0x10, is_extended_id=False, data=i.to_bytes(4, "little")))
        err = b.recv(1.0)
        assert err is not None and err.is_error_frame and err.arbitration_id == CAN_ERR_CRTL
        assert err.data[1] == CAN_ERR_CRTL_RX_OVERFLOW
        rest = []
        while (m := b.recv(0.05)) is not None:
            rest.append(int.from_bytes(m.data, "little"))
        assert rest == list(range(rest[0], n)) and len(rest) <= slots
        assert b.frames_lost == rest[0] > 0
        a.send(can.Message(arbitration_id=0x11, is_extended_id=False))  # back in step: no new loss
        assert b.recv(1.0).arbitration_id == 0x11 and b.frames_lost == rest[0]
    with pytest.raises(can.CanInitializationError, match=r"ring_slots must be in \[16, 4194304\]"):
        RotorBus("ovf", ring_slots=8)


CHILD = r"""
import json, sys
from buscontract.rotorbus import CAN_ERR_CRTL, CAN_ERR_CRTL_RX_OVERFLOW, RotorBus
from test_buscontract_rotorbus import frame, key
me, n = int(sys.argv[1]), int(sys.argv[2])
bus = RotorBus("three")
print(json.dumps({"up": True}), flush=True)
sys.stdin.readline()
for i in range(n):
    bus.send(frame(me, i))
got = {}
for _ in range(2 * n):
    m = bus.recv(20.0)
    if m is None:
        break
    sender = m.arbitration_id & 0xF if not m.is_extended_id else m.data[4]
    got.setdefault(str(sender), []).append(list(map(str, key(m))))
bus.shutdown()
print(json.dumps(got), flush=True)
"""


def test_three_processes_every_frame_in_order_none_lost(bus_dir: Path) -> None:
    """Oracle: each process receives exactly the other two's frame sequences, FD 64 included."""
    n = 1500
    kids = [python(CHILD, str(i), str(n), stdin=subprocess.PIPE) for i in (1, 2, 3)]
    try:
        assert all(json.loads(k.stdout.readline())["up"] for k in kids)
        for k in kids:
            k.stdin.write("go\n")
            k.stdin.flush()
        results = [json.loads(finish(k, 60.0)[0]) for k in kids]
    finally:
        for k in kids:
            if k.poll() is None:
                k.kill()
                k.communicate()
    expected = {s: [list(map(str, key(frame(s, i)))) for i in range(n)] for s in (1, 2, 3)}
    for me, got in zip((1, 2, 3), results, strict=True):
        assert sorted(got) == sorted(str(s) for s in (1, 2, 3) if s != me)
        for s in (1, 2, 3):
            if s != me:
                assert got[str(s)] == expected[s], f"process {me}: frames of {s} differ"
    assert all(k.returncode == 0 for k in kids)


def test_python_can_config_env_and_file(bus_dir: Path, tmp_path: Path,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """Oracle: python-can config resolution — env vars, ~/can.conf sections, our default."""
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    assert resolve_bus_config() == {"interface": "rotorbus", "channel": "rotor"}
    (home / "can.conf").write_text("[default]\ninterface = rotorbus\nchannel = fromfile\n"
                                   "[rig]\ninterface = rotorbus\nchannel = rig1\n")
    with can.Bus() as b1, can.Bus(config_context="rig") as b2:
        assert isinstance(b1, RotorBus) and b1.channel == "fromfile"
        assert isinstance(b2, RotorBus) and b2.channel == "rig1"
    monkeypatch.setenv("CAN_INTERFACE", "rotorbus")
    monkeypatch.setenv("CAN_CHANNEL", "fromenv")
    with can.Bus() as b3, open_bus() as b4:
        assert b3.channel == "fromenv" and b4.channel == "fromenv"
        b3.send(can.Message(arbitration_id=1, is_extended_id=False))
        assert b4.recv(2.0) is not None


def test_python_can_logger_and_player_clis(bus_dir: Path, tmp_path: Path) -> None:
    """Oracle: python-can CLIs — can.logger records our frames, can.player replays them."""
    log = tmp_path / "trace.blf"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    logger = subprocess.Popen(
        [sys.executable, "-m", "can.logger", "-i", "rotorbus", "-c", "cli", "-f", str(log)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = logger.stdout.readline()
        assert "Connected to RotorBus" in line, line + logger.stderr.read()
        sent = [frame(5, i) for i in range(8)]
        with RotorBus("cli") as bus:
            for m in sent:
                bus.send(m)
            time.sleep(1.5)  # the logger drains the ring; on a loaded machine that takes a while
        logger.send_signal(signal.SIGINT)
        finish(logger, 60.0)
    finally:
        if logger.poll() is None:
            logger.kill()
            logger.communicate()
    recorded = list(can.LogReader(str(log)))
    assert [key(m) for m in recorded] == [key(m) for m in sent]
    with RotorBus("cli2") as rx:
        player = subprocess.Popen(
            [sys.executable, "-m", "can.player", "-i", "rotorbus", "-c", "cli2", str(log)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        finish(player)
        assert player.returncode == 0
        got = [rx.recv(2.0) for _ in sent]
    assert [key(m) for m in got if m is not None] == [key(m) for m in sent]


def _af_can_reason() -> str | None:
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except (OSError, AttributeError) as exc:
        return f"kernel has no AF_CAN ({exc})"
    s.close()
    if not os.path.exists("/sys/class/net/vcan0"):
        return "vcan0 missing: modprobe vcan; ip link add dev vcan0 type vcan; " \
               "ip link set vcan0 mtu 72 up"
    return None


@pytest.mark.skipif(_af_can_reason() is not None, reason=str(_af_can_reason()))
def test_socketcan_vcan0_fd_roundtrip() -> None:
    """Oracle: SocketCAN vcan semantics through python-can's own socketcan interface."""
    with open_bus("socketcan", "vcan0") as a, open_bus("socketcan", "vcan0") as b:
        m = frame(1, 0)
        a.send(m)
        got = b.recv(2.0)
        assert got is not None and key(got) == key(m)


@pytest.mark.skipif(_af_can_reason() is None, reason="this machine has SocketCAN")
def test_socketcan_without_af_can_gives_a_clear_error() -> None:
    """Oracle: facts.md — AF_CAN fails with errno 97; we must name it and the fallback."""
    with pytest.raises(BusUnavailableError, match="rotorbus"):
        open_bus("socketcan", "vcan0")


def test_busy_poll_delivers_like_sleeping_and_respects_timeouts(bus_dir: Path) -> None:
    """Oracle: vcan semantics are unchanged by spinning; recv(timeout) still returns None on time."""
    with RotorBus("spin") as a, RotorBus("spin", busy_poll_us=100_000) as b:
        assert b.busy_poll_s == pytest.approx(0.1)
        sent = [frame(1, i) for i in range(40)]
        for m in sent:
            a.send(m)
        got = [b.recv(2.0) for _ in sent]
        assert [key(m) for m in got] == [key(m) for m in sent]
        for timeout in (0.02, 0.05):  # the spin counts against the timeout, it does not add to it
            t0 = time.monotonic()
            assert b.recv(timeout) is None
            assert timeout <= time.monotonic() - t0 < 1.5 * timeout
        assert b.recv(0.0) is None


def test_busy_poll_bad_values_are_refused_with_the_range(bus_dir: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    """A user's mistake (argument or environment) names the parameter and its allowed range."""
    with pytest.raises(can.CanInitializationError, match=r"busy_poll_us must be in \[0, 100000\] us"):
        RotorBus("bad", busy_poll_us=-1)
    monkeypatch.setenv("ROTORBUS_BUSY_POLL_US", "fast")
    with pytest.raises(can.CanInitializationError, match=r"\$ROTORBUS_BUSY_POLL_US must be a number"):
        RotorBus("bad")
    monkeypatch.setenv("ROTORBUS_BUSY_POLL_US", "250")
    with RotorBus("bad") as bus:
        assert bus.busy_poll_s == pytest.approx(250e-6)


def test_busy_poll_budget_needs_a_cpu_per_spinner_beyond_the_other_runnable_tasks() -> None:
    """Oracle: the rule itself — spin iff cpus >= spinners + other runnable tasks; never 3 spinners on 2."""
    from buscontract.affinity import busy_poll_budget_us, runnable_others

    assert busy_poll_budget_us(200.0, 2, cpus=2, others=0) == 200.0
    assert busy_poll_budget_us(200.0, 2, cpus=2, others=1) == 0.0  # one core busy with another job
    assert busy_poll_budget_us(200.0, 3, cpus=2, others=0) == 0.0
    assert busy_poll_budget_us(200.0, 2, cpus=1, others=0) == 0.0
    assert busy_poll_budget_us(200.0, 2, cpus=8, others=5) == 200.0
    assert runnable_others() >= 0
    with pytest.raises(ValueError, match="spinners must be at least 1"):
        busy_poll_budget_us(200.0, 0)


def test_without_the_extension_the_bus_takes_the_python_path_and_says_why(bus_dir: Path) -> None:
    """Oracle: the fallback rule -- no compiled module: auto gives the Python path (with the reason),
    'compiled' refuses to open naming it, and the endpoints take the generic path."""
    child = python(
        "import os, sys\nsys.modules['buscontract._fastpath'] = None  # as if it were not built\n"
        "import can\nfrom buscontract import fastpath\nfrom buscontract.rotorbus import RotorBus\n"
        "from buscontract.endpoint import Endpoint\n"
        "print(fastpath.unavailable())\nos.environ.pop('ROTORBUS_FRAME_PATH', None)\n"
        "with RotorBus('fallback') as b:\n"
        "    print(b.frame_path, b.frames_native, Endpoint(b, 'CTRL').frame_path, b.frame_path_reason)\n"
        "os.environ['ROTORBUS_FRAME_PATH'] = 'compiled'\n"
        "try:\n    RotorBus('fallback')\nexcept can.CanInitializationError as exc:\n    print('refused:', exc)\n",
    )
    out, err = finish(child)
    lines = out.splitlines()
    assert child.returncode == 0, err
    assert lines[0].startswith("the C extension buscontract._fastpath is not built")
    assert lines[1].startswith("python False python the C extension")
    assert lines[2].startswith("refused: the compiled frame path was asked for but the C extension")


def test_a_bad_frame_path_is_refused_with_the_choices(bus_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(can.CanInitializationError, match=r"frame_path must be one of auto, python, compiled"):
        RotorBus("fp", frame_path="fast")
    monkeypatch.setenv("ROTORBUS_FRAME_PATH", "C")
    with pytest.raises(can.CanInitializationError, match=r"\$ROTORBUS_FRAME_PATH must be one of"):
        RotorBus("fp")


def test_spin_duty_bounds_the_busy_poll_and_bad_values_are_refused(bus_dir: Path,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """Oracle: the duty cycle rule -- duty 0 never spins (the compiled port counts its spins), duty 1 spins
    for the busy-poll; both still return on time; a bad duty names its range."""
    with RotorBus("duty", busy_poll_us=20_000, spin_duty=0.0) as a, \
            RotorBus("duty", busy_poll_us=20_000, spin_duty=1.0) as b:
        assert (a.spin_duty, b.spin_duty) == (0.0, 1.0)
        for bus in (a, b):
            t0 = time.monotonic()
            assert bus.recv(0.05) is None and 0.05 <= time.monotonic() - t0 < 0.5
        if a.frame_port is not None:
            assert a.frame_port.stats()["spins"] == 0 and b.frame_port.stats()["spins"] >= 1
            assert b.frame_port.stats()["spin_s"] >= 0.015
    with pytest.raises(can.CanInitializationError, match=r"spin_duty must be in \[0, 1"):
        RotorBus("duty", spin_duty=1.5)
    monkeypatch.setenv("ROTORBUS_SPIN_DUTY", "half")
    with pytest.raises(can.CanInitializationError, match=r"\$ROTORBUS_SPIN_DUTY must be a fraction"):
        RotorBus("duty")
    monkeypatch.setenv("ROTORBUS_SPIN_DUTY", "0.25")
    with RotorBus("duty") as c:
        assert c.spin_duty == 0.25
