"""The bus contract over real SocketCAN (vcan0, CAN FD): run by `make test-vcan` in a VM.

Every test here needs AF_CAN and a CAN FD vcan0 (mtu 72); on a kernel without them they skip,
and `make test-vcan` fails if any of them is skipped there.
"""

from __future__ import annotations

import math
import socket
import time

import pytest

from buscontract.busconfig import open_bus
from buscontract.codec import Codec
from buscontract.endpoint import PlantLink
from buscontract.messages import Command, ControllerState, Measurement
from controller.launch import ControllerOptions, ControllerProcess
from controller.law import ControlLaw, CubicLaw

CODEC = Codec()
GAMMA, FMAX = -8e13, 50.0
# Under software emulation on a loaded host a Python controller took over 180 s to start, and the VM stalls
# for seconds: generous waits (a passing test never waits them out), and a master heartbeat timeout for the
# controllers (default 3 s) that such a stall cannot reach, since these tests are about the bus, not timing.
START_TIMEOUT, REPLY_TIMEOUT, HEARTBEAT_TIMEOUT = 900.0, 60.0, 300.0


def _vcan_reason() -> str | None:
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except (OSError, AttributeError) as exc:
        return f"no AF_CAN on this kernel ({exc})"
    try:
        s.bind(("vcan0",))
    except OSError as exc:
        return f"no vcan0 ({exc})"
    finally:
        s.close()
    try:
        with open("/sys/class/net/vcan0/mtu") as fh:
            if int(fh.read()) != 72:
                return "vcan0 is not CAN FD (mtu must be 72)"
    except OSError as exc:
        return f"cannot read vcan0 mtu ({exc})"
    return None


pytestmark = pytest.mark.skipif(_vcan_reason() is not None, reason=str(_vcan_reason()))


def expected(law: CubicLaw, m: Measurement, session: int) -> Command:
    """The built-in law on the quantized sample, quantized again (the in-process oracle)."""
    mq = CODEC.decode(CODEC.measurement, CODEC.encode_measurement(m, 0))
    out = law.step(*mq.u_yf)
    cmd = Command(m.sample_index, out.force, out.saturated, False, session)
    return CODEC.decode(CODEC.command, CODEC.encode_command(cmd, 0))  # type: ignore[return-value]


def sample(k: int) -> Measurement:
    return Measurement(k, (1.2e-4 * math.sin(0.05 * k), -7e-5 * math.cos(0.03 * k)), 150.0)


def test_open_bus_gives_fd_frames_on_vcan0() -> None:
    """Oracle: vcan semantics — a 64-byte FD frame with BRS arrives unchanged at another socket."""
    with open_bus("socketcan", "vcan0") as a, open_bus("socketcan", "vcan0") as b:
        a.send(Codec.to_message(CODEC.controller_status, bytes(range(64))))
        got = b.recv(5.0)
    assert got is not None and got.is_fd and got.bitrate_switch
    assert got.arbitration_id == 0x120 and bytes(got.data) == bytes(range(64))


def test_controller_process_pairs_and_ignores_a_foreign_master_on_vcan0() -> None:
    """Oracle: the in-process law (bit for bit) and the pairing rule — a second master's
    measurements of another session on the same vcan0 are counted as foreign, never answered."""
    n = 40
    with open_bus("socketcan", "vcan0") as bus, open_bus("socketcan", "vcan0") as other:
        link = PlantLink(bus, CODEC, sample_rate=5000.0)
        stranger = PlantLink(other, CODEC, session=link.session ^ 0x5A5A, sample_rate=5000.0)
        opts = ControllerOptions(ControlLaw.uniform(GAMMA, FMAX, 2, 5000.0),
                                 bus_interface="socketcan", bus_channel="vcan0", session=link.session,
                                 heartbeat_timeout=HEARTBEAT_TIMEOUT)
        with ControllerProcess(opts) as cp:
            status = link.wait_for_controller(START_TIMEOUT, alive=cp.alive)
            assert status.state is ControllerState.INIT and status.contract_version == CODEC.contract.version
            law = CubicLaw(ControlLaw.uniform(GAMMA, FMAX, 2, 5000.0))
            for k in range(n):
                stranger.send_measurement(sample(1000 + k))
                m = sample(k)
                assert link.exchange(m, timeout=REPLY_TIMEOUT) == expected(law, m, link.session)
            stats = cp.stop(timeout=60.0)
    assert stats["commands_sent"] == n and stats["rejected_total"] == 0
    assert stats["frames_foreign"] >= n and f"0x{stranger.session:04X}" in stats["foreign_sessions"]
    assert link.unsolicited == 0


def test_free_controller_on_vcan0_pairs_on_request_and_ends_on_stop() -> None:
    """Oracle: the HIL start-up contract — an unbound controller binds to the master that asks
    (PairRequest), answers it bit for bit, and PlantStatus STOP ends it with exit code 0."""
    with open_bus("socketcan", "vcan0") as bus:
        link = PlantLink(bus, CODEC, sample_rate=5000.0)
        opts = ControllerOptions(ControlLaw.uniform(GAMMA, FMAX, 0, 5000.0),
                                 bus_interface="socketcan", bus_channel="vcan0", heartbeat_timeout=HEARTBEAT_TIMEOUT)
        with ControllerProcess(opts) as cp:
            link.wait_for_controller(START_TIMEOUT, pair=True, alive=cp.alive)
            law = CubicLaw(ControlLaw.uniform(GAMMA, FMAX, 0, 5000.0))
            for k in range(10):
                m = sample(k)
                assert link.exchange(m, timeout=REPLY_TIMEOUT) == expected(law, m, link.session)
            link.finish()
            deadline = time.monotonic() + 300.0
            while cp.alive() and time.monotonic() < deadline:
                time.sleep(0.05)
            stats = cp.stop(timeout=60.0)
    assert cp.returncode == 0 and "STOP" in stats["stop_reason"]
    assert stats["session"] == f"0x{link.session:04X}"
