"""One node's side of the contract over a python-can bus, and the master's link with pairing.

Pairing (docs/bus.md, "Sessions"): every frame carries the session id of its master-controller
pair. The master picks a session no one else uses on the bus, announces it in its PlantStatus
heartbeat and sends every frame with it; its controller is either told the session on its
command line (a child it starts) or binds to it when the master asks for any free controller
(``pair_request``). Frames of another session are foreign: dropped before the E2E counter
check, counted by session, never acted on.
"""

from __future__ import annotations

import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import can

from buscontract import fastpath
from buscontract.codec import Codec, FrameRejected, RejectReason
from buscontract.e2e import CounterMonitor, RollingCounter
from buscontract.messages import (
    Command,
    ControllerStatus,
    Measurement,
    Payload,
    PlantState,
    PlantStatus,
)
from buscontract.spec import PLANT_NODE

SESSION_MAX = 0xFFFF


class ContractMismatchError(RuntimeError):
    """The other node speaks another bus contract version (one-line reason)."""


class ControllerExitedError(RuntimeError):
    """The controller process ended while the master waited for it."""


@dataclass
class RxCounters:
    """Receive-side bookkeeping of one endpoint.

    ``foreign`` counts valid contract frames of another session (their sessions in
    ``foreign_sessions``); ``ignored`` frames of this node's own kind in its own session.
    """

    received: int = 0
    accepted: int = 0
    ignored: int = 0
    lost: int = 0
    foreign: int = 0
    foreign_sessions: dict[int, int] = field(default_factory=dict)
    rejected: dict[str, int] = field(
        default_factory=lambda: {reason.value: 0 for reason in RejectReason}
    )

    @property
    def rejected_total(self) -> int:
        """Sum over all reject reasons."""
        return sum(self.rejected.values())


def random_session(avoid: set[int] | frozenset[int] = frozenset()) -> int:
    """A random session id in 1..65535 not in ``avoid``."""
    while True:
        s = 1 + secrets.randbelow(SESSION_MAX)
        if s not in avoid:
            return s


class Endpoint:
    """Encode/send the frames ``node`` owns, validate/decode the frames it consumes.

    Each sent frame gets the next value of that frame's own E2E rolling counter and this
    endpoint's ``session``. Each received frame is checked (format, id, DLC, CRC), then its
    session: a frame of another session is foreign (counted in :attr:`rx`, handed to
    ``on_foreign`` if set, dropped); then its counter (a repeat is dropped, a skip counted as
    lost). Contract frames of ``node``'s own kind (e.g. its echo) are counted as ignored.

    Frame path (:mod:`buscontract.fastpath`): on a bus that carries raw frames (a compiled ``RotorBus``,
    or a ``TapBus`` around one) the hot frames (measurements, commands) are encoded, checked and decoded
    in C, on this endpoint's own state, so both paths can take turns; ``frame_path`` says which one this
    endpoint uses. :meth:`send` then returns a ``Frame`` and :meth:`receive` takes frames by
    ``recv_frame`` (straight from the ring when the bus is a ``RotorBus`` itself). The Python checks,
    :meth:`accept_python`, stay the oracle.
    """

    def __init__(self, bus: can.BusABC | None, node: str, codec: Codec | None = None,
                 rx: RxCounters | None = None, session: int = 0) -> None:
        self.bus = bus
        self.node = node
        self.codec = codec if codec is not None else Codec()
        self.rx = rx if rx is not None else RxCounters()
        self.sent = 0
        self.session = session
        self.on_foreign: Callable[[Payload], None] | None = None
        frames = self.codec.contract.frames.values()
        self._own = {f.frame_id for f in frames if f.sender == node}
        self._tx = {f.name: RollingCounter() for f in frames if f.sender == node}
        self._monitors = {f.frame_id: CounterMonitor() for f in frames if f.sender != node}
        self.frame_path = fastpath.PYTHON
        self._fast = None  # buscontract._fastpath.Link
        self._frames = None  # the bus's raw-frame interface (send_frame / recv_frame)
        fastpath.attach(self)

    def bind(self, session: int) -> None:
        """Join ``session``: its frames are accepted from now on, counters start afresh."""
        self.session = session
        for monitor in self._monitors.values():
            monitor.reset()

    def encode(self, payload: Payload) -> can.Message:
        """Encode ``payload`` with this node's next counter for that frame and its session."""
        spec = self.codec.spec_of(payload)
        counter = self._tx.get(spec.name)
        if counter is None:
            raise ValueError(f"node {self.node} does not send {spec.name} frames")
        _, data = self.codec.encode(payload, counter.next(), self.session)
        return self.codec.to_message(spec, data)

    def send(self, payload: Payload) -> can.Message:
        """Encode and send ``payload``; returns the message sent (a ``Frame`` on the compiled path)."""
        if self._fast is not None:
            frame = self._send_frame(payload)
            self.sent += 1
            return frame
        msg = self.encode(payload)
        if self.bus is None:
            raise RuntimeError("this endpoint has no bus (encode/accept only)")
        self.bus.send(msg)
        self.sent += 1
        return msg

    def _send_frame(self, payload: Payload):  # noqa: ANN202 - a fastpath.Frame
        """The compiled path: one C call encodes a hot frame (and appends it when fused)."""
        fast = self._fast
        got = fast.send(payload) if fast.fused else fast.encode(payload)
        if type(got) is fastpath.Frame:
            if not fast.fused:
                self._frames.send_frame(got)
            return got
        if got is NotImplemented:  # a status frame: the Python codec with its own counter
            msg = self.encode(payload)
            spec = self.codec.spec_for_id(msg.arbitration_id)
            data = msg.data
        else:  # a hot frame the C side leaves to the Python codec (it raises, or encodes) with its counter
            spec, data = self.codec.encode(payload, got, self.session)
        frame = fastpath.Frame(spec.frame_id, bytes(data), is_extended_id=spec.is_extended, is_fd=spec.is_fd,
                               bitrate_switch=spec.bitrate_switch)
        self._frames.send_frame(frame)
        return frame

    def accept(self, msg: can.Message) -> Payload | None:
        """Check and decode a received frame; None when it was rejected, foreign or ignored.

        A ``Frame`` of a hot kind is checked in C when this endpoint has the compiled path; anything else
        by :meth:`accept_python`.
        """
        if self._fast is not None and type(msg) is fastpath.Frame:
            payload = self._fast.accept(msg)
            if payload is not NotImplemented:
                return payload
        return self.accept_python(msg)

    def accept_python(self, msg: can.Message) -> Payload | None:
        """The Python checks and decode of :meth:`accept` (the oracle of the compiled path)."""
        rx = self.rx
        rx.received += 1
        try:
            spec = self.codec.validate(msg)
            payload = self.codec.decode(spec, msg.data)
            if payload.session != self.session:
                rx.foreign += 1
                rx.foreign_sessions[payload.session] = rx.foreign_sessions.get(payload.session, 0) + 1
                if self.on_foreign is not None:
                    self.on_foreign(payload)
                return None
            if spec.frame_id in self._own:
                rx.ignored += 1
                return None
            lost = self._monitors[spec.frame_id].check(msg.data[2])
            if lost < 0:
                raise FrameRejected(RejectReason.COUNTER, f"{spec.name}: repeated counter")
        except FrameRejected as exc:
            rx.rejected[exc.reason.value] += 1
            return None
        rx.lost += lost
        rx.accepted += 1
        return payload

    def receive(self, timeout: float | None, *, deadline: float | None = None) -> Payload | None:
        """Wait up to ``timeout`` s, and not past ``deadline`` (a ``time.monotonic()`` value), for the next
        accepted frame (None when the earlier of the two has passed)."""
        if self.bus is None:
            raise RuntimeError("this endpoint has no bus (encode/accept only)")
        if timeout is not None:
            end = time.monotonic() + timeout
            deadline = end if deadline is None else min(deadline, end)
        if deadline is not None:
            timeout = max(deadline - time.monotonic(), 0.0)
        fast = self._fast
        if fast is not None and fast.fused:
            while True:  # hot frames: accepted (or dropped and counted) inside one C call
                got = fast.receive(deadline=deadline)
                if type(got) is not fastpath.Frame:
                    return got
                payload = self.accept_python(got)
                if payload is not None:
                    return payload
                if deadline is not None and deadline - time.monotonic() <= 0:
                    return None
        recv = self.bus.recv if fast is None else self._frames.recv_frame
        left = timeout
        while True:
            msg = recv(left)
            if msg is None:
                return None
            payload = self.accept(msg)
            if payload is not None:
                return payload
            if deadline is not None:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None


class PlantLink:
    """The co-simulation master's side: session, heartbeat, measurements out, commands in.

    ``session`` (default: random) is used by every frame; :meth:`listen` picks another if the
    bus already carries it. The master heartbeat PlantStatus goes out every
    ``heartbeat_period`` s (the DBC's cycle time) from :meth:`wait_for_controller` and
    :meth:`wait_command`, and piggybacked on :meth:`send_measurement`; :meth:`finish` sends STOP.
    """

    def __init__(self, bus: can.BusABC, codec: Codec | None = None, session: int | None = None,
                 sample_rate: float = 0.0, heartbeat_period: float | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.endpoint = Endpoint(bus, PLANT_NODE, codec,
                                 session=random_session() if session is None else session)
        codec = self.endpoint.codec
        self.version = codec.contract.version
        self.sample_rate = sample_rate
        self.heartbeat_period = codec.plant_status.cycle_time if heartbeat_period is None \
            else heartbeat_period
        self.clock = clock
        self.last_status: ControllerStatus | None = None
        self.unsolicited = 0
        self.last_unsolicited: Command | None = None
        self.heartbeats = 0
        self.mismatch: str | None = None
        self._state = PlantState.INIT
        self._pair_request = False
        self._last_index = 0
        self._next_heartbeat = -float("inf")

    # ------------------------------------------------------------------ session
    @property
    def session(self) -> int:
        """The session id of this run's frames."""
        return self.endpoint.session

    @property
    def foreign_frames(self) -> int:
        """Valid contract frames of other sessions received so far."""
        return self.endpoint.rx.foreign

    @property
    def foreign_sessions(self) -> dict[int, int]:
        """Frames received per foreign session (0: a free controller announcing itself)."""
        return dict(self.endpoint.rx.foreign_sessions)

    def listen(self, seconds: float) -> dict[int, int]:
        """Before start-up: watch the bus ``seconds`` s, return the foreign sessions seen.

        If one of them is this link's session, a fresh one is drawn that avoids them all.
        """
        deadline = self.clock() + seconds
        while (left := deadline - self.clock()) > 0:
            self.endpoint.receive(left)
        seen = self.foreign_sessions
        rx = self.endpoint.rx
        if rx.accepted or rx.ignored:  # someone else already sends with our session id
            self.endpoint.bind(random_session(set(seen) | {self.session}))
        return seen

    # ------------------------------------------------------------------ heartbeat
    def _heartbeat(self, now: float) -> None:
        self._next_heartbeat = now + self.heartbeat_period
        self.heartbeats += 1
        self.endpoint.send(PlantStatus(self._state, self.sample_rate, self._last_index,
                                       self.session, self.version, self._pair_request))

    def send_status(self, state: PlantState, sample_rate: float, sample_index: int) -> None:
        """Send a PlantStatus now (PlantState.STOP asks the controller to exit)."""
        self._state, self.sample_rate, self._last_index = state, sample_rate, sample_index
        self._heartbeat(self.clock())

    def finish(self) -> None:
        """The run is over: send PlantStatus STOP (the controller ends its session)."""
        self._state = PlantState.STOP
        self._pair_request = False
        self._heartbeat(self.clock())

    # ------------------------------------------------------------------ start-up
    def _check_version(self, msg: can.Message) -> None:
        why = self.endpoint.codec.status_mismatch(msg)
        if why is None:
            return
        if msg.arbitration_id != self.endpoint.codec.controller_status.frame_id:
            return
        if len(msg.data) == self.endpoint.codec.controller_status.length:
            status = self.endpoint.codec.decode(self.endpoint.codec.controller_status, msg.data)
            if status.session in (0, self.session):
                raise ContractMismatchError(f"controller: {why}")
        self.mismatch = why  # of unknown session: reported if no controller answers

    def wait_for_controller(self, timeout: float = 10.0, *, pair: bool = False,
                            alive: Callable[[], bool] | None = None) -> ControllerStatus:
        """Heartbeat INIT and wait until a ControllerStatus of this session arrives.

        ``pair``: ask any free controller on the bus to bind to this session (the
        controller was started on its own). ``alive()`` False (the controller process
        ended) raises :class:`ControllerExitedError` at once; a controller of another
        contract version raises :class:`ContractMismatchError`; else TimeoutError.
        """
        self._pair_request = pair
        bus = self.endpoint.bus
        deadline = self.clock() + timeout
        try:
            while (now := self.clock()) < deadline:
                if alive is not None and not alive():
                    raise ControllerExitedError("the controller process exited during start-up")
                if now >= self._next_heartbeat:
                    self._heartbeat(now)
                msg = bus.recv(max(0.0, min(deadline, self._next_heartbeat) - now))
                if msg is None:
                    continue
                self._check_version(msg)
                payload = self.endpoint.accept(msg)
                if isinstance(payload, ControllerStatus):
                    if payload.contract_version != self.version:  # same length, other content
                        raise ContractMismatchError(
                            f"controller speaks bus contract version {payload.contract_version}, "
                            f"this master version {self.version}")
                    self.last_status = payload
                    self._state = PlantState.RUNNING
                    return payload
        finally:
            self._pair_request = False
        seen = self.foreign_sessions
        detail = ""
        if self.mismatch:
            detail = f"; seen: {self.mismatch}"
        elif 0 in seen and not pair:
            detail = "; a free controller is on the bus (pair with it: external controller mode)"
        elif seen:
            detail = f"; frames of other sessions seen: {_sessions(seen)}"
        raise TimeoutError(f"no ControllerStatus frame of session 0x{self.session:04X} "
                           f"within {timeout:g} s{detail}")

    # ------------------------------------------------------------------ exchange
    def send_measurement(self, m: Measurement) -> None:
        """Send one measurement frame (and the heartbeat when it is due)."""
        now = self.clock()
        if now >= self._next_heartbeat:
            self._heartbeat(now)
        self._last_index = m.sample_index
        self.endpoint.send(m)

    def wait_command(self, sample_index: int, timeout: float = 1.0) -> Command:
        """Wait for the command echoing ``sample_index``; other commands are counted aside.

        The heartbeat goes on while it waits: a controller slow to answer (a loaded target) must not
        lose its master when ``timeout`` exceeds the controller's heartbeat timeout.
        """
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(
                    f"no ActuatorCommand for sample {sample_index} within {timeout} s"
                )
            now = self.clock()
            if now >= self._next_heartbeat:
                self._heartbeat(now)
            payload = self.endpoint.receive(min(left, max(self._next_heartbeat - now, 0.0)))
            if payload is None:
                continue
            if isinstance(payload, Command):
                if payload.sample_index == sample_index:
                    return payload
                self.unsolicited += 1  # e.g. a watchdog failsafe frame
                self.last_unsolicited = payload
            elif isinstance(payload, ControllerStatus):
                self.last_status = payload

    def exchange(self, m: Measurement, timeout: float = 1.0) -> Command:
        """Lock-step: send ``m`` and return the command answering it."""
        self.send_measurement(m)
        return self.wait_command(m.sample_index, timeout)

    def bus_report(self) -> dict:
        """Session, foreign-traffic figures and the master's frame path for a run summary."""
        return {"session": self.session, "foreign_frames": self.foreign_frames,
                "foreign_sessions": {f"0x{s:04X}": n for s, n in sorted(self.foreign_sessions.items())},
                "heartbeats_sent": self.heartbeats, "frame_path": self.endpoint.frame_path}


def _sessions(seen: dict[int, int]) -> str:
    return ", ".join(f"0x{s:04X} ({n} frames)" for s, n in sorted(seen.items()))


def foreign_traffic_warning(seen: dict[int, int]) -> str | None:
    """One line about other pairs' traffic on the bus (None when there was none)."""
    if not seen:
        return None
    free = " (0x0000 = a free controller)" if 0 in seen else ""
    return (f"other traffic on this bus: sessions {_sessions(seen)}{free}; "
            "its frames are ignored and counted")
