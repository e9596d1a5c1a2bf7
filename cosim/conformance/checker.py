"""Conformance check of a controller on the bus: drive it through a scripted sequence, judge each answer.

The checker plays the co-simulation master (node PLANT of rotor.dbc) towards whatever lock-step controller
listens on the bus -- the built-in one, the C example, a user's ECU -- and reports each check as passed or
failed; a failure names the frame and the expected and observed values. The reference for every answer is
the contract itself: the law f_i = sat(gamma * u_yf,i^3, +-F_max) of the measurement N samples earlier
(zero before), evaluated by controller.law.CubicLaw on the measurement as the controller decodes it, and
quantised as the ActuatorCommand frame carries it.

The checks, in the order they run:

``handshake``          a ControllerStatus of the checker's session arrives (E2E valid; a free controller pairs with
                       PlantStatus INIT + PairRequest), state not SHUTDOWN, mode LOCKSTEP, CtrlContractVersion
                       that of the DBC (a status frame of another length or version fails it in one line)
``sampling_delay``     the commands follow the measurements by exactly N samples (zero before, if fresh)
``law``                forces and flags at chosen unsaturated measurements, sign included
``saturation``         forces clipped to +-F_max with the saturation flags set
``e2e_bad_crc``, ``e2e_wrong_data_id``, ``e2e_repeated_counter``, ``e2e_wrong_length``, ``e2e_unknown_id``:
                       the frame is not acted on (no command for it, delay line untouched) and is counted in
                       the matching ControllerStatus counter
``e2e_skipped_counter`` the frame after a counter gap is used, and the gap counted as lost frames
``status_rate``        ControllerStatus at the configured period (median within 20 %)
``e2e_tx``             every frame the controller sent had a valid length, CRC and counter sequence
``watchdog``           when measurements stop, a zero-force Failsafe command follows in time, the status says
                       FAILSAFE, and the next measurement is answered normally again
``shutdown``           PlantStatus STOP brings a final ControllerStatus SHUTDOWN, then silence

All protocol knowledge of the checker (the session, the version, pairing, the PlantStatus heartbeat) sits in
:class:`Protocol`; the rest only sends measurements and reads commands and status frames. Frames of other
sessions are counted (``Probe.foreign_sessions``) and never judged.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import can

from buscontract import e2e
from buscontract.codec import Codec, FrameRejected, RejectReason
from buscontract.endpoint import random_session
from buscontract.messages import (
    Command,
    ControllerMode,
    ControllerState,
    ControllerStatus,
    Measurement,
    PlantState,
    PlantStatus,
)
from buscontract.spec import CONTROLLER_NODE, MEASUREMENT
from controller.law import ControlLaw, CubicLaw, LawError

U_MAX = 1.3e-3  # largest displacement the checker sends [m] (the frame carries +-1.342 mm)
BAD_INDEX = 0x7F000000  # sample indices of injected frames, far from the checker's own


@dataclass(frozen=True)
class ControllerSpec:
    """What the controller under test was configured with, and how patient the checker is.

    gamma [N/m^3], force_limit [N], delay_samples, sample_rate [Hz] (sent in PlantStatus), watchdog_timeout [s],
    status_period [s] (the ControllerStatus period, 0.1 s = the DBC cycle time), force_tolerance [N] (0: bit
    for bit), startup_timeout [s] (wait for the first ControllerStatus), reply_timeout [s] (wait per command),
    shutdown (end with PlantStatus STOP and check the shutdown).
    """

    gamma: float
    force_limit: float
    delay_samples: int = 0
    sample_rate: float = 5000.0
    watchdog_timeout: float = 1.0
    status_period: float = 0.1
    force_tolerance: float = 0.0
    startup_timeout: float = 10.0
    reply_timeout: float = 2.0
    shutdown: bool = True

    def law(self) -> ControlLaw:
        """The law the controller is told (both slots alike)."""
        return ControlLaw.uniform(self.gamma, self.force_limit, self.delay_samples, self.sample_rate)

    def validate(self) -> None:
        """Raise ValueError naming the first parameter outside its allowed range."""
        try:  # the law's own ranges
            self.law()
        except LawError as exc:
            raise ValueError(str(exc)) from None
        checks = [
            ("sample_rate", 0 < self.sample_rate <= 4294967.295, "(0, 4294967.295] Hz"),
            ("watchdog_timeout", 0 < self.watchdog_timeout <= 60, "(0, 60] s"),
            ("status_period", 0 < self.status_period <= 10, "(0, 10] s (the checker needs periodic status)"),
            ("force_tolerance", 0 <= self.force_tolerance <= 1, "[0, 1] N"),
            ("startup_timeout", 0 < self.startup_timeout <= 600, "(0, 600] s"),
            ("reply_timeout", 0 < self.reply_timeout <= 60, "(0, 60] s"),
        ]
        for name, ok, allowed in checks:
            value = getattr(self, name)
            if not (math.isfinite(value) and ok):
                raise ValueError(f"{name} must be in {allowed}, got {value!r}")


@dataclass
class CheckResult:
    """One check: passed or not, a one-line summary, and for a failure the frame, expected and observed."""

    name: str
    passed: bool
    summary: str
    frame: str = ""
    expected: str = ""
    observed: str = ""
    skipped: bool = False

    def line(self) -> str:
        """``PASS name  summary`` or ``FAIL name  frame: expected ..., observed ...``."""
        word = "SKIP" if self.skipped else "PASS" if self.passed else "FAIL"
        text = self.summary
        if not self.passed:
            text = f"{self.frame}: expected {self.expected}, observed {self.observed}" + (
                f" ({self.summary})" if self.summary else "")
        return f"{word} {self.name:<22} {text}"


@dataclass
class Report:
    """All checks of one run of the checker."""

    bus: str
    contract: str
    spec: ControllerSpec
    results: list[CheckResult] = field(default_factory=list)
    duration_s: float = 0.0

    @property
    def passed(self) -> bool:
        """True when no check failed."""
        return all(r.passed for r in self.results)

    def result(self, name: str) -> CheckResult:
        """The result of the named check (KeyError if it did not run)."""
        for r in self.results:
            if r.name == name:
                return r
        raise KeyError(name)

    def to_dict(self) -> dict:
        """JSON-ready view."""
        return {
            "bus": self.bus, "contract": self.contract, "passed": self.passed,
            "duration_s": round(self.duration_s, 3), "controller": asdict(self.spec),
            "checks": [asdict(r) for r in self.results],
        }

    def text(self) -> str:
        """The human-readable report, one line per check and a summary line."""
        failed = sum(not r.passed for r in self.results)
        lines = [r.line() for r in self.results]
        lines.append(f"{len(self.results)} checks: {len(self.results) - failed} passed, {failed} failed "
                     f"in {self.duration_s:.1f} s")
        return "\n".join(lines)


class Protocol:
    """The master's side of the contract as the checker speaks it (rotor.dbc, contract version 2).

    Contract 2 (docs/bus.md, "Sessions"): every frame carries the session id of its master-controller
    pair, and PlantStatus/ControllerStatus carry the sender's bus contract version. The checker draws a
    session and sends PlantStatus INIT with PairRequest = 1 every 100 ms until a ControllerStatus of that
    session arrives (a free controller binds to it); given a session (a controller started bound to it), it
    sends INIT without PairRequest, so that a free controller elsewhere on the bus is never drawn in. Then it
    keeps the PlantStatus heartbeat going (RUNNING) so the controller's heartbeat timeout never fires, and ends
    with PlantStatus STOP. Frames of other sessions are counted and never judged.
    """

    def __init__(self, codec: Codec, session: int | None = None) -> None:
        self.codec = codec
        self.version = codec.contract.database.version or ""
        self.contract_version = codec.contract.version
        self.session = random_session() if session is None else session
        self.plant_frame_ids = {f.frame_id for f in codec.contract.frames.values() if f.sender != CONTROLLER_NODE}
        self.controller_frame_ids = {f.frame_id for f in codec.contract.frames.values()
                                     if f.sender == CONTROLLER_NODE}
        self._status_counter = e2e.RollingCounter()
        self.heartbeat_period = codec.plant_status.cycle_time or 0.1
        self.next_heartbeat = 0.0  # the first poll sends one at once
        self.state = PlantState.INIT
        self.pair_request = session is None  # a given session is that of a bound controller: no pairing
        self.sample_index = 0
        self.mismatch = ""  # a status frame of another contract version seen (one line)

    def version_check(self, status: ControllerStatus) -> tuple[bool, str, str]:
        """(ok, expected, observed) for the contract version of a controller that sent ``status``."""
        ours = f"CtrlContractVersion {self.contract_version} ('{self.version}')"
        theirs = status.contract_version
        shown = f"CtrlContractVersion {theirs}" + (" (unversioned: contract 1)" if theirs == 0 else "")
        return theirs == self.contract_version, ours, shown

    def measurement(self, m: Measurement, counter: int) -> bytearray:
        """A PlantMeasurement payload of this session."""
        return self.codec.encode_measurement(m, counter, self.session)

    def message(self, frame_id: int, data: bytes | bytearray, *, fd: bool = True) -> can.Message:
        """A frame as the master puts it on the bus."""
        return can.Message(arbitration_id=frame_id, is_extended_id=False, is_fd=fd, bitrate_switch=fd,
                           data=bytes(data), check=False)

    def plant_status(self, state: PlantState, sample_rate: float, sample_index: int) -> can.Message:
        """A PlantStatus frame of this session with the master's next counter."""
        spec = self.codec.plant_status
        status = PlantStatus(state, sample_rate, sample_index & 0xFFFFFFFF, self.session, self.contract_version,
                             self.pair_request and state is PlantState.INIT)
        data = self.codec.encode_plant_status(status, self._status_counter.next())
        return self.message(spec.frame_id, data)

    def heartbeat(self, probe: Probe, now: float | None = None) -> None:
        """Send the PlantStatus heartbeat if it is due."""
        now = time.monotonic() if now is None else now
        if now >= self.next_heartbeat:
            self.next_heartbeat = now + self.heartbeat_period
            probe.bus.send(self.plant_status(self.state, probe.spec.sample_rate, probe.next_index))

    def heartbeat_wait(self, timeout: float) -> float:
        """How long a receive may block without delaying the next heartbeat."""
        return max(0.0, min(timeout, self.next_heartbeat - time.monotonic()))

    def announce(self, probe: Probe) -> None:
        """The handshake is over: the heartbeat says RUNNING from now on, no more pairing requests."""
        self.state, self.pair_request = PlantState.RUNNING, False
        self.next_heartbeat = 0.0
        self.heartbeat(probe)

    def stop(self, probe: Probe) -> None:
        """Ask the controller to shut down (and keep saying so in the heartbeat)."""
        self.state = PlantState.STOP
        self.next_heartbeat = 0.0
        self.heartbeat(probe)


def _raw(force: float) -> int:
    return round(force / 1e-6)


class Probe:
    """The checker's node on the bus: sends measurements, receives and validates the controller's frames.

    ``history`` holds every measurement the controller must have accepted, as it decodes it; the expected
    command for history entry j is the law of entry j - delay.
    """

    def __init__(self, bus: can.BusABC, spec: ControllerSpec, codec: Codec | None = None,
                 session: int | None = None) -> None:
        self.bus = bus
        self.spec = spec
        self.codec = codec if codec is not None else Codec()
        self.protocol = Protocol(self.codec, session)
        self.law = CubicLaw(ControlLaw.uniform(spec.gamma, spec.force_limit, 0, spec.sample_rate))
        self.delay = spec.delay_samples
        self.fresh = False
        self.next_index = 0
        self.counter = 0  # next PlantMeasurement counter
        self.history: list[tuple[float, float]] = []
        self.index_of: dict[int, int] = {}  # sample index -> history entry
        self.commands: list[tuple[float, Command]] = []
        self.statuses: list[tuple[float, ControllerStatus]] = []
        self.tx_rejected: dict[str, int] = {}
        self.tx_lost = 0
        self.foreign = 0
        self.foreign_sessions: dict[int, int] = {}  # controller frames of other sessions, by session
        self.last_sent_at = 0.0
        self.missed_in_row = 0  # consecutive measurements without a reply
        self._monitors = {fid: e2e.CounterMonitor() for fid in self.protocol.controller_frame_ids}

    # ------------------------------------------------------------------ receive
    def _accept(self, msg: can.Message) -> Command | ControllerStatus | None:
        fid = None if msg.is_extended_id else msg.arbitration_id
        if fid not in self.protocol.controller_frame_ids:
            self.foreign += 1
            return None
        spec = self.codec.spec_for_id(fid)
        why = self.codec.status_mismatch(msg)
        if why is not None and not self.protocol.mismatch:
            self.protocol.mismatch = why
        try:
            self.codec.validate(msg)
            payload = self.codec.decode(spec, msg.data)
            if payload.session != self.protocol.session:  # another pair's, or a free controller's
                self.foreign += 1
                self.foreign_sessions[payload.session] = self.foreign_sessions.get(payload.session, 0) + 1
                return None
            lost = self._monitors[fid].check(msg.data[2])
            if lost < 0:
                raise FrameRejected(RejectReason.COUNTER, f"{spec.name}: repeated counter")
        except FrameRejected as exc:
            key = f"{spec.name}.{exc.reason.value}"
            self.tx_rejected[key] = self.tx_rejected.get(key, 0) + 1
            return None
        self.tx_lost += lost
        return payload  # type: ignore[return-value]

    def poll(self, timeout: float) -> tuple[float, Command | ControllerStatus] | None:
        """The next valid frame of the controller within ``timeout`` s, with its arrival time."""
        deadline = time.monotonic() + timeout
        while True:
            self.protocol.heartbeat(self)
            left = deadline - time.monotonic()
            msg = self.bus.recv(self.protocol.heartbeat_wait(max(left, 0.0)))
            now = time.monotonic()
            if msg is None:
                if now >= deadline:
                    return None
                continue
            payload = self._accept(msg)
            if isinstance(payload, Command):
                self.commands.append((now, payload))
                return now, payload
            if isinstance(payload, ControllerStatus):
                self.statuses.append((now, payload))
                return now, payload
            if now >= deadline:
                return None

    @property
    def last_status(self) -> ControllerStatus | None:
        """The latest ControllerStatus received."""
        return self.statuses[-1][1] if self.statuses else None

    def next_status(self, timeout: float, feed: bool = True) -> ControllerStatus | None:
        """The first ControllerStatus sent after this call; with ``feed`` keep the watchdog fed meanwhile."""
        deadline = time.monotonic() + timeout
        n = len(self.statuses)
        next_feed = time.monotonic() + 0.02
        while (left := deadline - time.monotonic()) > 0:
            if feed and time.monotonic() >= next_feed:
                self.exchange((0.0, 0.0))
                next_feed = time.monotonic() + min(0.02, self.spec.watchdog_timeout / 4)
            self.poll(min(left, 0.01) if feed else left)
            if len(self.statuses) > n:
                return self.statuses[n][1]
        return None

    # ------------------------------------------------------------------ send
    def send_measurement(self, u: tuple[float, float], *, index: int | None = None, counter: int | None = None,
                         good: bool = True, mutate: Callable[[bytearray], tuple[int, bytes]] | None = None,
                         ) -> tuple[int, float]:
        """Send one measurement (``mutate`` turns its payload into (frame id, bytes)); returns (index, time).

        A ``good`` frame is one the controller must accept: it enters :attr:`history`.
        """
        idx = self.next_index if index is None else index
        if index is None:
            self.next_index += 1
        ctr = self.counter if counter is None else counter
        m = Measurement(idx, u, 0.0)
        data = self.protocol.measurement(m, ctr)
        fid = self.codec.measurement.frame_id
        if mutate is not None:
            fid, data = mutate(data)
        self.protocol.heartbeat(self)
        t = time.monotonic()
        self.bus.send(self.protocol.message(fid, data))
        if good:
            decoded = self.codec.decode(self.codec.measurement, self.protocol.measurement(m, ctr))
            self.index_of[idx] = len(self.history)
            self.history.append(decoded.u_yf)  # type: ignore[union-attr]
        return idx, t

    def wait_command(self, index: int, timeout: float | None = None) -> Command | None:
        """The command echoing ``index``, or None after the reply timeout."""
        deadline = time.monotonic() + (self.spec.reply_timeout if timeout is None else timeout)
        while (left := deadline - time.monotonic()) > 0:
            got = self.poll(left)
            if got is not None and isinstance(got[1], Command) and got[1].sample_index == index:
                return got[1]
        return None

    def exchange(self, u: tuple[float, float]) -> tuple[int, Command | None]:
        """Send a good measurement with the next counter and wait for its command."""
        idx, self.last_sent_at = self.send_measurement(u)
        self.counter = (self.counter + 1) % 256
        cmd = self.wait_command(idx, 0.05 if self.unresponsive else None)
        self.missed_in_row = 0 if cmd is not None else self.missed_in_row + 1
        return idx, cmd

    @property
    def unresponsive(self) -> bool:
        """True after three measurements in a row went unanswered (later waits are short)."""
        return self.missed_in_row >= 3

    # ------------------------------------------------------------------ reference
    def quantized(self, u: tuple[float, float]) -> Command:
        """The law's command for ``u`` as the ActuatorCommand frame carries it."""
        out = self.law.evaluate(u[0], u[1])
        data = self.codec.encode_command(Command(0, out.force, out.saturated), 0)
        return self.codec.decode(self.codec.command, data)  # type: ignore[return-value]

    def expected(self, entry: int, delay: int | None = None) -> Command | None:
        """The command due for history ``entry`` (None when it depends on measurements before the checker's)."""
        src = entry - (self.delay if delay is None else delay)
        if src < 0:
            return Command(0, (0.0, 0.0)) if self.fresh else None
        return self.quantized(self.history[src])


# ---------------------------------------------------------------------- comparisons

def _fmt_force(f: tuple[float, float]) -> str:
    return f"({f[0]:+.6f}, {f[1]:+.6f}) N"


def _mismatch(cmd: Command, exp: Command, tol: float, magnitude_only: bool = False) -> tuple[str, str] | None:
    """(expected, observed) texts of the first differing field, or None."""
    for i in (0, 1):
        o, e = cmd.force[i], exp.force[i]
        if magnitude_only:
            o, e = abs(o), abs(e)
        if abs(_raw(o) - _raw(e)) > round(tol / 1e-6):
            if magnitude_only:
                return f"|ForceActuator{i + 1}| = {e:.6f} N", f"{o:.6f} N"
            return f"ForceActuator{i + 1} = {e:+.6f} N", f"{o:+.6f} N"
    for i in (0, 1):
        if cmd.saturated[i] != exp.saturated[i]:
            return f"SaturatedActuator{i + 1} = {int(exp.saturated[i])}", str(int(cmd.saturated[i]))
    if cmd.failsafe:
        return "Failsafe = 0", "1"
    return None


def _u(u: tuple[float, float]) -> str:
    return f"u_yf = ({u[0]:+.4g}, {u[1]:+.4g}) m"


def _not_run(name: str, why: str) -> CheckResult:
    return CheckResult(name, False, "not run", frame="-", expected="the check to run", observed=why)


# ---------------------------------------------------------------------- the checks

class Checker:
    """Runs the scripted sequence on one probe and collects the results."""

    E2E_CHECKS = ("e2e_bad_crc", "e2e_wrong_data_id", "e2e_repeated_counter", "e2e_skipped_counter",
                  "e2e_wrong_length", "e2e_unknown_id")
    ALL = ("handshake", "sampling_delay", "law", "saturation", *E2E_CHECKS, "status_rate", "e2e_tx", "watchdog",
           "shutdown")

    def __init__(self, probe: Probe) -> None:
        self.p = probe
        self.spec = probe.spec
        self.results: list[CheckResult] = []
        g, fmax = abs(self.spec.gamma), self.spec.force_limit
        self.u_sat = (fmax / g) ** (1 / 3) if g > 0 else math.inf  # displacement where the force saturates

    def add(self, result: CheckResult) -> None:
        self.results.append(result)

    # -------------------------------------------------------------- handshake
    def handshake(self) -> bool:
        p = self.p
        t0 = time.monotonic()
        got = None
        while (left := t0 + self.spec.startup_timeout - time.monotonic()) > 0:
            got = p.poll(left)
            if got is not None and isinstance(got[1], ControllerStatus):
                break
            got = None
        name = "handshake"
        if got is None and p.protocol.mismatch:
            self.add(CheckResult(name, False, "a status frame of another bus contract version", "contract version",
                                 f"version {p.protocol.contract_version} ('{p.protocol.version}')",
                                 p.protocol.mismatch))
            return False
        if got is None:
            self.add(CheckResult(name, False, "nothing answers on this bus", "ControllerStatus",
                                 f"a frame within {self.spec.startup_timeout:g} s",
                                 f"none ({sum(p.tx_rejected.values())} invalid controller frames)"))
            return False
        status: ControllerStatus = got[1]  # type: ignore[assignment]
        p.fresh = status.control_samples == 0
        ok_v, exp_v, obs_v = p.protocol.version_check(status)
        if status.state is ControllerState.SHUTDOWN:
            self.add(CheckResult(name, False, "", "ControllerStatus.CtrlState", "INIT, RUNNING or FAILSAFE",
                                 "SHUTDOWN"))
        elif status.mode is not ControllerMode.LOCKSTEP:
            self.add(CheckResult(name, False, "check-controller drives lock-step controllers",
                                 "ControllerStatus.CtrlMode", "LOCKSTEP", status.mode.name))
        elif not ok_v:
            self.add(CheckResult(name, False, "", "contract version", exp_v, obs_v))
        else:
            self.add(CheckResult(name, True, f"ControllerStatus of session 0x{p.protocol.session:04X} after "
                                 f"{got[0] - t0:.2f} s: {status.state.name}, {status.mode.name}, "
                                 f"{status.control_samples} samples so far; {exp_v}"))
        p.protocol.announce(p)
        return self.results[-1].passed

    # -------------------------------------------------------------- delay and law
    def sampling_delay(self) -> None:
        p, n = self.p, self.spec.delay_samples
        name = "sampling_delay"
        if self.spec.gamma == 0:
            for _ in range(n + 2):
                p.exchange((0.0, 0.0))
            self.add(CheckResult(name, True, "gamma = 0: every force is zero, the delay is not observable",
                                 skipped=True))
            return
        length = n + 6
        amp = min(self.u_sat, U_MAX) * 0.9
        first = len(p.history)
        replies: list[Command | None] = []
        for j in range(length):
            a = amp * (0.2 + 0.8 * (j + 1) / length) * (-1) ** j
            idx, cmd = p.exchange((a, -0.5 * a))
            replies.append(cmd)
        missing = [j for j, c in enumerate(replies) if c is None]
        if missing:
            self.add(CheckResult(name, False, "", f"ActuatorCommand answering SampleIndex {first + missing[0]}",
                                 f"a reply within {self.spec.reply_timeout:g} s", "none"))
            return

        def matches(d: int) -> tuple[str, str, int] | None:
            for j, cmd in enumerate(replies):
                exp = p.expected(first + j, d)
                if exp is None:
                    continue
                bad = _mismatch(cmd, exp, self.spec.force_tolerance, magnitude_only=True)  # type: ignore[arg-type]
                if bad:
                    return (*bad, j)
            return None

        found = [d for d in range(0, length - 2) if matches(d) is None]
        if found and found[0] == n:
            self.add(CheckResult(name, True, f"{n} samples: the command answering sample k carries the law of "
                                 f"sample k - {n}" + (", zero before" if p.fresh and n else "")))
            return
        if found:
            p.delay = found[0]  # later checks judge the law with the delay the controller has
            self.add(CheckResult(name, False, "later checks use the observed delay", "ActuatorCommand sequence",
                                 f"delay {n} samples", f"delay {found[0]} samples"))
            return
        exp_text, obs_text, j = matches(n)  # type: ignore[misc]
        self.add(CheckResult(name, False, f"no delay in 0..{length - 3} explains the commands",
                             f"ActuatorCommand answering SampleIndex {first + j}", exp_text, obs_text))

    def law_and_saturation(self) -> None:
        p, tol = self.p, self.spec.force_tolerance
        us = min(self.u_sat, U_MAX)
        unsat = [(0.0, 0.0), (1e-9, -1e-9), (0.1 * us, -0.1 * us), (-0.5 * us, 0.5 * us), (0.9 * us, 0.3 * us),
                 (-0.9 * us, -0.7 * us), (0.33 * us, -0.95 * us)]
        sat = []
        if self.u_sat < U_MAX / 1.1:
            s = self.u_sat
            sat = [(1.1 * s, -1.1 * s), (-min(2 * s, U_MAX), 0.5 * s), (0.2 * s, min(3 * s, U_MAX)),
                   (-U_MAX, -U_MAX), (U_MAX, 0.0)]
        points = unsat + sat
        first = len(p.history)
        sent: list[tuple[int, Command | None]] = []
        for u in points + [(0.0, 0.0)] * p.delay:
            sent.append(p.exchange(u))
        fails: dict[str, list[tuple[str, str, str]]] = {"law": [], "saturation": []}
        counted = {"law": 0, "saturation": 0}
        for j, (idx, cmd) in enumerate(sent):
            src = j - p.delay
            if src < 0:
                continue
            u = p.history[first + src]
            exp = p.quantized(u)
            which = "saturation" if any(exp.saturated) else "law"
            counted[which] += 1
            frame = f"ActuatorCommand answering SampleIndex {idx} ({_u(u)}, {p.delay} samples earlier)"
            if cmd is None:
                fails[which].append((frame, f"a reply within {self.spec.reply_timeout:g} s", "none"))
                continue
            bad = _mismatch(cmd, exp, tol)
            if bad:
                fails[which].append((frame, *bad))
        for name in ("law", "saturation"):
            n = counted[name]
            if name == "saturation" and not sat:
                self.add(CheckResult(name, True, f"F_max = {self.spec.force_limit:g} N is not reachable within "
                                     f"|u_yf| <= {U_MAX * 1e3:g} mm", skipped=True))
                continue
            if fails[name]:
                frame, exp_t, obs_t = fails[name][0]
                self.add(CheckResult(name, False, f"{len(fails[name])} of {n} commands differ", frame, exp_t,
                                     obs_t))
            else:
                what = "clipped to +-F_max with the flag set" if name == "saturation" else \
                    "sat(gamma u^3) with sign, flags clear"
                exact = "bit for bit" if tol == 0 else f"within {tol:g} N"
                self.add(CheckResult(name, True, f"{n} commands {what}, {exact}"))

    # -------------------------------------------------------------- E2E
    def _injection(self, name: str, what: str, counter_name: str, lost: int,
                   send_bad: Callable[[int], None], accepted: bool = False) -> None:
        """Run one injection and judge it: counters from the status before and after."""
        p = self.p
        before = p.next_status(3 * self.spec.status_period + 1.0)
        if before is None:
            self.add(_not_run(name, "no ControllerStatus to read the counters from"))
            return
        n_cmd = len(p.commands)
        bad_index = BAD_INDEX + len(self.results)
        send_bad(bad_index)
        replies = [p.exchange((0.0, 0.0)) for _ in range(p.delay + 1)]
        after = p.next_status(3 * self.spec.status_period + 1.0)
        acted = [c for _, c in p.commands[n_cmd:] if c.sample_index == bad_index]
        if accepted:
            if not acted:
                self.add(CheckResult(name, False, "", f"ActuatorCommand answering SampleIndex {bad_index} "
                                     f"({what})", "a command (the frame is valid)", "none"))
                return
        elif acted:
            self.add(CheckResult(name, False, "the frame was acted on", f"ActuatorCommand answering SampleIndex "
                                 f"{bad_index} ({what})", "no command", f"force {_fmt_force(acted[0].force)}"))
            return
        for idx, cmd in replies:
            exp = p.expected(p.index_of[idx])
            if cmd is None:
                self.add(CheckResult(name, False, "", f"ActuatorCommand answering SampleIndex {idx} (the good "
                                     f"frame after {what})", "a reply", "none"))
                return
            bad = None if exp is None else _mismatch(cmd, exp, self.spec.force_tolerance, magnitude_only=True)
            if bad:
                self.add(CheckResult(name, False, "the delay line took the bad frame",
                                     f"ActuatorCommand answering SampleIndex {idx}", *bad))
                return
        if after is None:
            self.add(CheckResult(name, False, "", "ControllerStatus after the injection", "a frame", "none"))
            return
        deltas = {f: (getattr(after, f) - getattr(before, f)) % 2**32
                  for f in ("rejected_crc", "rejected_counter", "rejected_dlc", "rejected_id", "rejected_format",
                            "lost_frames")}
        want = {f: 0 for f in deltas}
        if counter_name:
            want[counter_name] = 1
        want["lost_frames"] = lost
        for f in deltas:
            if deltas[f] != want[f]:
                signal_name = _STATUS_SIGNAL[f]
                self.add(CheckResult(name, False, f"after {what}", f"ControllerStatus.{signal_name}",
                                     f"+{want[f]}", f"+{deltas[f]}"))
                return
        counted = ", ".join(f"{_STATUS_SIGNAL[f]} +{v}" for f, v in want.items() if v) or "nothing"
        verb = "used" if accepted else "dropped, not acted on"
        self.add(CheckResult(name, True, f"{what}: {verb}; counted {counted}"))

    def e2e(self) -> None:
        p = self.p
        big = (min(2 * self.u_sat, U_MAX), -min(2 * self.u_sat, U_MAX))  # distinctive if it were used
        meas = p.codec.measurement
        other_id = p.codec.plant_status.data_id

        def consume() -> int:
            c = p.counter
            p.counter = (c + 1) % 256
            return c

        def bad_crc(idx: int) -> None:
            def flip(data: bytearray) -> tuple[int, bytes]:
                data[0] ^= 0x01
                return meas.frame_id, data
            p.send_measurement(big, index=idx, counter=consume(), good=False, mutate=flip)

        def wrong_data_id(idx: int) -> None:
            p.send_measurement(big, index=idx, counter=consume(), good=False,
                               mutate=lambda d: (meas.frame_id, e2e.apply_profile5(d, other_id)))

        def repeated(idx: int) -> None:
            p.exchange((0.0, 0.0))
            p.send_measurement(big, index=idx, counter=(p.counter - 1) % 256, good=False)

        def skipped(idx: int) -> None:
            p.counter = (p.counter + 2) % 256  # two counter values never sent
            p.send_measurement((0.0, 0.0), index=idx, counter=consume())
            p.wait_command(idx)

        def wrong_length(idx: int) -> None:
            p.send_measurement(big, index=idx, counter=consume(), good=False,
                               mutate=lambda d: (meas.frame_id, e2e.apply_profile5(d[:12], meas.data_id)))

        def unknown_id(idx: int) -> None:
            p.send_measurement(big, index=idx, counter=p.counter, good=False,
                               mutate=lambda d: (meas.frame_id + 5, d))

        self._injection("e2e_bad_crc", "a measurement with a bad CRC", "rejected_crc", 1, bad_crc)
        self._injection("e2e_wrong_data_id", "a measurement protected with PlantStatus' data id", "rejected_crc", 1,
                        wrong_data_id)
        self._injection("e2e_repeated_counter", "a measurement repeating the previous counter", "rejected_counter",
                        0, repeated)
        self._injection("e2e_skipped_counter", "a measurement after a counter gap of 2", "", 2, skipped,
                        accepted=True)
        self._injection("e2e_wrong_length", f"a 12-byte {MEASUREMENT} (DBC: {meas.length})", "rejected_dlc", 1,
                        wrong_length)
        self._injection("e2e_unknown_id", f"a measurement on id 0x{meas.frame_id + 5:X} (not in the DBC)",
                        "rejected_id", 0, unknown_id)

    # -------------------------------------------------------------- status frames
    def status_rate(self) -> None:
        p, period = self.p, self.spec.status_period
        window = max(1.0, 8 * period)
        n0 = len(p.statuses)
        t_end = time.monotonic() + window
        while time.monotonic() < t_end:
            p.exchange((0.0, 0.0))
            p.poll(0.002)
        times = [t for t, _ in p.statuses[n0:]]
        gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
        name = "status_rate"
        expect = f"every {period * 1e3:.0f} ms +- 20 %"
        if len(gaps) < 2:
            self.add(CheckResult(name, False, f"in {window:.1f} s", "ControllerStatus", expect,
                                 f"{len(times)} frames"))
            return
        med, longest = statistics.median(gaps), max(gaps)
        sent = [s.frames_sent for _, s in p.statuses[n0:]]
        if abs(med - period) > 0.2 * period:
            self.add(CheckResult(name, False, f"{len(times)} frames in {window:.1f} s", "ControllerStatus interval",
                                 expect, f"median {med * 1e3:.1f} ms"))
        elif longest > 3 * period + 0.25:
            self.add(CheckResult(name, False, f"median {med * 1e3:.1f} ms", "ControllerStatus interval",
                                 f"at most {(3 * period + 0.25) * 1e3:.0f} ms", f"{longest * 1e3:.0f} ms"))
        elif any(b < a for a, b in zip(sent, sent[1:], strict=False)):
            self.add(CheckResult(name, False, "", "ControllerStatus.FramesSent", "non-decreasing",
                                 f"{sent}"))
        else:
            self.add(CheckResult(name, True, f"{len(times)} frames in {window:.1f} s: median interval "
                                 f"{med * 1e3:.1f} ms, longest {longest * 1e3:.1f} ms"))

    def e2e_tx(self) -> None:
        p = self.p
        if p.tx_rejected or p.tx_lost:
            worst = ", ".join(f"{k} x{v}" for k, v in sorted(p.tx_rejected.items())) or "none rejected"
            self.add(CheckResult("e2e_tx", False, "", "frames sent by the controller",
                                 "valid length, CRC and counter sequence",
                                 f"{worst}; {p.tx_lost} counter gaps"))
        else:
            n = len(p.commands) + len(p.statuses)
            self.add(CheckResult("e2e_tx", True, f"{n} frames, all with a valid length, E2E CRC and counter"))

    # -------------------------------------------------------------- watchdog
    def watchdog(self) -> None:
        p, timeout = self.p, self.spec.watchdog_timeout
        name = "watchdog"
        idx, cmd = p.exchange((0.0, 0.0))
        t_last = p.last_sent_at  # the controller cannot have been fed earlier
        if cmd is None:
            self.add(_not_run(name, f"no reply to SampleIndex {idx}"))
            return
        trips0 = p.last_status.watchdog_trips if p.last_status else 0
        late = timeout + max(0.5, 0.5 * timeout)  # scheduling on a loaded host takes tenths of a second
        failsafe = None
        n_cmd = len(p.commands)
        while (left := t_last + late + 0.5 - time.monotonic()) > 0 and failsafe is None:
            p.poll(left)
            failsafe = next(((t, c) for t, c in p.commands[n_cmd:] if c.failsafe), None)
        frame = f"ActuatorCommand with Failsafe=1 after the last measurement (SampleIndex {idx})"
        window = f"within [{timeout:.3g}, {late:.3g}] s"
        if failsafe is None:
            self.add(CheckResult(name, False, "measurements stopped", frame, window, f"none within {late + 0.5:.3g} s"))
            return
        dt = failsafe[0] - t_last
        fc = failsafe[1]
        if not (0.95 * timeout - 0.002 <= dt <= late):
            self.add(CheckResult(name, False, "", frame, window, f"after {dt:.3f} s"))
            return
        if fc.force != (0.0, 0.0) or any(fc.saturated) or fc.sample_index != idx:
            self.add(CheckResult(name, False, "", frame, f"force (0, 0) N, flags clear, SampleIndexEcho {idx}",
                                 f"force {_fmt_force(fc.force)}, saturated {fc.saturated}, "
                                 f"SampleIndexEcho {fc.sample_index}"))
            return
        status = p.next_status(3 * self.spec.status_period + 1.0, feed=False)
        if status is None or status.state is not ControllerState.FAILSAFE or status.watchdog_trips != trips0 + 1:
            obs = "none" if status is None else f"{status.state.name}, WatchdogTrips {status.watchdog_trips}"
            self.add(CheckResult(name, False, "after the failsafe command", "ControllerStatus",
                                 f"FAILSAFE, WatchdogTrips {trips0 + 1}", obs))
            return
        idx2, cmd2 = p.exchange((0.5 * min(self.u_sat, U_MAX), 0.0))
        exp = p.expected(p.index_of[idx2])
        bad = None if cmd2 is None or exp is None else _mismatch(cmd2, exp, self.spec.force_tolerance, True)
        if cmd2 is None or bad:
            e_t, o_t = bad if bad else ("a reply", "none")
            self.add(CheckResult(name, False, "recovery: the delay line is kept in lock-step",
                                 f"ActuatorCommand answering SampleIndex {idx2}", e_t, o_t))
            return
        status2 = p.next_status(3 * self.spec.status_period + 1.0)
        if status2 is None or status2.state is not ControllerState.RUNNING:
            self.add(CheckResult(name, False, "after recovery", "ControllerStatus.CtrlState", "RUNNING",
                                 "none" if status2 is None else status2.state.name))
            return
        self.add(CheckResult(name, True, f"Failsafe command {dt:.3f} s after the last measurement (timeout "
                             f"{timeout:g} s), status FAILSAFE, recovered with the next measurement"))

    # -------------------------------------------------------------- shutdown
    def shutdown(self) -> None:
        p = self.p
        name = "shutdown"
        if not self.spec.shutdown:
            self.add(CheckResult(name, True, "not asked (the controller keeps running)", skipped=True))
            return
        n0 = len(p.statuses)
        n_cmd = len(p.commands)
        t0 = time.monotonic()
        p.protocol.stop(p)
        final = None
        while (left := t0 + 3.0 - time.monotonic()) > 0 and final is None:
            p.poll(left)
            final = next(((t, s) for t, s in p.statuses[n0:] if s.state is ControllerState.SHUTDOWN), None)
        if final is None:
            self.add(CheckResult(name, False, "after PlantStatus STOP", "ControllerStatus.CtrlState", "SHUTDOWN "
                                 "within 3 s", ", ".join(s.state.name for _, s in p.statuses[n0:]) or "no frame"))
            return
        n_after = len(p.statuses) + len(p.commands)
        t_quiet = time.monotonic() + 0.3
        while (left := t_quiet - time.monotonic()) > 0:
            p.poll(left)
        extra = len(p.statuses) + len(p.commands) - n_after
        if extra or len(p.commands) > n_cmd:
            self.add(CheckResult(name, False, "after its SHUTDOWN status", "controller frames", "none",
                                 f"{extra + len(p.commands) - n_cmd} more"))
            return
        self.add(CheckResult(name, True, f"SHUTDOWN status {final[0] - t0:.3f} s after PlantStatus STOP, then "
                             "silence"))

    # -------------------------------------------------------------- sequence
    def run(self) -> list[CheckResult]:
        """All checks in order; after a failed handshake the others are reported as not run."""
        if not self.handshake():
            self.results += [_not_run(n, "the handshake failed") for n in self.ALL[1:]]
            return self.results
        phases = [(self.sampling_delay, 1), (self.law_and_saturation, 2), (self.e2e, len(self.E2E_CHECKS)),
                  (self.status_rate, 1), (self.e2e_tx, 1), (self.watchdog, 1), (self.shutdown, 1)]
        for phase, n_checks in phases:
            if self.p.unresponsive and phase != self.shutdown:
                done = {r.name for r in self.results}
                todo = [n for n in self.ALL if n not in done][:n_checks]
                self.results += [_not_run(n, "the controller stopped answering measurements") for n in todo]
                continue
            phase()
        return self.results


_STATUS_SIGNAL = {"rejected_crc": "RejectedCrc", "rejected_counter": "RejectedCounter", "rejected_dlc": "RejectedDlc",
                  "rejected_id": "RejectedId", "rejected_format": "RejectedFormat", "lost_frames": "LostFrames"}


def check_controller(bus: can.BusABC, spec: ControllerSpec, bus_name: str = "",
                     session: int | None = None) -> Report:
    """Drive the controller listening on ``bus`` through every check; ``bus`` stays open.

    ``session``: the session of a controller started bound (``--session``); default a random one, which a
    free controller pairs with.
    """
    spec.validate()
    t0 = time.monotonic()
    probe = Probe(bus, spec, session=session)
    results = Checker(probe).run()
    return Report(bus=bus_name or str(getattr(bus, "channel_info", "")), contract=probe.protocol.version, spec=spec,
                  results=results, duration_s=time.monotonic() - t0)

