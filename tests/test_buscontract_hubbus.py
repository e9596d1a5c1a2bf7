"""The embedded software bus (python-can interface "rotorbus"): vcan semantics and lifetime."""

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
from _bus_fixtures import GRACE, bus_dir, finish, process_gone, python, wait_gone

from buscontract.busconfig import BusUnavailableError, open_bus, resolve_bus_config
from buscontract.hubbus import HubBus

__all__ = ["bus_dir"]  # the fixture is used by name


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
    a = HubBus("sem")
    b = HubBus("sem")
    c = HubBus("sem", receive_own_messages=True)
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
    with HubBus("lim") as a:
        with pytest.raises(can.CanOperationError, match="classic CAN"):
            a.send(can.Message(arbitration_id=1, is_extended_id=False, data=bytes(12)))
        with pytest.raises(can.CanOperationError, match="CAN FD"):
            a.send(can.Message(arbitration_id=1, is_fd=True, data=bytes(65)))
        with pytest.raises(can.CanOperationError, match="out of range"):
            a.send(can.Message(arbitration_id=0x800, is_extended_id=False))


def test_software_filters_apply(bus_dir: Path) -> None:
    """Oracle: python-can filter semantics (id & mask)."""
    with HubBus("flt") as a, HubBus("flt", can_filters=[
            {"can_id": 0x123, "can_mask": 0x7FF, "extended": False}]) as b:
        a.send(can.Message(arbitration_id=0x100, is_extended_id=False))
        a.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=b"x"))
        got = b.recv(2.0)
        assert got is not None and got.arbitration_id == 0x123
        assert b.recv(0.05) is None


def test_hub_starts_on_demand_and_cleans_up(bus_dir: Path) -> None:
    """Oracle: lifetime contract — socket 0600 in a 0700 dir while used, removed after grace."""
    sock = bus_dir / "life.sock"
    assert not sock.exists()
    bus = HubBus("life")
    pid = bus.hub_pid
    assert pid != os.getpid() and not process_gone(pid)
    assert stat.S_IMODE(os.stat(bus_dir).st_mode) == 0o700
    st = os.stat(sock)
    assert stat.S_ISSOCK(st.st_mode) and stat.S_IMODE(st.st_mode) & 0o077 == 0
    second = HubBus("life")
    assert second.hub_pid == pid
    bus.shutdown()
    time.sleep(GRACE * 2)
    assert sock.exists() and not process_gone(pid)  # one client still connected
    second.shutdown()
    assert wait_gone(pid), "hub did not exit after its last client left"
    assert not sock.exists()


def test_channel_outlives_the_process_that_started_the_hub(bus_dir: Path) -> None:
    """Oracle: vcan semantics — the device persists for the others when its first user exits."""
    child = python(
        "import sys; from buscontract.hubbus import HubBus\n"
        "b = HubBus('keep'); print(b.hub_pid, flush=True); sys.stdin.readline(); b.shutdown()",
        stdin=subprocess.PIPE,
    )
    hub_pid = int(child.stdout.readline())
    b = HubBus("keep")
    child.stdin.write("bye\n")
    child.stdin.flush()
    finish(child)
    assert child.returncode == 0
    time.sleep(GRACE * 2)
    try:
        assert b.hub_pid == hub_pid and not process_gone(hub_pid)
        with HubBus("keep") as c:
            b.send(can.Message(arbitration_id=0x42, is_extended_id=False, data=b"ok"))
            got = c.recv(2.0)
            assert got is not None and bytes(got.data) == b"ok"
    finally:
        b.shutdown()
    assert wait_gone(hub_pid)


def test_stale_socket_is_replaced(bus_dir: Path) -> None:
    """Oracle: a socket file without a listening hub (crashed hub) must not block the channel."""
    bus_dir.mkdir(mode=0o700, exist_ok=True)
    stale = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    stale.bind(str(bus_dir / "stale.sock"))
    stale.close()
    with HubBus("stale") as a, HubBus("stale") as b:
        a.send(can.Message(arbitration_id=7, is_extended_id=False))
        assert b.recv(2.0) is not None
        pid = a.hub_pid
    assert wait_gone(pid)


def test_refuses_a_non_private_directory(bus_dir: Path) -> None:
    """Oracle: security requirement — the socket directory must be mode 0700 and ours."""
    bus_dir.mkdir(mode=0o700, exist_ok=True)
    os.chmod(bus_dir, 0o755)
    with pytest.raises(can.CanInitializationError, match="needs 700"):
        HubBus("x")
    os.chmod(bus_dir, 0o700)
    with pytest.raises(can.CanInitializationError, match="invalid"):
        HubBus("../escape")


def test_slow_reader_loses_nothing_and_does_not_stall_the_sender(bus_dir: Path) -> None:
    """Oracle: 'none lost' — 30000 frames buffered for a reader that starts late, in order."""
    n = 30000
    with HubBus("slow") as a, HubBus("slow") as b, HubBus("slow"):
        t0 = time.monotonic()
        for i in range(n):
            a.send(can.Message(arbitration_id=0x10, is_extended_id=False,
                               data=i.to_bytes(4, "little")))
        assert time.monotonic() - t0 < 15.0
        got = [int.from_bytes(b.recv(5.0).data, "little") for _ in range(n)]
        assert got == list(range(n))


CHILD = r"""
import json, sys
from buscontract.hubbus import HubBus
from test_buscontract_hubbus import frame, key
me, n = int(sys.argv[1]), int(sys.argv[2])
bus = HubBus("three")
print(json.dumps({"hub": bus.hub_pid}), flush=True)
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
        hubs = {json.loads(k.stdout.readline())["hub"] for k in kids}
        assert len(hubs) == 1, "all processes must share one hub"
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
    assert wait_gone(hubs.pop())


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
        assert isinstance(b1, HubBus) and b1.channel == "fromfile"
        assert isinstance(b2, HubBus) and b2.channel == "rig1"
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
        assert "Connected to HubBus" in line, line + logger.stderr.read()
        sent = [frame(5, i) for i in range(8)]
        with HubBus("cli") as bus:
            for m in sent:
                bus.send(m)
            time.sleep(0.3)
        logger.send_signal(signal.SIGINT)
        finish(logger)
    finally:
        if logger.poll() is None:
            logger.kill()
            logger.communicate()
    recorded = list(can.LogReader(str(log)))
    assert [key(m) for m in recorded] == [key(m) for m in sent]
    with HubBus("cli2") as rx:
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
    with HubBus("spin") as a, HubBus("spin", busy_poll_us=100_000) as b:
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
        HubBus("bad", busy_poll_us=-1)
    monkeypatch.setenv("ROTORBUS_BUSY_POLL_US", "fast")
    with pytest.raises(can.CanInitializationError, match=r"\$ROTORBUS_BUSY_POLL_US must be a number"):
        HubBus("bad")
    monkeypatch.setenv("ROTORBUS_BUSY_POLL_US", "250")
    with HubBus("bad") as bus:
        assert bus.busy_poll_s == pytest.approx(250e-6)
