"""Bad and random frames never crash the controller; each is counted by reason."""

from __future__ import annotations

import can
from hypothesis import given, settings
from hypothesis import strategies as st

from buscontract import e2e
from buscontract.codec import Codec
from buscontract.endpoint import Endpoint
from buscontract.messages import Command, Measurement, PlantState, PlantStatus
from buscontract.spec import CONTROLLER_NODE, PLANT_NODE
from controller.core import CoreConfig, Mode
from controller.law import ControlLaw
from controller.process import ControllerLoop, LoopConfig

CODEC = Codec()
MEAS = CODEC.measurement
SESSION = 0x2A17  # the session of the loop under test (as if given by --session)


class FakeBus:
    """Records sent messages; never receives (the tests feed frames directly)."""

    channel_info = "fake"

    def __init__(self) -> None:
        self.sent: list[can.Message] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append(msg)


def new_loop() -> tuple[ControllerLoop, FakeBus]:
    bus = FakeBus()
    cfg = LoopConfig(CoreConfig(ControlLaw.uniform(-8e13, 50.0, 0, 1000.0), Mode.LOCKSTEP), 0.0, SESSION)
    return ControllerLoop(bus, cfg, codec=CODEC), bus  # type: ignore[arg-type]


def plant() -> Endpoint:
    return Endpoint(None, PLANT_NODE, CODEC, session=SESSION)


def copy(msg: can.Message, **changes: object) -> can.Message:
    fields = {"arbitration_id": msg.arbitration_id, "is_extended_id": msg.is_extended_id,
              "is_fd": msg.is_fd, "bitrate_switch": msg.bitrate_switch,
              "data": bytearray(msg.data)}
    fields.update(changes)
    return can.Message(**fields)  # type: ignore[arg-type]


def test_each_kind_of_bad_frame_is_counted_and_dropped() -> None:
    """Oracle: the issue's reject list — DLC, unknown id, CRC, repeated counter, format;
    a skipped counter is one lost frame and the frame is still used."""
    loop, bus = new_loop()
    p = plant()
    m0, m1, m2, m3 = (p.encode(Measurement(k, (1e-5, 0.0))) for k in range(4))
    bad_crc = copy(m1)
    bad_crc.data[9] ^= 0x40
    frames = [
        m0,
        copy(m1, data=m1.data[:8], is_fd=False),  # wrong DLC
        copy(m1, data=bytearray(m1.data) + bytearray(4)),  # wrong DLC (20 bytes)
        copy(m1, arbitration_id=0x555),  # unknown id
        copy(m1, is_extended_id=True),  # 29-bit id 0x100 is not ours
        bad_crc,  # CRC
        can.Message(arbitration_id=MEAS.frame_id, is_extended_id=False, is_remote_frame=True),
        m0,  # repeated counter
        m2,  # counter skips m1: one lost, accepted
        copy(m3, is_fd=False),  # right length, classic flag: format
    ]
    for f in frames:
        loop._handle(f, 0.0)
    rx = loop.stats.rx
    assert rx.rejected == {"dlc": 2, "unknown_id": 2, "crc": 1, "counter": 1, "format": 2}
    assert rx.lost == 1 and rx.accepted == 2 and rx.received == len(frames)
    answers = [CODEC.decode(CODEC.validate(s), s.data) for s in bus.sent]
    assert [a.sample_index for a in answers] == [0, 2]


def test_frames_of_the_controllers_own_kind_are_ignored() -> None:
    """Oracle: node roles — ActuatorCommand frames (sent by CTRL) are not controller input."""
    loop, bus = new_loop()
    other = Endpoint(None, CONTROLLER_NODE, CODEC, session=SESSION)
    loop._handle(other.encode(Command(1, (1.0, 1.0))), 0.0)
    assert loop.stats.rx.ignored == 1 and not bus.sent


def test_frames_of_another_session_are_foreign_and_never_answered() -> None:
    """Oracle: pairing rule — a valid measurement of another session is counted as foreign,
    by session, is not answered and leaves the counter check of its own session untouched."""
    loop, bus = new_loop()
    stranger = Endpoint(None, PLANT_NODE, CODEC, session=SESSION + 1)
    own = plant()
    for k in range(3):
        loop._handle(stranger.encode(Measurement(k, (1e-5, 0.0))), 0.0)
    loop._handle(own.encode(Measurement(7, (1e-5, 0.0))), 0.0)
    rx = loop.stats.rx
    assert rx.foreign == 3 and rx.foreign_sessions == {SESSION + 1: 3}
    assert rx.accepted == 1 and rx.lost == 0 and rx.rejected_total == 0
    assert [CODEC.decode(CODEC.validate(m), m.data).sample_index for m in bus.sent] == [7]


def test_undefined_enum_value_with_valid_crc_is_a_format_reject() -> None:
    """Oracle: DBC VAL_ table — PlantState 0..3 only; raw 200 is rejected, not decoded."""
    loop, _ = new_loop()
    spec, data = CODEC.encode(PlantStatus(PlantState.RUNNING, 1000.0, 0), 0)
    data[3] = 200
    e2e.apply_profile5(data, spec.data_id)
    loop._handle(CODEC.to_message(spec, data), 0.0)
    assert loop.stats.rx.rejected["format"] == 1


def test_plant_stop_frame_requests_shutdown() -> None:
    """Oracle: contract — PlantStatus STOP asks the controller to exit."""
    loop, _ = new_loop()
    loop._handle(plant().encode(PlantStatus(PlantState.STOP, 1000.0, 9, contract_version=CODEC.contract.version)), 0.0)
    assert loop.stop.requested and "STOP" in loop.stop.reason


@settings(max_examples=400, deadline=None)
@given(
    aid=st.integers(0, 0x7FF),
    ext=st.booleans(),
    fd=st.booleans(),
    remote=st.booleans(),
    error=st.booleans(),
    data=st.binary(max_size=64),
)
def test_random_frames_never_crash_and_are_all_accounted(aid, ext, fd, remote, error, data) -> None:  # noqa: ANN001
    """Oracle: robustness — any frame is accepted, ignored or rejected; counts add up."""
    loop, _ = new_loop()
    msg = can.Message(arbitration_id=aid, is_extended_id=ext, is_fd=fd, is_remote_frame=remote,
                      is_error_frame=error, data=data)
    loop._handle(msg, 0.0)
    rx = loop.stats.rx
    assert rx.received == 1 == rx.accepted + rx.ignored + rx.foreign + rx.rejected_total


@settings(max_examples=300, deadline=None)
@given(body=st.binary(min_size=14, max_size=14), counters=st.lists(st.integers(0, 255),
                                                                     min_size=1, max_size=6))
def test_random_measurement_payloads_with_valid_crc_decode(body: bytes, counters: list) -> None:
    """Oracle: every raw bit pattern of PlantMeasurement is in range, so a frame with a valid
    CRC is always used (or dropped as a repeat); lost counts follow the counter deltas."""
    loop, bus = new_loop()
    for c in counters:
        # bytes 2..15 random (counter, then every signal), 16..17 the session, 18..19 reserved
        data = bytearray(2) + bytearray(body) + SESSION.to_bytes(2, "little") + bytearray(2)
        data[2] = c
        e2e.apply_profile5(data, MEAS.data_id)
        loop._handle(CODEC.to_message(MEAS, data), 0.0)
    rx = loop.stats.rx
    repeats = sum(1 for a, b in zip(counters, counters[1:], strict=False) if a == b)
    lost = sum((b - a) % 256 - 1 for a, b in zip(counters, counters[1:], strict=False) if a != b)
    assert rx.rejected["counter"] == repeats and rx.rejected_total == repeats
    assert rx.lost == lost and len(bus.sent) == len(counters) - repeats
