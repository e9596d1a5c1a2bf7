"""The C example controller on real SocketCAN (vcan0): the conformance check and the built-in's answers.

Runs only where the kernel has CAN and vcan0 is up with CAN FD (mtu 72), i.e. inside ``make test-vcan``'s
virtual machine; elsewhere every test skips with the reason. Oracles: cosim.check_controller's contract
checks, and the built-in controller (``rotor-cosim controller --bus socketcan:vcan0``) driven through the same
scripted sequence (tests/_controller_drive.py), whose commands the C controller must give bit for bit.
Timeouts are generous: under software emulation Python starts in tens of seconds.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from tests import _controller_drive as drive
from tests._c_build import controller_binary, have_gcc

IFNAME = "vcan0"
STARTUP_S, REPLY_S, WATCHDOG_S = 240.0, 20.0, 2.0  # the built-in controller took > 120 s to start in a loaded VM
# The `rotor-cosim run` options that make the master pair with a controller already listening on the bus
# (the HIL pattern: the controller is started first, free, and binds to the master's pairing request).
RUN_WITH_RUNNING_CONTROLLER: list[str] = ["--external-controller"]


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


def _finish(proc: subprocess.Popen[str]) -> dict:
    try:
        out, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    assert proc.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])


def test_c_controller_passes_every_check_on_vcan():
    from cosim.check_controller import ControllerSpec, check_controller

    proc = _start_c(*drive.controller_args(WATCHDOG_S))
    bus = _open_vcan()
    try:
        report = check_controller(bus, ControllerSpec(drive.GAMMA, drive.FMAX, drive.DELAY, drive.RATE,
                                                      watchdog_timeout=WATCHDOG_S, startup_timeout=STARTUP_S,
                                                      reply_timeout=REPLY_S), session=drive.SESSION)
    finally:
        bus.shutdown()
        stats = _finish(proc)
    assert report.passed, report.text()
    assert stats["stop_reason"] == "PlantStatus STOP"


def test_c_controller_equals_builtin_on_vcan():
    def run(start) -> tuple[list, dict]:
        bus = _open_vcan()  # before the controller starts, so its first status frame is seen
        proc = start()
        try:
            commands = drive.drive(bus, startup_s=STARTUP_S, reply_s=REPLY_S, watchdog=WATCHDOG_S)
        finally:
            bus.shutdown()
            stats = _finish(proc)
        return commands, stats

    c_commands, c_stats = run(lambda: _start_c(*drive.controller_args(WATCHDOG_S)))
    py_commands, py_stats = run(lambda: subprocess.Popen(
        [sys.executable, "-m", "controller", "--bus", f"socketcan:{IFNAME}", *drive.controller_args(WATCHDOG_S),
         "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    assert c_commands == py_commands
    assert {k: c_stats[k] for k in drive.TIMELESS_STATS} == {k: py_stats[k] for k in drive.TIMELESS_STATS}


@pytest.mark.skipif(not RUN_WITH_RUNNING_CONTROLLER,
                    reason="no rotor-cosim run option pairs with a running controller")
def test_run_with_the_c_controller_equals_run_with_the_builtin(tmp_path):
    common = ["--bus", f"socketcan:{IFNAME}", "--gamma", str(drive.GAMMA), "--force-limit", str(drive.FMAX),
              "--delay-samples", str(drive.DELAY), "--sample-rate", str(drive.RATE), "--duration", "0.2",
              "--no-plots", "--json"]
    builtin = subprocess.run([sys.executable, "-m", "cosim.cli", "run", *common, "--log", str(tmp_path / "py.mcap")],
                             capture_output=True, text=True, timeout=900)
    assert builtin.returncode == 0, builtin.stderr
    proc = _start_c(*drive.controller_args(WATCHDOG_S))
    try:
        with_c = subprocess.run([sys.executable, "-m", "cosim.cli", "run", *common, *RUN_WITH_RUNNING_CONTROLLER,
                                 "--log", str(tmp_path / "c.mcap")], capture_output=True, text=True, timeout=900)
    finally:
        proc.terminate()
        proc.communicate(timeout=30)
    assert with_c.returncode == 0, with_c.stderr
    a, b = json.loads(builtin.stdout), json.loads(with_c.stdout)
    for key in ("amplitude_rms_bearing1", "control_force_peak_n", "control_force_rms_n", "saturation_duty",
                "frequency_hz", "end_reason"):
        assert a[key] == b[key], key
