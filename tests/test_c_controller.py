"""The C example controller gives the built-in controller's answers bit for bit, on the embedded bus.

Oracle: the built-in controller (controller/), driven through the same scripted sequence
(tests/_controller_drive.py: random displacements across saturation, a bad-CRC frame, a repeated counter,
a watchdog trip and recovery). The C controller runs with ``--stdio`` behind cosim.conformance.stdio_bridge, so the
comparison needs no kernel CAN; the same comparison on vcan0 is in test_c_controller_vcan.py.
"""

from __future__ import annotations

import json
import subprocess

import can
import pytest

from buscontract import e2e
from buscontract.busconfig import open_bus
from buscontract.endpoint import ContractMismatchError, PlantLink
from buscontract.messages import Measurement
from controller.launch import ControllerOptions, ControllerProcess
from controller.law import ControlLaw
from cosim.conformance.stdio_bridge import StdioBridge
from tests import _controller_drive as drive
from tests._c_build import controller_binary, have_gcc

pytestmark = pytest.mark.skipif(not have_gcc(), reason="needs gcc and make")


def _builtin(channel: str) -> tuple[list, dict]:
    bus = open_bus("rotorbus", channel)
    opts = ControllerOptions(ControlLaw.uniform(drive.GAMMA, drive.FMAX, drive.DELAY, drive.RATE),
                             watchdog_timeout=drive.WATCHDOG, bus_interface="rotorbus",
                             bus_channel=channel, session=drive.SESSION)
    ctrl = ControllerProcess(opts).start()
    try:
        commands = drive.drive(bus)
        ctrl.proc.wait(timeout=10)  # it ends by itself after PlantStatus STOP
        return commands, ctrl.stop()
    finally:
        if ctrl.proc.poll() is None:
            ctrl.proc.kill()
        bus.shutdown()


def _c(channel: str) -> tuple[list, dict]:
    bus, ctrl_bus = open_bus("rotorbus", channel), open_bus("rotorbus", channel)
    bridge = StdioBridge([str(controller_binary()), "--stdio", *drive.controller_args()], ctrl_bus).start()
    try:
        commands = drive.drive(bus)
        bridge.proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        pass
    finally:
        code = bridge.stop()
        bus.shutdown()
        ctrl_bus.shutdown()
    assert code == 0, bridge.stderr
    return commands, json.loads(bridge.stderr.strip().splitlines()[-1])


def test_c_controller_equals_builtin_bit_for_bit():
    py_commands, py_stats = _builtin("c-vs-py-a")
    c_commands, c_stats = _c("c-vs-py-b")
    assert len(c_commands) == len(py_commands) == 241  # 240 answers + 1 failsafe
    for k, (c, p) in enumerate(zip(c_commands, py_commands, strict=True)):
        assert c == p, (k, c, p)  # dataclass equality: indices, forces (floats), flags
    assert sum(c.failsafe for c in c_commands) == 1 and any(any(c.saturated) for c in c_commands)
    assert {k: c_stats[k] for k in drive.TIMELESS_STATS} == {k: py_stats[k] for k in drive.TIMELESS_STATS}
    assert c_stats["rejected"]["crc"] == 1 and c_stats["rejected"]["counter"] == 1
    assert c_stats["stop_reason"] == "PlantStatus STOP"


def test_c_controller_bad_input_exits_2_with_one_line():
    r = subprocess.run([str(controller_binary()), "--gamma", "-8e13", "--force-limit", "500", "--sample-rate", "5000"],
                       capture_output=True, text=True, timeout=10)
    assert r.returncode == 2
    assert r.stderr == "rotor_ctrl: error: argument --force-limit: must be a number in (0, 134.217727] N, got '500'\n"
    r = subprocess.run([str(controller_binary()), "--gamma", "-8e13"], capture_output=True, text=True, timeout=10)
    assert r.returncode == 2 and "are required" in r.stderr


# ---------------------------------------------------------------------- sessions (docs/bus.md, "Sessions")

def _c_bridge(channel: str, *args: str) -> tuple[StdioBridge, can.BusABC, can.BusABC]:
    bus, ctrl_bus = open_bus("rotorbus", channel), open_bus("rotorbus", channel)
    law = ["--gamma", str(drive.GAMMA), "--force-limit", str(drive.FMAX), "--sample-rate", str(drive.RATE)]
    return StdioBridge([str(controller_binary()), "--stdio", *law, *args], ctrl_bus).start(), bus, ctrl_bus


def _finish(bridge: StdioBridge, *buses: can.BusABC, timeout: float = 10.0) -> tuple[int, list[str]]:
    try:
        bridge.proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        pass
    finally:
        code = bridge.stop()
        for b in buses:
            b.shutdown()
    return code, bridge.stderr.strip().splitlines()


def test_free_c_controller_pairs_on_request_and_counts_foreign_frames():
    bridge, bus, ctrl_bus = _c_bridge("c-pair")
    link, other = PlantLink(bus, session=0x1234), PlantLink(bus, session=0x4321)
    status = link.wait_for_controller(10.0, pair=True)
    assert (status.session, status.contract_version) == (0x1234, 2)
    for k in range(5):  # another pair's measurements: never answered
        other.send_measurement(Measurement(100 + k, (1e-5, 0.0), 0.0))
    cmd = link.exchange(Measurement(0, (1e-5, -1e-5), 0.0), timeout=5.0)
    assert cmd.session == 0x1234 and cmd.sample_index == 0 and not link.unsolicited
    link.finish()
    code, err = _finish(bridge, bus, ctrl_bus)
    stats = json.loads(err[-1])
    assert code == 0, err
    assert stats["session"] == "0x1234" and stats["frames_foreign"] >= 5 and stats["commands_sent"] == 1
    assert "controller: paired with master session 0x1234" in err
    assert sum("ignoring frames of session 0x4321" in line for line in err) == 1


def test_bound_c_controller_exits_1_when_the_heartbeat_stops():
    bridge, bus, ctrl_bus = _c_bridge("c-heartbeat", "--session", "77", "--heartbeat-timeout", "0.3")
    PlantLink(bus, session=77).wait_for_controller(10.0)  # heartbeats, then silence
    code, err = _finish(bridge, bus, ctrl_bus)
    assert code == 1
    assert "rotor_ctrl: master heartbeat lost: no PlantStatus of session 0x004D for 0.3 s" in err
    assert json.loads(err[-1])["stop_reason"].startswith("master heartbeat lost")


def test_c_controller_refuses_a_master_of_another_contract_version():
    bridge, bus, ctrl_bus = _c_bridge("c-version", "--session", "78")
    link = PlantLink(bus, session=78)
    link.version = 3  # a master built on contract version 3
    with pytest.raises(ContractMismatchError, match="controller speaks bus contract version 2"):
        link.wait_for_controller(5.0)
    code, err = _finish(bridge, bus, ctrl_bus)
    assert code == 1
    assert "rotor_ctrl: the master speaks bus contract version 3, this controller version 2" in err


def test_c_controller_names_a_status_frame_of_another_length_once_like_the_builtin():
    bridge, bus, ctrl_bus = _c_bridge("c-v1-frame", "--session", "79")
    link = PlantLink(bus, session=79)
    link.wait_for_controller(10.0)
    old = e2e.apply_profile5(bytearray(12), link.endpoint.codec.plant_status.data_id)  # a 12-byte contract-1 frame
    for _ in range(3):
        bus.send(can.Message(arbitration_id=0x101, is_extended_id=False, is_fd=True, data=bytes(old)))
    link.finish()
    code, err = _finish(bridge, bus, ctrl_bus)
    expected = ("controller: ignoring a master of another contract version: "
                + link.endpoint.codec.status_mismatch(can.Message(arbitration_id=0x101, is_extended_id=False,
                                                                  is_fd=True, data=bytes(old))))
    assert code == 0, err
    assert err.count(expected) == 1, err
    assert json.loads(err[-1])["rejected"]["dlc"] == 3
