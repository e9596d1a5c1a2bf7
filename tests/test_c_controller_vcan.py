"""The C example controller on real SocketCAN (vcan0): the conformance check and the built-in's answers.

Runs only where the kernel has CAN and vcan0 is up with CAN FD (mtu 72), i.e. inside ``make test-vcan``'s
virtual machine (which also runs ``rotor-cosim run --external-controller`` against the C controller and holds
it to the built-in controller's run bit for bit: tools/vcan/vm_checks.py); elsewhere every test skips with the
reason. Oracles: cosim.conformance's contract checks (``rotor-cosim check-controller``), and the built-in
controller (``rotor-cosim controller --bus socketcan:vcan0``) driven through the same scripted sequence
(tests/_controller_drive.py), whose commands the C controller must give bit for bit.

Timeouts are generous: under software emulation Python takes tens of seconds, once over 120 s, to start a
controller, and a loaded emulated machine stalls for seconds. So the watchdog (which the sequence trips once
on purpose) is 5 s and the master heartbeat timeout 300 s: a stall must not trip either, or the two
controllers' answers would differ by the time of day instead of by their code.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from cosim.conformance.registry import ORDER
from tests import _controller_drive as drive
from tests._c_build import controller_binary, have_gcc

IFNAME = "vcan0"
STARTUP_S, REPLY_S, WATCHDOG_S, HEARTBEAT_S = 600.0, 30.0, 5.0, 300.0
CONTROLLER_ARGS = drive.controller_args(WATCHDOG_S, HEARTBEAT_S)


def _vcan_reason() -> str | None:
    """None when vcan0 can carry CAN FD frames here, else why not."""
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no AF_CAN"
    try:
        with socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW) as s:
            s.bind((IFNAME,))
    except OSError as exc:
        return f"no SocketCAN {IFNAME} here ({exc.strerror}); runs in `make test-vcan`"
    mtu = Path(f"/sys/class/net/{IFNAME}/mtu")
    if mtu.exists() and mtu.read_text().strip() != "72":
        return f"{IFNAME} has mtu {mtu.read_text().strip()}, CAN FD needs 72"
    return None


_REASON = _vcan_reason() or (None if have_gcc() else "needs gcc and make")
pytestmark = pytest.mark.skipif(_REASON is not None, reason=_REASON or "")


def _open_vcan():
    from buscontract.busconfig import open_bus

    return open_bus("socketcan", IFNAME)


def _start_c(*extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen([str(controller_binary()), "--bus", f"socketcan:{IFNAME}", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(proc: subprocess.Popen[str]) -> tuple[int, dict | None, str]:
    """Wait for a controller to end by itself (it ends on PlantStatus STOP): (exit code, statistics, stderr)."""
    try:
        out, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    lines = out.strip().splitlines()
    return proc.returncode, json.loads(lines[-1]) if lines and lines[-1].startswith("{") else None, err


def test_c_controller_passes_every_check_on_vcan(capsys):
    from cosim.cli import main  # imported before the controller starts: it takes seconds under emulation

    proc = _start_c(*CONTROLLER_ARGS)
    try:
        code = main(["check-controller", "--bus", f"socketcan:{IFNAME}", "--gamma", str(drive.GAMMA),
                     "--force-limit", str(drive.FMAX), "--delay-samples", str(drive.DELAY),
                     "--sample-rate", str(drive.RATE), "--watchdog-timeout", str(WATCHDOG_S),
                     "--session", str(drive.SESSION), "--startup-timeout", str(STARTUP_S),
                     "--reply-timeout", str(REPLY_S), "--command-timeout", "10", "--json"])  # an emulated machine
    # stalls for seconds: the lock-step deadline is that of a master started with a 10 s command timeout
    finally:
        returncode, stats, err = _finish(proc)
    report = json.loads(capsys.readouterr().out)
    failed = [c for c in report["checks"] if not c["passed"]]
    assert code == 0 and report["passed"] and not failed, failed
    assert [c["name"] for c in report["checks"]] == list(ORDER)  # the three that end a controller are skipped
    assert returncode == 0 and stats is not None, err
    assert stats["stop_reason"] == "PlantStatus STOP" and stats["session"] == f"0x{drive.SESSION:04X}"


def test_c_controller_equals_builtin_on_vcan():
    def run(start) -> tuple[list, dict]:
        bus = _open_vcan()  # before the controller starts, so its first status frame is seen
        proc = start()
        try:
            commands = drive.drive(bus, startup_s=STARTUP_S, reply_s=REPLY_S, watchdog=WATCHDOG_S)
        finally:
            bus.shutdown()
            returncode, stats, err = _finish(proc)
        assert returncode == 0 and stats is not None, err
        return commands, stats

    c_commands, c_stats = run(lambda: _start_c(*CONTROLLER_ARGS))
    py_commands, py_stats = run(lambda: subprocess.Popen(
        [sys.executable, "-m", "controller", "--bus", f"socketcan:{IFNAME}", *CONTROLLER_ARGS,
         "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    assert len(c_commands) == 241 and sum(c.failsafe for c in c_commands) == 1  # 240 answers, 1 failsafe
    assert c_commands == py_commands
    # frames_received counts every frame on the shared vcan0, other pairs' too (make test-vcan runs a HIL pair
    # beside this test): only the frames of the controller's own session are compared (frames_accepted)
    same = [k for k in drive.TIMELESS_STATS if k != "frames_received"]
    assert {k: c_stats[k] for k in same} == {k: py_stats[k] for k in same}
