"""The compiled frame path (buscontract._fastpath) held to the Python path bit for bit.

Oracles: ``Endpoint.encode`` / ``Endpoint.accept_python`` (the Python codec and checks, themselves held to
cantools by test_buscontract_bitlayout and test_buscontract_codec) and the pure-Python ring
(``ROTORBUS_FRAME_PATH=python``). Every comparison is exact: payload bytes, decoded values by their bits,
the receive counters (rejection reasons, foreign sessions, lost, ignored), E2E counters and the exceptions
raised, on valid, corrupt, foreign, repeated and malformed frames alike.
"""

from __future__ import annotations

import dataclasses
import math
import struct
import threading
import time
from collections import deque
from pathlib import Path

import can
import numpy as np
import pytest
from _bus_fixtures import bus_dir

from buscontract import fastpath
from buscontract.codec import Codec, SignalRangeError
from buscontract.endpoint import Endpoint, PlantLink
from buscontract.messages import (
    Command,
    ControllerMode,
    ControllerState,
    ControllerStatus,
    Measurement,
    PlantState,
    PlantStatus,
)
from buscontract.rotorbus import RotorBus
from buscontract.spec import CONTROLLER_NODE, PLANT_NODE

__all__ = ["bus_dir"]
pytestmark = pytest.mark.skipif(fastpath.unavailable() is not None, reason=str(fastpath.unavailable()))
CODEC = Codec()
Frame = fastpath.Frame


class FrameSink:
    """A bus that carries raw frames, in memory: what the compiled endpoint sees through a TapBus."""

    frames_native = True

    def __init__(self) -> None:
        self.sent: list = []
        self.inbox: deque = deque()

    def send_frame(self, frame) -> None:
        self.sent.append(frame)

    def recv_frame(self, timeout=None):
        return self.inbox.popleft() if self.inbox else None

    def send(self, msg, timeout=None) -> None:
        self.sent.append(msg)

    def recv(self, timeout=None):
        return self.inbox.popleft() if self.inbox else None


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def _same(a, b) -> None:
    """Equal payloads with identical field types and float bits."""
    assert type(a) is type(b)
    if a is None:
        return
    fa, fb = dataclasses.astuple(a), dataclasses.astuple(b)
    assert fa == fb

    def walk(x, y):
        assert type(x) is type(y), (x, y)
        if isinstance(x, float):
            assert _bits(x) == _bits(y)
        elif isinstance(x, tuple):
            for i, j in zip(x, y, strict=True):
                walk(i, j)

    walk(fa, fb)


def _frame_of(msg: can.Message) -> Frame:
    return Frame(msg.arbitration_id, bytes(msg.data), is_extended_id=msg.is_extended_id,
                 is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame, is_fd=msg.is_fd,
                 bitrate_switch=msg.bitrate_switch, dlc=msg.dlc)


# ------------------------------------------------------------------------------------------------ encode
def _ties(rng, scale: float, lo: int, hi: int, n: int) -> list[float]:
    """Values exactly half a raw step from two raw integers (v / scale == k + 0.5 in doubles), where round
    half to even decides and one ulp more or less changes the bytes."""
    out: list[float] = []
    while len(out) < n:
        k = int(rng.integers(lo, hi))
        v = (k + 0.5) * scale
        if v / scale == k + 0.5:
            out.append(v)
    return out


def _measurements(rng) -> list:
    lim = 1.34217727e-3
    out = [Measurement(int(rng.integers(0, 2**32)), (float(rng.uniform(-lim, lim)), float(rng.uniform(-lim, lim))),
                       float(rng.uniform(0, 3276.75))) for _ in range(600)]
    speeds = _ties(rng, 0.05, 0, 65535, 200)
    out += [Measurement(k, (t, -t), s) for k, (t, s) in enumerate(zip(_ties(rng, 1e-11, -134217728, 134217727, 200),
                                                                      speeds, strict=True))]
    out += [Measurement(0, (lim, -1.34217728e-3), 3276.75), Measurement(2**32 - 1, (0.0, -0.0), 0.0),
            Measurement(1, (lim * 1.0000001, 0.0), 1.0),  # out of range
            Measurement(1, (math.nan, 0.0), 1.0), Measurement(1, (0.0, math.inf), 1.0),
            Measurement(1, (0.0, 0.0), -0.01), Measurement(1, (0.0, 0.0), 3276.8),
            Measurement(-1, (0.0, 0.0), 1.0), Measurement(2**32, (0.0, 0.0), 1.0),
            Measurement(5.0, (0.0, 0.0), 1.0), Measurement(5.5, (0.0, 0.0), 1.0),  # a float index
            Measurement(True, (0, 0), 3),  # ints and bools where floats go
            Measurement(7, (np.float64(1e-5), np.float32(2e-5)), np.float64(100.0)),  # numpy scalars
            Measurement(np.int64(7), (1e-5, 2e-5), 100.0),
            Measurement(8, [1e-5, 2e-5], 100.0),  # a list, not a tuple
            Measurement(9, (1e-5, 2e-5, 3e-5), 100.0)]  # a longer tuple: Python uses two items
    return out


def _commands(rng) -> list:
    lo, hi = -134.217728, 134.217727
    out = [Command(int(rng.integers(0, 2**32)), (float(rng.uniform(lo, hi)), float(rng.uniform(lo, hi))),
                   (bool(rng.integers(2)), bool(rng.integers(2))), bool(rng.integers(2))) for _ in range(600)]
    out += [Command(k, (t, -t)) for k, t in enumerate(_ties(rng, 1e-6, -134217728, 134217727, 200))]
    out += [Command(0, (hi, lo)), Command(1, (hi + 1e-6, 0.0)), Command(1, (math.nan, 0.0)),
            Command(1, (0.0, 0.0), (1, 0), 0), Command(1, (0.0, 0.0), (0, "x"), []),  # truthiness
            Command(1, (0.0, 0.0), [True, True], True), Command(-3, (0.0, 0.0)), Command(2.0, (1, 2))]
    return out


@pytest.mark.parametrize(("node", "make"), [(PLANT_NODE, _measurements), (CONTROLLER_NODE, _commands)])
@pytest.mark.parametrize("session", [0, 4711, 65535, 70000])
def test_encode_equals_the_python_codec_bit_for_bit(node: str, make, session: int) -> None:
    """Same bytes and flags, or the same exception; the E2E counter advances alike either way."""
    py, cc = Endpoint(None, node, CODEC, session=session), Endpoint(FrameSink(), node, CODEC, session=session)
    assert cc.frame_path == "compiled" and not cc._fast.fused
    for payload in make(np.random.default_rng(11)):
        try:
            want = py.encode(payload)
        except (SignalRangeError, OverflowError, TypeError, ValueError) as exc:
            with pytest.raises(type(exc)) as got:
                cc.send(payload)
            assert str(got.value) == str(exc)
        else:
            frame = cc.send(payload)
            assert type(frame) is Frame and cc._frames.sent[-1] is frame
            assert (frame.arbitration_id, frame.data, frame.is_fd, frame.bitrate_switch, frame.is_extended_id,
                    frame.dlc) == (want.arbitration_id, bytes(want.data), want.is_fd, want.bitrate_switch,
                                   want.is_extended_id, want.dlc), payload
        assert [c.value for c in cc._tx.values()] == [c.value for c in py._tx.values()]
    assert cc.sent == len(cc._frames.sent)


def test_status_frames_and_foreign_payloads_take_the_python_codec() -> None:
    """Frames the C side does not encode (status frames) still leave as Frames, with the Python bytes;
    a payload this node does not send is refused as by the Python path."""
    py, cc = Endpoint(None, PLANT_NODE, CODEC, session=3), Endpoint(FrameSink(), PLANT_NODE, CODEC, session=3)
    for status in (PlantStatus(PlantState.RUNNING, 5000.0, 17, 3, 2, True), PlantStatus(PlantState.STOP, 0.0, 0)):
        want = py.encode(status)
        got = cc.send(status)
        assert type(got) is Frame and (got.arbitration_id, got.data) == (want.arbitration_id, bytes(want.data))
    with pytest.raises(ValueError, match="node PLANT does not send ActuatorCommand"):
        cc.send(Command(1, (0.0, 0.0)))
    with pytest.raises(TypeError, match="not a bus contract payload"):
        cc.send("not a payload")


# ------------------------------------------------------------------------------------------------ accept
def _stream(rng, session: int) -> list[can.Message]:
    """Everything a receiver can meet: valid frames of both hot kinds and the status frames, with
    successive, repeated and skipped counters; corrupt, truncated, non-FD, error, remote and extended
    frames; unknown ids; other sessions; own-kind frames."""
    plant, ctrl = Endpoint(None, PLANT_NODE, CODEC, session=session), Endpoint(None, CONTROLLER_NODE, CODEC,
                                                                               session=session)
    stranger = Endpoint(None, PLANT_NODE, CODEC, session=session ^ 0x5A5A)
    out: list[can.Message] = []
    for k in range(1500):
        pick = rng.integers(20)
        m = Measurement(k, (float(rng.uniform(-1e-3, 1e-3)), float(rng.uniform(-1e-3, 1e-3))), 150.0)
        c = Command(k, (float(rng.uniform(-50, 50)), 1.0), (bool(k & 1), False), bool(k % 7 == 0))
        if pick < 6:
            out.append(plant.encode(m))
        elif pick < 10:
            out.append(ctrl.encode(c))
        elif pick == 10:
            out.append(out[-1] if out else plant.encode(m))  # a repeat: counter check
        elif pick == 11:
            plant._tx[CODEC.measurement.name].value += int(rng.integers(1, 300))  # a skip (aliases past 255)
            out.append(plant.encode(m))
        elif pick == 12:
            msg = plant.encode(m)
            data = bytearray(msg.data)
            data[int(rng.integers(len(data)))] ^= 1 << int(rng.integers(8))
            out.append(can.Message(arbitration_id=msg.arbitration_id, data=bytes(data), is_extended_id=False,
                                   is_fd=True, bitrate_switch=True))
        elif pick == 13:
            msg = ctrl.encode(c)
            n = int(rng.choice([0, 8, 19, 21, 64]))
            data = (bytes(msg.data) + bytes(64))[:n]
            out.append(can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=False, is_fd=True))
        elif pick == 14:
            msg = plant.encode(m)
            kind = int(rng.integers(4))
            if kind == 0:  # a classic CAN frame of a hot id (the ring refuses classic frames over 8 bytes)
                out.append(can.Message(arbitration_id=0x100, data=bytes(msg.data[:8]), is_extended_id=False))
            elif kind == 1:
                out.append(can.Message(arbitration_id=0x100, is_error_frame=True, is_extended_id=False, dlc=8,
                                       data=bytes(8)))
            elif kind == 2:
                out.append(can.Message(arbitration_id=0x110, is_remote_frame=True, is_extended_id=False, dlc=0))
            else:
                out.append(can.Message(arbitration_id=0x100, data=bytes(msg.data), is_extended_id=True, is_fd=True))
        elif pick == 15:
            out.append(can.Message(arbitration_id=int(rng.choice([0x7FF, 0x101 + 0x40, 0x0])), data=bytes(20),
                                   is_extended_id=False, is_fd=True))
        elif pick == 16:
            out.append(stranger.encode(m))  # foreign session
        elif pick == 17:
            out.append(plant.encode(PlantStatus(PlantState(int(rng.integers(4))), 5000.0, k, session,
                                                CODEC.contract.version, bool(k & 1))))
        elif pick == 18:
            st = ControllerStatus(ControllerState.RUNNING, ControllerMode.LOCKSTEP, k, k, session=session)
            out.append(ctrl.encode(st))
        else:  # an undefined enum value in a status frame with a valid CRC
            spec = CODEC.plant_status
            data = bytearray(CODEC.encode_plant_status(PlantStatus(PlantState.INIT, 1.0, 0, session), k & 255))
            data[3] = 9
            from buscontract import e2e

            e2e.apply_profile5(data, spec.data_id)
            out.append(can.Message(arbitration_id=spec.frame_id, data=bytes(data), is_extended_id=False, is_fd=True,
                                   bitrate_switch=True))
    return out


@pytest.mark.parametrize("node", [PLANT_NODE, CONTROLLER_NODE])
def test_accept_equals_the_python_checks_on_every_kind_of_frame(node: str) -> None:
    """Frame by frame: the same payload (bits), the same counters, the same foreign callbacks; mid-stream
    rebinding resets both alike."""
    session = 0x2A2A
    py, cc = Endpoint(None, node, CODEC, session=session), Endpoint(FrameSink(), node, CODEC, session=session)
    seen_py, seen_cc = [], []
    py.on_foreign, cc.on_foreign = seen_py.append, seen_cc.append
    stream = _stream(np.random.default_rng(5), session)
    for i, msg in enumerate(stream):
        if i == 900:
            py.bind(session)
            cc.bind(session)
        want = py.accept_python(msg)
        got = cc.accept(_frame_of(msg))
        _same(got, want)
        assert dataclasses.asdict(cc.rx) == dataclasses.asdict(py.rx), (i, msg)
        assert [m.last for m in cc._monitors.values()] == [m.last for m in py._monitors.values()]
    assert seen_cc == seen_py and len(seen_py) > 20
    assert py.rx.accepted > 300 and all(v > 0 for v in py.rx.rejected.values()) and py.rx.ignored > 50
    assert py.rx.lost > 0 and py.rx.foreign > 20


def test_a_hook_that_raises_propagates_after_the_counts() -> None:
    """As in Python: the foreign frame is counted, then the on_foreign hook's exception comes out."""
    py, cc = Endpoint(None, CONTROLLER_NODE, CODEC, session=1), Endpoint(FrameSink(), CONTROLLER_NODE, CODEC,
                                                                         session=1)

    def boom(payload) -> None:
        raise RuntimeError(f"hook {payload.session}")

    py.on_foreign = cc.on_foreign = boom
    msg = Endpoint(None, PLANT_NODE, CODEC, session=2).encode(Measurement(1, (0.0, 0.0)))
    for ep, frame in ((py, msg), (cc, _frame_of(msg))):
        with pytest.raises(RuntimeError, match="hook 2"):
            ep.accept(frame)
    assert dataclasses.asdict(cc.rx) == dataclasses.asdict(py.rx) and cc.rx.foreign == 1


def test_a_session_the_contract_cannot_carry_takes_the_python_checks() -> None:
    """An endpoint session outside 0..65535 (never valid, but settable) leaves every frame to Python."""
    cc = Endpoint(FrameSink(), CONTROLLER_NODE, CODEC, session=1)
    frame = _frame_of(Endpoint(None, PLANT_NODE, CODEC, session=1).encode(Measurement(1, (0.0, 0.0))))
    cc.session = 1 << 20
    assert cc._fast.accept(frame) is NotImplemented
    assert cc.accept(frame) is None and cc.rx.foreign == 1


# ------------------------------------------------------------------------------------------------ on a ring
def test_fused_and_python_endpoints_on_one_channel_see_the_same(bus_dir: Path, monkeypatch) -> None:
    """One sender, two controllers on the same ring -- one compiled and fused (one C call per frame),
    one on the Python path -- receive the same payloads with the same counters; their answers reach a
    compiled master alike; compiled and Python buses share the ring both ways."""
    monkeypatch.setenv("ROTORBUS_FRAME_PATH", "python")
    py_bus, tx_bus = RotorBus("mix"), RotorBus("mix")
    monkeypatch.setenv("ROTORBUS_FRAME_PATH", "compiled")
    cc_bus = RotorBus("mix")
    master_bus = None
    try:
        assert (py_bus.frame_path, cc_bus.frame_path) == ("python", "compiled")
        sender = Endpoint(tx_bus, PLANT_NODE, CODEC, session=9)
        py, cc = Endpoint(py_bus, CONTROLLER_NODE, CODEC, session=9), Endpoint(cc_bus, CONTROLLER_NODE, CODEC,
                                                                               session=9)
        assert (py.frame_path, cc.frame_path, cc._fast.fused) == ("python", "compiled", True)
        stream = _stream(np.random.default_rng(8), 9)[:600]
        for msg in stream:
            tx_bus.send(msg)
        got_py, got_cc = [], []
        while (p := py.receive(0.2)) is not None:
            got_py.append(p)
        while (p := cc.receive(0.2)) is not None:
            got_cc.append(p)
        assert len(got_py) > 100
        for a, b in zip(got_cc, got_py, strict=True):
            _same(a, b)
        assert dataclasses.asdict(cc.rx) == dataclasses.asdict(py.rx)
        master_bus = RotorBus("mix")  # hears what is sent from now on
        master = PlantLink(master_bus, CODEC, session=9)
        assert master.endpoint.frame_path == "compiled"
        for k in range(50):
            if k == 25:  # the other controller, with its own E2E counter
                master.endpoint.bind(9)
            cmd = Command(k, (0.25 * k, -1.0), (k % 3 == 0, False), False)
            (cc if k >= 25 else py).send(cmd)
            _same(master.endpoint.receive(2.0), CODEC.decode(CODEC.command, CODEC.encode_command(cmd, 0, 9)))
        sender.send(Measurement(1, (1e-5, 0.0)))
        assert py_bus.recv(1.0).is_rx and type(cc_bus.recv_frame(1.0)) is Frame
    finally:
        for bus in (py_bus, tx_bus, cc_bus, master_bus):
            if bus is not None:
                bus.shutdown()


def test_frames_and_messages_carry_the_same_fields(bus_dir: Path) -> None:
    """recv_frame and recv (python-can Message) on compiled buses agree field by field with what was sent."""
    with RotorBus("fields", frame_path="compiled") as a, RotorBus("fields", frame_path="compiled") as b, \
            RotorBus("fields", frame_path="python") as c:
        sent = [Frame(0x123, bytes(range(64)), is_fd=True, bitrate_switch=True, error_state_indicator=True),
                Frame(0x1ABCDEF, b"\x01\x02", is_extended_id=True), Frame(0x7, b"", is_remote_frame=True, dlc=4)]
        for f in sent:
            a.send_frame(f)
        for f in sent:
            got = b.recv_frame(1.0)
            msg = c.recv(1.0)
            for name in ("arbitration_id", "data", "dlc", "is_extended_id", "is_remote_frame", "is_error_frame",
                         "is_fd", "bitrate_switch", "error_state_indicator", "is_rx", "channel"):
                assert getattr(got, name) == getattr(msg, name) == (
                    getattr(f, name) if name not in ("is_rx", "channel") else getattr(msg, name)), name
            assert got.is_rx and got.channel == "fields" and got.timestamp == msg.timestamp > 0
            assert got.to_message().equals(msg, timestamp_delta=0.0)
        with pytest.raises(ValueError, match="classic CAN frame cannot carry 9"):
            Frame(1, bytes(9))
        with pytest.raises(ValueError, match="out of range"):
            Frame(0x800, b"")
        assert sent[0].with_data(b"\xff" * 64).data == b"\xff" * 64 and sent[0].with_data(b"\xff").dlc == 1
    for op in (lambda: a.send_frame(sent[1]), lambda: a.recv_frame(0.0)):  # after shutdown: python-can's error
        with pytest.raises(can.CanOperationError, match="ring is closed"):
            op()


def test_a_writer_wakes_a_sleeping_compiled_reader_and_skips_the_wake_when_none_sleeps(bus_dir: Path) -> None:
    """The sleepers handshake: no wake-up system call while nobody sleeps, exactly one per frame for a
    reader asleep on the futex; a Python (uncounted) reader on the channel makes every append wake."""
    with RotorBus("wake", frame_path="compiled") as a, RotorBus("wake", frame_path="compiled") as b:
        port = a.frame_port
        before = port.stats()
        a.send_frame(Frame(1, b"x"))
        assert port.stats()["wakes_skipped"] == before["wakes_skipped"] + 1
        assert port.stats()["wakes"] == before["wakes"]
        assert b.recv_frame(0.0).data == b"x"
        got: list = []
        reader = threading.Thread(target=lambda: got.append(b.recv_frame(10.0)))
        reader.start()
        sleepers = memoryview(a._ring._mm).cast("I")[56 // 4]
        deadline = time.monotonic() + 5.0
        while memoryview(a._ring._mm).cast("I")[56 // 4] == sleepers and time.monotonic() < deadline:
            time.sleep(0.001)
        t0 = time.monotonic()
        a.send_frame(Frame(2, b"y"))
        reader.join(5.0)
        assert got and got[0].data == b"y" and time.monotonic() - t0 < 0.9  # woken, not the 1 s re-check
        assert port.stats()["wakes"] == before["wakes"] + 1
        with RotorBus("wake", frame_path="python"):
            n = port.stats()["wakes"]
            a.send_frame(Frame(3, b"z"))
            assert port.stats()["wakes"] == n + 1


def test_an_endpoint_behind_a_wrapper_is_never_fused(bus_dir: Path) -> None:
    """Fault injection and frame logging see every frame: through a TapBus the endpoint is compiled but
    sends and receives by the tap's send_frame/recv_frame; a wrapper that only forwards attributes gets
    the generic path."""
    from cosim.run.tapbus import FaultPlan, TapBus

    with RotorBus("tap") as inner, RotorBus("tap") as peer:
        logged = []
        tap = TapBus(inner, on_frame=lambda m, rx: logged.append((m, rx)), faults=FaultPlan())
        ep = Endpoint(tap, PLANT_NODE, CODEC, session=5)
        assert ep.frame_path == "compiled" and not ep._fast.fused
        ep.send(Measurement(1, (0.0, 0.0)))
        other = Endpoint(peer, CONTROLLER_NODE, CODEC, session=5)
        assert isinstance(other.receive(1.0), Measurement)
        other.send(Command(1, (1.0, 2.0)))
        assert isinstance(ep.receive(1.0), Command)
        assert [(type(m), rx) for m, rx in logged] == [(Frame, False), (Frame, True)]

        class Forwarder:
            def __init__(self, bus) -> None:
                self.bus = bus

            def __getattr__(self, name):
                return getattr(self.bus, name)

        assert Endpoint(Forwarder(inner), PLANT_NODE, CODEC).frame_path == "python"


def test_faults_hit_frames_as_they_hit_messages(bus_dir: Path) -> None:
    """Same seed, same traffic: the TapBus drops, corrupts, duplicates and delays raw frames exactly as
    python-can Messages, and logs the same bytes."""
    from cosim.run.tapbus import FaultPlan, TapBus

    plan = FaultPlan(drop=0.2, duplicate=0.2, corrupt=0.3, delay=0.1, delay_s=0.0, seed=3)
    msgs = [Endpoint(None, PLANT_NODE, CODEC, session=1).encode(Measurement(k, (1e-6 * k, 0.0))) for k in range(300)]
    runs = []
    for raw in (False, True):
        with RotorBus(f"faults{raw}") as a, RotorBus(f"faults{raw}") as b:
            log = []
            tap = TapBus(a, on_frame=lambda m, rx, log=log: log.append((bytes(m.data), rx)), faults=plan,
                         sleep=lambda s: None)
            for m in msgs:
                tap.send_frame(_frame_of(m)) if raw else tap.send(m)
            arrived = []
            while (f := b.recv(0.1)) is not None:
                arrived.append(bytes(f.data))
            runs.append((log, arrived, tap.counts.to_dict()))
    assert runs[0] == runs[1]
    assert all(runs[0][2][k] > 0 for k in ("dropped", "duplicated", "corrupted", "delayed"))


def test_receive_with_a_deadline_stops_at_the_earlier_of_deadline_and_timeout(bus_dir: Path) -> None:
    """On the fused, the wrapped and the Python path alike: an absolute time.monotonic() deadline ends the
    wait, a shorter timeout ends it first, and a frame already there is taken at once."""
    from cosim.run.tapbus import FaultPlan, TapBus

    with RotorBus("dl", frame_path="compiled") as fused_bus, RotorBus("dl", frame_path="python") as py_bus, \
            RotorBus("dl", frame_path="compiled") as tapped, RotorBus("dl") as sender_bus:
        tap = TapBus(tapped, on_frame=lambda m, rx: None, faults=FaultPlan())
        eps = [Endpoint(b, CONTROLLER_NODE, CODEC, session=4) for b in (fused_bus, py_bus, tap)]
        assert [(e.frame_path, e._fast is not None and e._fast.fused) for e in eps] == \
            [("compiled", True), ("python", False), ("compiled", False)]
        for ep in eps:
            t0 = time.monotonic()
            assert ep.receive(5.0, deadline=t0 + 0.05) is None
            assert 0.05 <= time.monotonic() - t0 < 0.5
            t0 = time.monotonic()
            assert ep.receive(0.05, deadline=t0 + 5.0) is None
            assert 0.05 <= time.monotonic() - t0 < 0.5
            t0 = time.monotonic()
            assert ep.receive(None, deadline=t0 - 1.0) is None and time.monotonic() - t0 < 0.05
        Endpoint(sender_bus, PLANT_NODE, CODEC, session=4).send(Measurement(3, (0.0, 0.0)))
        for ep in eps:
            got = ep.receive(None, deadline=time.monotonic())
            assert isinstance(got, Measurement) and got.sample_index == 3
