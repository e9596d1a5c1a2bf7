"""The checker's side of the bus: buscontract's PlantLink and Endpoint, with every frame recorded in a Trace.

:class:`TracingEndpoint` is the master's :class:`~buscontract.endpoint.Endpoint` (its receive checks,
counters and sessions) that also records each frame it sends and receives, and what its receive checks
made of it. :class:`Master` drives the controller through a :class:`~buscontract.endpoint.PlantLink` (the
session, the PlantStatus heartbeat, pairing): good measurements, frames broken on purpose (each with the
effect the contract gives it), lock-step exchanges and real-time streams.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import can

from buscontract import e2e
from buscontract.codec import Codec
from buscontract.endpoint import Endpoint, PlantLink
from buscontract.messages import (
    Command,
    ControllerMode,
    ControllerState,
    ControllerStatus,
    Measurement,
    Payload,
    PlantState,
    PlantStatus,
)
from buscontract.spec import COMMAND, CONTROLLER_NODE, CONTROLLER_STATUS, PLANT_NODE
from cosim.conformance.diagnose import session_of
from cosim.conformance.reference import Reference
from cosim.conformance.spec import ControllerSpec
from cosim.conformance.trace import ACCEPTED, FOREIGN, IGNORED, Received, Sent, Trace

U_MAX = 1.3e-3  # largest displacement the checker sends [m] (the frame carries +-1.342 mm)


class TracingEndpoint(Endpoint):
    """The master's Endpoint (node PLANT) recording every frame it sends and receives in ``trace``."""

    def __init__(self, bus: can.BusABC, codec: Codec, session: int, trace: Trace,
                 clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__(bus, PLANT_NODE, codec, session=session)
        self.trace = trace
        self.clock = clock
        self._ctrl_ids = {f.frame_id for f in codec.contract.frames.values() if f.sender == CONTROLLER_NODE}
        self._plant_ids = {f.frame_id for f in codec.contract.frames.values() if f.sender != CONTROLLER_NODE}
        self._foreign: Payload | None = None
        self.on_foreign = self._keep_foreign

    def _keep_foreign(self, payload: Payload) -> None:
        self._foreign = payload

    def send(self, payload: Payload) -> can.Message:
        msg = super().send(payload)
        self.trace.sent.append(Sent(self.clock(), msg, ACCEPTED, type(payload).__name__))
        return msg

    def accept(self, msg: can.Message) -> Payload | None:
        rx = self.rx
        foreign, ignored, lost, rejected = rx.foreign, rx.ignored, rx.lost, dict(rx.rejected)
        self._foreign = None
        payload = super().accept(msg)
        reason = None
        decoded = payload
        if payload is None:
            if rx.foreign != foreign:
                reason = FOREIGN
                decoded = self._foreign
            elif rx.ignored != ignored:
                reason = IGNORED
            else:
                reason = next((k for k, v in rx.rejected.items() if v != rejected[k]), "format")
        self.trace.received.append(Received(self.clock(), msg, decoded, reason, rx.lost - lost,
                                            self._attribute(msg, reason)))
        return payload

    def _attribute(self, msg: can.Message, reason: str | None) -> bool:
        """True when the frame is the controller's under test; else it is noted as other traffic."""
        fid = None if msg.is_extended_id else msg.arbitration_id
        other = None
        if fid in self._plant_ids:
            other = "frames of another master"
        elif reason == FOREIGN and fid in self._ctrl_ids:
            spec = self.codec.spec_for_id(fid)
            theirs = session_of(bytes(msg.data), spec, self.codec)
            if theirs and theirs != self.session:
                other = f"session 0x{theirs:04X}"
            elif theirs == 0 and spec.name == CONTROLLER_STATUS and self.trace.handshake_at is not None:
                other = "a free controller (session 0)"
        elif reason is not None and fid in self._ctrl_ids:
            spec = self.codec.spec_for_id(fid)
            theirs = session_of(bytes(msg.data), spec, self.codec)
            if theirs not in (None, 0, self.session):
                other = f"session 0x{theirs:04X}"
        if other is None:
            return True
        self.trace.third_party[other] = self.trace.third_party.get(other, 0) + 1
        return False


class Master:
    """The checker playing the co-simulation master towards the controller under test.

    Built on :class:`~buscontract.endpoint.PlantLink` (session, heartbeat, pairing) with a
    :class:`TracingEndpoint`. The heartbeat (PlantStatus ``state`` every period) goes on in every wait
    unless ``heartbeat_on`` is cleared. Accepted measurements are the controller's law evaluations, recorded in
    ``reference`` (which says the command due for each).
    """

    def __init__(self, bus: can.BusABC, spec: ControllerSpec, codec: Codec | None = None,
                 session: int | None = None, alive: Callable[[], bool] | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.bus = bus
        self.spec = spec
        self.clock = clock
        self.trace = Trace()
        self.link = PlantLink(bus, codec, session=session, sample_rate=spec.sample_rate, clock=clock)
        self.codec = self.link.endpoint.codec
        self.endpoint = TracingEndpoint(bus, self.codec, self.link.session, self.trace, clock)
        self.link.endpoint = self.endpoint  # the link's heartbeat and receive checks now leave a trace
        self.alive = alive if alive is not None else (lambda: True)
        self.heartbeat_on = True
        self.state = PlantState.INIT
        self.next_heartbeat = 0.0
        self.heartbeat_period = self.link.heartbeat_period or 0.1
        self.next_index = 0
        self.reference = Reference(spec, self.codec)
        self.last_counter: int | None = None  # the measurement counter last used
        self.last_good_counter: int | None = None  # that of the last measurement the controller accepts
        self.missed_in_row = 0
        self.first_miss: Sent | None = None  # the first good measurement left unanswered
        self.last_sent_at = 0.0
        self.pacing_late = 0  # real time: measurements the checker itself sent more than a sample late

    @property
    def session(self) -> int:
        return self.link.session

    # ------------------------------------------------------------------ heartbeat
    def heartbeat(self, slack: float = 0.0) -> None:
        """Send the PlantStatus heartbeat if it is due (``slack`` s overdue: waits send it late, so that it goes
        out just before a measurement and no heartbeat is in flight when the controller reports its counters)."""
        now = self.clock()
        if self.heartbeat_on and now >= self.next_heartbeat + slack:
            self.next_heartbeat = now + self.heartbeat_period
            self.link.send_status(self.state, self.spec.sample_rate, max(self.next_index - 1, 0) & 0xFFFFFFFF)

    def set_state(self, state: PlantState) -> None:
        """Say ``state`` in the heartbeat from now on, starting with one PlantStatus at once."""
        self.state = state
        self.next_heartbeat = 0.0
        self.heartbeat()

    # ------------------------------------------------------------------ receive
    def poll(self, timeout: float) -> Received | None:
        """The next frame received within ``timeout`` s (accepted or dropped), heartbeat going."""
        deadline = self.clock() + timeout
        slack = self.heartbeat_period / 2
        while True:
            self.heartbeat(slack)
            now = self.clock()
            left = deadline - now
            wait = min(left, self.next_heartbeat + slack - now) if self.heartbeat_on else left
            msg = self.bus.recv(max(wait, 0.0))
            if msg is not None:
                self.endpoint.accept(msg)
                r = self.trace.received[-1]
                if self.spec.realtime and r.command is not None and r.command.failsafe and r.from_controller:
                    self.reference.reset_at(len(self.reference.history))  # a real-time trip empties the line
                return r
            if self.clock() >= deadline:
                return None

    def listen(self, seconds: float) -> None:
        """Receive (and record) whatever comes for ``seconds``, heartbeat going."""
        deadline = self.clock() + seconds
        while (left := deadline - self.clock()) > 0:
            self.poll(left)

    def wait_command(self, sent: Sent, timeout: float) -> Command | None:
        """The first non-failsafe command echoing ``sent``'s SampleIndex, or None after ``timeout`` s."""
        deadline = self.clock() + timeout
        while (left := deadline - self.clock()) > 0:
            r = self.poll(min(left, 0.1))
            if r is None:
                if not self.alive():
                    return None
                continue
            cmd = r.command
            if cmd is not None and r.from_controller and cmd.sample_index == sent.index and not cmd.failsafe:
                return cmd
        return None

    def next_status(self, timeout: float, feed: bool = True) -> ControllerStatus | None:
        """The first ControllerStatus received after this call (``feed``: keep measurements flowing meanwhile)."""
        deadline = self.clock() + timeout
        n = len(self.trace.received)
        next_feed = self.clock()
        while (left := deadline - self.clock()) > 0:
            if feed and self.clock() >= next_feed:
                next_feed = self.feed()
            self.poll(min(left, max(next_feed - self.clock(), 0.0)) if feed else min(left, 0.1))
            for r in self.trace.received[n:]:
                if r.status is not None and r.from_controller:
                    return r.status
            n = len(self.trace.received)
            if not self.alive():
                return None
        return None

    def idle(self, seconds: float, feed: bool = True) -> None:
        """Wait ``seconds``; ``feed``: keep the controller's watchdog fed with zero measurements meanwhile."""
        deadline = self.clock() + seconds
        next_feed = self.clock()
        while (left := deadline - self.clock()) > 0:
            if feed and self.clock() >= next_feed:
                next_feed = self.feed()
            self.poll(min(left, max(next_feed - self.clock(), 0.0)) if feed else left)

    def feed(self) -> float:
        """One zero measurement to feed the watchdog (lock-step: answered; real time: one sample); next feed time."""
        if self.spec.realtime:
            self.send_measurement((0.0, 0.0))
            return self.last_sent_at + 1.0 / self.spec.sample_rate
        sent = self.send_measurement((0.0, 0.0))  # its reply is judged with the others (one answer each)
        self.wait_command(sent, min(self.reply_wait, max(0.5, 2 * self.spec.command_timeout)))
        return self.clock() + min(0.02, self.spec.watchdog / 4)

    # ------------------------------------------------------------------ send
    def put(self, msg: can.Message, effect: str, label: str, index: int | None = None,
            u: tuple[float, float] | None = None) -> Sent:
        """Send ``msg`` as is and record what the controller must make of it."""
        self.heartbeat()
        t = self.clock()
        self.bus.send(msg)
        sent = Sent(t, msg, effect, label, index, u)
        if u is not None:
            sent.evaluation = self.reference.add(u)
            if self.trace.first_measurement_at is None:
                self.trace.first_measurement_at = t
        self.trace.sent.append(sent)
        self.last_sent_at = t
        return sent

    def encode_measurement(self, u: tuple[float, float], index: int, counter: str | int = "next",
                           session: int | None = None) -> can.Message:
        """A PlantMeasurement frame; ``counter`` "next" (the endpoint's next, consumed), "peek" (that value, not
        consumed), "previous" (that of the last good measurement: a repeat for the controller) or a number."""
        m = Measurement(index & 0xFFFFFFFF, u, 0.0)
        if counter == "next" and session is None:
            msg = self.endpoint.encode(m)
            self.last_counter = msg.data[2]
            return msg
        if counter in ("next", "peek"):
            value = 0 if self.last_counter is None else (self.last_counter + 1) % 256
            if counter == "next":
                self.skip_counters(1)
        elif counter == "previous":
            value = self.last_good_counter if self.last_good_counter is not None else 0
        else:
            value = int(counter) % 256
        data = self.codec.encode_measurement(m, value, self.session if session is None else session)
        return self.codec.to_message(self.codec.measurement, data)

    def skip_counters(self, n: int) -> None:
        """Consume ``n`` measurement counter values without sending (the next frame shows a gap of ``n``)."""
        for _ in range(n):
            self.last_counter = self.endpoint.encode(Measurement(0, (0.0, 0.0), 0.0)).data[2]

    def decoded(self, u: tuple[float, float]) -> tuple[float, float]:
        """``u`` as the controller decodes it from the frame."""
        data = self.codec.encode_measurement(Measurement(0, u, 0.0), 0, self.session)
        return self.codec.decode(self.codec.measurement, data).u_yf  # type: ignore[union-attr]

    def send_measurement(self, u: tuple[float, float], index: int | None = None) -> Sent:
        """A good measurement (the next SampleIndex unless given); it is a law evaluation of the controller."""
        idx = self.next_index if index is None else index
        self.next_index = (idx + 1) & 0xFFFFFFFF
        msg = self.encode_measurement(u, idx)
        self.last_good_counter = msg.data[2]
        return self.put(msg, ACCEPTED, "measurement", idx & 0xFFFFFFFF, self.decoded(u))

    def inject(self, msg: can.Message, effect: str, label: str, index: int | None = None) -> Sent:
        """A frame the controller must drop (``effect``: the reason) or ignore."""
        return self.put(msg, effect, label, index)

    def exchange(self, u: tuple[float, float], index: int | None = None) -> tuple[Sent, Command | None]:
        """Lock-step: a good measurement and the command answering it (None after the reply timeout)."""
        sent = self.send_measurement(u, index)
        cmd = self.wait_command(sent, self.reply_wait)
        self.missed_in_row = 0 if cmd is not None else self.missed_in_row + 1
        if cmd is None and self.first_miss is None:
            self.first_miss = sent
        return sent, cmd

    @property
    def reply_wait(self) -> float:
        """How long to wait for a reply: the reply timeout, shorter once one was missed (it still tells a reply
        later than the master's deadline from none), 0.05 s once three in a row were."""
        if self.unresponsive:
            return 0.05
        if self.first_miss is None:
            return self.spec.reply_timeout
        return min(self.spec.reply_timeout, max(0.5, 2 * self.spec.command_timeout))

    @property
    def unresponsive(self) -> bool:
        """True after three measurements in a row went unanswered (later waits are short)."""
        return self.missed_in_row >= 3

    def stream(self, points: list[tuple[float, float]], indices: list[int] | None = None) -> list[Sent]:
        """Real time: one good measurement per sample at the sample rate, receiving in between."""
        period = 1.0 / self.spec.sample_rate
        out = []
        t0 = self.clock()
        for k, u in enumerate(points):
            target = t0 + k * period
            while (left := target - self.clock()) > 0:
                self.poll(left)
            if self.clock() - target > period:
                self.pacing_late += 1
            out.append(self.send_measurement(u, None if indices is None else indices[k]))
        return out

    def drive(self, points: list[tuple[float, float]], indices: list[int] | None = None,
              stop_on_miss: bool = True) -> list[tuple[Sent, Command | None]]:
        """Send ``points`` as measurements and collect the answers: lock-step exchanges (stopping at the first
        measurement left unanswered, unless ``stop_on_miss`` is False), or a real-time stream (the answers received
        until all came or the reply wait ended, the stream going on with zeros meanwhile)."""
        if not self.spec.realtime:
            out = []
            for k, u in enumerate(points):
                out.append(self.exchange(u, None if indices is None else indices[k]))
                if out[-1][1] is None and stop_on_miss:
                    break
            return out
        sents = self.stream(points, indices)
        pending = {s.index for s in sents}
        deadline = self.clock() + min(self.reply_wait, 0.5)
        n = next((i for i, r in enumerate(self.trace.received) if r.t >= sents[0].t), len(self.trace.received))
        while True:
            for r in self.trace.received[n:]:
                if r.command is not None and not r.command.failsafe:
                    pending.discard(r.command.sample_index)
            n = len(self.trace.received)
            if not pending or self.clock() >= deadline:
                break
            self.idle(1.0 / self.spec.sample_rate)
        answers = self.trace.answers()
        pos = {id(s): i for i, s in enumerate(self.trace.sent)}
        out = []
        for s in sents:
            got = answers.get(pos[id(s)], [])
            out.append((s, got[0][1] if got else None))
        missing = [s for s, c in out if c is None]
        self.missed_in_row = len(missing) if len(missing) == len(out) else 0
        if missing and self.first_miss is None:
            self.first_miss = missing[0]
        return out

    def plant_status_frame(self, state: PlantState, *, session: int | None = None, version: int | None = None,
                           pair_request: bool = False, counter: int | None = None) -> can.Message:
        """A PlantStatus frame (another session or version for the checks; counter: the endpoint's next)."""
        s = self.session if session is None else session
        status = PlantStatus(state, self.spec.sample_rate, max(self.next_index - 1, 0), s,
                             self.link.version if version is None else version, pair_request)
        if counter is None and s == self.session:
            return self.endpoint.encode(status)
        data = self.codec.encode_plant_status(status, 0 if counter is None else counter, s)
        return self.codec.to_message(self.codec.plant_status, data)

    def next_status_counter(self) -> int:
        """The E2E counter the checker's next PlantStatus will carry (to give a foreign frame the same)."""
        last = next((s.msg for s in reversed(self.trace.sent)
                     if s.msg.arbitration_id == self.codec.plant_status.frame_id and not s.msg.is_extended_id
                     and len(s.msg.data) == self.codec.plant_status.length and s.effect == ACCEPTED), None)
        return 0 if last is None else (last.data[2] + 1) % 256

    def protect(self, data: bytearray, frame: str) -> bytearray:
        """Apply the E2E CRC of ``frame`` (a DBC frame name) to ``data`` in place."""
        return e2e.apply_profile5(data, self.codec.contract.frames[frame].data_id)


def own_kind_frames(master: Master) -> list[can.Message]:
    """An ActuatorCommand and a ControllerStatus of the checker's session, as a second controller would send."""
    codec = master.codec
    cmd = codec.encode_command(Command(0x7E000000, (0.5, -0.5)), 0x42, master.session)
    status = codec.encode_controller_status(
        ControllerStatus(ControllerState.RUNNING, ControllerMode.LOCKSTEP, contract_version=master.link.version),
        0x42, master.session)
    return [codec.to_message(codec.contract.frames[COMMAND], cmd),
            codec.to_message(codec.contract.frames[CONTROLLER_STATUS], status)]
