"""Broken controllers for the conformance checks: the built-in controller's loop with deliberate defects.

:class:`ThreadController` runs ``controller.process.ControllerLoop`` in a thread of the test process behind the
checker's launcher interface (start, alive, exit status, stderr, SIGTERM, restart), so a check run needs no
process start-up; each defect patches the loop the way a real implementation would get it wrong. Several
independent defects may be combined in one controller (one check run then fails each one's check).
"""

from __future__ import annotations

import collections
import threading
import time
import traceback
from binascii import crc_hqx
from dataclasses import dataclass, replace

import can

from buscontract import e2e
from buscontract.busconfig import open_bus
from buscontract.codec import Codec, FrameRejected
from buscontract.messages import (
    Command,
    ControllerMode,
    ControllerState,
    ControllerStatus,
    Measurement,
    PlantState,
    PlantStatus,
)
from controller.core import CoreConfig, Mode
from controller.law import ControlLaw, LawOutput
from controller.process import ControllerLoop, LoopConfig, StopFlag
from cosim.conformance.spec import ControllerSpec

GAMMA, FMAX, DELAY, WATCHDOG, HEARTBEAT = -8e13, 1.0, 2, 0.4, 0.5
LAW = ControlLaw.uniform(GAMMA, FMAX, DELAY, 5000.0)


def spec(**kw) -> ControllerSpec:  # type: ignore[no-untyped-def]
    """The checker's view of the fixtures' configuration."""
    base = dict(law=LAW, watchdog_timeout=WATCHDOG, heartbeat_timeout=HEARTBEAT,
                startup_timeout=5.0)
    base.update(kw)
    return ControllerSpec(**base)  # type: ignore[arg-type]


class _CrcBlindCodec(Codec):
    """Accepts any CRC: recomputes it before the real checks."""

    def validate(self, msg: can.Message):  # type: ignore[no-untyped-def]
        spec_ = None if msg.is_extended_id else self.spec_for_id(msg.arbitration_id)
        if spec_ is not None and len(msg.data) == spec_.length:
            data = e2e.apply_profile5(bytearray(msg.data), spec_.data_id)  # pretend the CRC was right
            msg = can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False, is_fd=msg.is_fd,
                              bitrate_switch=msg.bitrate_switch, data=data, check=False)
        return super().validate(msg)


class _ExtendedBlindCodec(Codec):
    """Takes an extended id for the standard id of the same number."""

    def validate(self, msg: can.Message):  # type: ignore[no-untyped-def]
        if msg.is_extended_id:
            msg = can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False, is_fd=msg.is_fd,
                              bitrate_switch=msg.bitrate_switch, data=msg.data, check=False)
        return super().validate(msg)


class _TwoBitStateCodec(Codec):
    """Reads PlantState from two bits only: 7 becomes STOP."""

    def decode(self, spec_, data):  # type: ignore[no-untyped-def]
        if spec_.name == self.plant_status.name and data[3] > 3:
            data = bytearray(data)
            data[3] &= 3
        return super().decode(spec_, data)


class _RepeatBlind(e2e.CounterMonitor):
    """Takes a repeated counter for a new frame."""

    __slots__ = ()

    def check(self, counter: int) -> int:
        return max(super().check(counter), 0)


def _recrc(data: bytearray, data_id: int, how: str) -> bytearray:
    """Rewrite the CRC of ``data`` the wrong way ``how``."""
    lo, hi = data_id & 0xFF, data_id >> 8
    if how == "swapped-id":
        crc = crc_hqx(bytes((hi, lo)), crc_hqx(bytes(data[2:]), 0xFFFF))
    elif how == "no-data-id":
        crc = crc_hqx(bytes(data[2:]), 0xFFFF)
    else:
        crc = e2e.profile5_crc(data, data_id)
    data[0], data[1] = crc & 0xFF, crc >> 8
    return data


#: defect -> what it gets wrong (the keys are the names the tests use)
DEFECTS = {
    "wrong-sign": "the law with the wrong sign (both slots)",
    "wrong-sign-slot2": "slot 2's law with the wrong sign",
    "ignores-crc": "accepts frames with a wrong E2E CRC",
    "no-watchdog": "no watchdog",
    "late-reply": "answers each measurement 300 ms late",
    "failsafe-holds-force": "the failsafe command holds the last force",
    "watchdog-empties-line": "a watchdog trip empties the delay line (lock-step)",
    "repeats-failsafe": "repeats the failsafe command every status period",
    "acts-on-foreign": "acts on measurements of another session",
    "counter-before-session": "checks the E2E counter before the session",
    "ignores-version": "does not check the master's contract version",
    "ignores-heartbeat-loss": "never ends on a lost master heartbeat",
    "sigterm-exit-1": "SIGTERM ends it with exit code 1",
    "no-shutdown-status": "PlantStatus STOP ends it without a SHUTDOWN status",
    "answers-twice": "answers each measurement twice",
    "every-other": "answers every other measurement",
    "crc-swapped-id": "its own E2E CRC takes the data id high byte first",
    "crc-no-data-id": "its own E2E CRC leaves the data id out",
    "frozen-counter": "its own E2E counter never advances",
    "session-zero": "binds, but sends with session 0",
    "delay-by-index": "the delay line counts sample indices, not evaluations",
    "fed-by-dropped": "every received frame feeds the watchdog",
    "command-before-first": "its watchdog runs before the first measurement",
    "dirty-unused-bits": "sets an unused bit of ActuatorCommand",
    "own-kind-rejected": "counts an ActuatorCommand of its session as RejectedId",
    "remote-as-id": "counts a remote frame as RejectedId",
    "extended-accepted": "takes an extended id for the standard one",
    "classic-as-format": "counts a classic CAN frame as RejectedFormat",
    "undefined-enum-as-stop": "reads PlantState from two bits (7 = STOP)",
    "binds-without-pair-request": "binds to any PlantStatus INIT of another session",
    "stops-on-paused": "shuts down on PlantStatus PAUSED",
    "slow-status": "sends ControllerStatus every 0.3 s instead of 0.1 s",
    "frames-sent-commands-only": "FramesSent counts commands only",
    "received-accepted-only": "FramesReceived counts accepted frames only",
    "stale-last-index": "LastSampleIndex updated every 8th measurement only",
    "duty-slots-swapped": "SaturationDuty1 and 2 swapped",
    "samples-count-failsafe": "ControlSamples counts the failsafe commands too",
    "deadline-misses-ticking": "DeadlineMisses grows with every status frame",
    "state-always-running": "CtrlState RUNNING from the start and after a trip",
    "mode-flips": "periodic ControllerStatus frames say REALTIME",
    "trips-not-counted": "WatchdogTrips stays 0",
    "lost-not-counted": "LostFrames stays 0",
    "first-counter-after-255": "takes the first counter of a session for the successor of 255 (counts it lost)",
    "unknown-id-as-dlc": "counts an unknown standard id as RejectedDlc",
    "dlc-as-format": "counts a frame of the wrong length as RejectedFormat",
    "repeat-accepted": "accepts a repeated E2E counter",
    "no-recovery": "says FAILSAFE for ever after a trip",
    "wrong-delay": "delays by 1 sample instead of 2",
    "crash": "a saturated force scaled to 200 N, beyond the frame's range: its encoder raises a range error",
}


def make_loop(defects: tuple[str, ...], bus: can.BusABC, session: int | None = None,
              status_period: float = 0.1, version: int | None = None,
              log: collections.abc.Callable[[str], None] | None = None, stop: StopFlag | None = None,
              realtime: RealTime | None = None) -> ControllerLoop:
    """The built-in controller's loop with ``defects`` (names of :data:`DEFECTS`); ``realtime``: in real-time mode
    (with the defects of :class:`RealTime`)."""
    unknown = set(defects) - set(DEFECTS)
    if unknown:
        raise ValueError(f"unknown defects {unknown}")
    has = set(defects).__contains__
    codec = _CrcBlindCodec() if has("ignores-crc") else _ExtendedBlindCodec() if has("extended-accepted") else \
        _TwoBitStateCodec() if has("undefined-enum-as-stop") else None
    period = 0.3 if has("slow-status") else status_period
    law = LAW if realtime is None else realtime.law
    if has("wrong-delay"):
        law = ControlLaw.uniform(GAMMA, FMAX, DELAY - 1, 5000.0)
    watchdog = WATCHDOG if realtime is None else realtime.watchdog
    mode = Mode.LOCKSTEP if realtime is None else Mode.REALTIME
    config = LoopConfig(CoreConfig(law, mode, watchdog), period, session, HEARTBEAT)
    loop = ControllerLoop(bus, config, stop=stop, codec=codec, log=log)
    if realtime is not None:
        _make_realtime(loop, realtime)
    if version is not None:
        loop.version = version
    core, ep = loop.core, loop.endpoint
    if has("wrong-sign"):
        core.law._g1 = core.law._g2 = -GAMMA  # noqa: SLF001
    if has("wrong-sign-slot2"):
        core.law._g2 = -core.law._g2  # noqa: SLF001
    if has("crash"):
        law_command = core._law_command  # noqa: SLF001

        def overflow(m: Measurement) -> Command:  # the encoder refuses |F| > 134.217727 N
            cmd = law_command(m)
            if not any(cmd.saturated):
                return cmd
            return Command(cmd.sample_index, (cmd.force[0] * 200, cmd.force[1] * 200), cmd.saturated)
        core._law_command = overflow  # type: ignore[method-assign]  # noqa: SLF001
    if has("no-watchdog"):
        core.poll_watchdog = lambda now: None  # type: ignore[method-assign]
    _patch_commands(loop, has)
    _patch_receive(loop, has)
    _patch_status(loop, has)
    _patch_encode(loop, has)
    if has("ignores-version"):
        loop._mismatch = lambda theirs: None  # type: ignore[method-assign]  # noqa: SLF001
    if has("ignores-heartbeat-loss"):
        loop._check_heartbeat = lambda now: None  # type: ignore[method-assign]  # noqa: SLF001
    if has("command-before-first"):  # the watchdog armed at the handshake, before any measurement
        core.latest = Measurement(0, (0.0, 0.0))
        bind, run = loop._bind, loop.run  # noqa: SLF001

        def bind_and_arm(now: float) -> None:
            bind(now)
            core.watchdog.feed(now)

        def run_armed():
            if loop.session:  # bound from the start: armed now
                core.watchdog.feed(time.monotonic())
            return run()

        loop._bind = bind_and_arm  # type: ignore[method-assign]  # noqa: SLF001
        loop.run = run_armed  # type: ignore[method-assign]
    if has("watchdog-empties-line"):
        poll = core.poll_watchdog

        def poll_and_empty(now: float) -> Command | None:
            cmd = poll(now)
            if cmd is not None:
                core.law.reset()
            return cmd
        core.poll_watchdog = poll_and_empty  # type: ignore[method-assign]
    if has("repeats-failsafe"):
        send_status = loop._send_status  # noqa: SLF001

        def status_and_failsafe(now: float, state: ControllerState | None = None) -> None:
            send_status(now, state)
            if state is None and core.state is ControllerState.FAILSAFE:
                ep.send(core._failsafe_command())  # noqa: SLF001
        loop._send_status = status_and_failsafe  # type: ignore[method-assign]  # noqa: SLF001
    return loop


@dataclass(frozen=True)
class RealTime:
    """The built-in controller in real time: its law and watchdog timeout; ``extra_latency`` [s] delays every
    answer (a slow target); ``keeps_line``: a trip keeps the delay line (as in lock-step)."""

    law: ControlLaw
    watchdog: float
    extra_latency: float = 0.0
    keeps_line: bool = False


def _make_realtime(loop: ControllerLoop, rt: RealTime) -> None:
    """The defects of ``rt`` on the built-in real-time loop."""
    core = loop.core
    if rt.keeps_line:
        def trip_keeping_the_line(now: float) -> Command | None:
            if not core.watchdog.poll(now):
                return None
            core.stats.watchdog_trips += 1
            return core._failsafe_command()  # noqa: SLF001
        core.poll_watchdog = trip_keeping_the_line  # type: ignore[method-assign]
    if rt.extra_latency:  # answers go out rt.extra_latency s late (flushed as frames come), keeping up the rate
        send, handle = loop.endpoint.send, loop._handle  # noqa: SLF001
        queue: collections.deque = collections.deque()

        def later(payload):  # type: ignore[no-untyped-def]
            if isinstance(payload, Command) and not payload.failsafe:
                queue.append((time.monotonic() + rt.extra_latency, payload))
                return None
            return send(payload)

        def handle_and_flush(msg: can.Message, now: float) -> None:
            handle(msg, now)
            while queue and queue[0][0] <= time.monotonic():
                send(queue.popleft()[1])
        loop.endpoint.send = later  # type: ignore[method-assign]
        loop._handle = handle_and_flush  # type: ignore[method-assign]  # noqa: SLF001


def _patch_commands(loop: ControllerLoop, has) -> None:  # type: ignore[no-untyped-def]
    core, ep = loop.core, loop.endpoint
    send = ep.send
    state = {"n": 0, "last": LawOutput((0.0, 0.0), (False, False))}

    def send_command(payload):  # type: ignore[no-untyped-def]
        if isinstance(payload, Command) and not payload.failsafe:
            state["n"] += 1
            if has("late-reply"):
                time.sleep(0.3)
            if has("every-other") and state["n"] % 2 == 0:
                return None
            if has("answers-twice"):
                send(payload)
        return send(payload)
    ep.send = send_command  # type: ignore[method-assign]
    if has("failsafe-holds-force"):
        law_command = core._law_command  # noqa: SLF001

        def remember(m: Measurement) -> Command:
            cmd = law_command(m)
            state["last"] = LawOutput(cmd.force, cmd.saturated)
            return cmd

        def held() -> Command:
            idx = core.latest.sample_index if core.latest is not None else 0
            core.stats.record_command((False, False), True)
            return Command(idx, state["last"].force, (False, False), True)
        core._law_command = remember  # type: ignore[method-assign]  # noqa: SLF001
        core._failsafe_command = held  # type: ignore[method-assign]  # noqa: SLF001
    if has("delay-by-index"):
        by_index: dict[int, LawOutput] = {}
        zero = LawOutput((0.0, 0.0), (False, False))

        def by_sample_index(m: Measurement) -> Command:
            by_index[m.sample_index] = core.law.evaluate(*m.u_yf)
            out = by_index.get((m.sample_index - DELAY) & 0xFFFFFFFF, zero)
            core.stats.control_samples += 1
            core.stats.record_command(out.saturated, False)
            return Command(m.sample_index, out.force, out.saturated, False)
        core._law_command = by_sample_index  # type: ignore[method-assign]  # noqa: SLF001


def _patch_receive(loop: ControllerLoop, has) -> None:  # type: ignore[no-untyped-def]
    core, ep, rx = loop.core, loop.endpoint, loop.stats.rx
    accept = ep.accept
    codec = ep.codec

    def accept_wrongly(msg: can.Message):  # type: ignore[no-untyped-def]
        if has("fed-by-dropped") and ep.session and msg.arbitration_id == codec.measurement.frame_id:
            payload = accept(msg)
            if payload is None and core.latest is not None:  # a dropped measurement feeds the watchdog
                core.watchdog.feed(time.monotonic())
            return payload
        if has("own-kind-rejected") and not msg.is_extended_id and msg.arbitration_id in ep._own:  # noqa: SLF001
            rx.received += 1
            rx.rejected["unknown_id"] += 1
            return None
        if has("remote-as-id") and msg.is_remote_frame:
            rx.received += 1
            rx.rejected["unknown_id"] += 1
            return None
        if has("classic-as-format") and not msg.is_fd:
            rx.received += 1
            rx.rejected["format"] += 1
            return None
        spec_ = None if msg.is_extended_id else codec.spec_for_id(msg.arbitration_id)
        if has("unknown-id-as-dlc") and not msg.is_extended_id and spec_ is None:
            rx.received += 1
            rx.rejected["dlc"] += 1
            return None
        if has("dlc-as-format") and spec_ is not None and len(msg.data) != spec_.length:
            rx.received += 1
            rx.rejected["format"] += 1
            return None
        if has("counter-before-session") and not msg.is_extended_id and msg.is_fd:
            spec_ = codec.spec_for_id(msg.arbitration_id)
            if spec_ is not None and spec_.sender != "CTRL" and len(msg.data) == spec_.length and \
                    e2e.check_profile5(msg.data, spec_.data_id):
                try:
                    payload = codec.decode(spec_, msg.data)
                except FrameRejected:
                    return accept(msg)
                if payload.session != ep.session and ep.session:
                    ep._monitors[spec_.frame_id].check(msg.data[2])  # noqa: SLF001
        return accept(msg)
    ep.accept = accept_wrongly  # type: ignore[method-assign]
    if has("first-counter-after-255"):
        bind = ep.bind

        def bind_after_255(session: int) -> None:
            bind(session)
            for monitor in ep._monitors.values():  # noqa: SLF001
                monitor.last = 255
        ep.bind = bind_after_255  # type: ignore[method-assign]
    if has("repeat-accepted"):
        for fid in ep._monitors:  # noqa: SLF001
            ep._monitors[fid] = _RepeatBlind()  # noqa: SLF001
    on_foreign = ep.on_foreign

    def foreign(payload):  # type: ignore[no-untyped-def]
        if has("acts-on-foreign") and isinstance(payload, Measurement) and ep.session:
            cmd = core.on_measurement(payload, time.monotonic())
            if cmd is not None:
                ep.send(cmd)
            return
        if has("binds-without-pair-request") and isinstance(payload, PlantStatus) and ep.session == 0 and \
                payload.state is PlantState.INIT and loop._bind_to is None:  # noqa: SLF001
            loop._bind_to = payload.session  # noqa: SLF001
            return
        on_foreign(payload)  # type: ignore[misc]
    ep.on_foreign = foreign
    if has("stops-on-paused"):
        handle = loop._handle  # noqa: SLF001

        def handle_paused(msg: can.Message, now: float) -> None:
            handle(msg, now)
            if not msg.is_extended_id and msg.arbitration_id == codec.plant_status.frame_id and \
                    len(msg.data) == codec.plant_status.length and msg.data[3] == PlantState.PAUSED:
                loop.stop.set("PlantStatus PAUSED")
        loop._handle = handle_paused  # type: ignore[method-assign]  # noqa: SLF001


def _patch_status(loop: ControllerLoop, has) -> None:  # type: ignore[no-untyped-def]
    core, stats = loop.core, loop.stats
    status_of = core.status
    n = {"status": 0, "last": 0}

    def wrong_status(state: ControllerState | None = None, contract_version: int = 0) -> ControllerStatus:
        s = status_of(state, contract_version)
        n["status"] += 1
        fix: dict = {}
        if has("frames-sent-commands-only"):
            fix["frames_sent"] = stats.commands_sent
        if has("received-accepted-only"):
            fix["frames_received"] = stats.rx.accepted
        if has("stale-last-index"):
            if stats.control_samples % 8 == 0:
                n["last"] = stats.last_sample_index
            fix["last_sample_index"] = n["last"]
        if has("duty-slots-swapped"):
            fix["saturation_duty"] = (s.saturation_duty[1], s.saturation_duty[0])
        if has("samples-count-failsafe"):
            fix["control_samples"] = stats.commands_sent
        if has("deadline-misses-ticking"):
            fix["deadline_misses"] = n["status"]
        if has("state-always-running") and s.state is not ControllerState.SHUTDOWN:
            fix["state"] = ControllerState.RUNNING
        if has("mode-flips") and n["status"] > 5:
            fix["mode"] = ControllerMode.REALTIME
        if has("trips-not-counted"):
            fix["watchdog_trips"] = 0
        if has("lost-not-counted"):
            fix["lost_frames"] = 0
        if has("no-recovery") and stats.watchdog_trips and s.state is ControllerState.RUNNING:
            fix["state"] = ControllerState.FAILSAFE
        return _replace(s, **fix)
    core.status = wrong_status  # type: ignore[method-assign]
    if has("no-shutdown-status"):
        send = loop.endpoint.send

        def no_final(payload):  # type: ignore[no-untyped-def]
            if isinstance(payload, ControllerStatus) and loop.stop.requested:
                return None
            return send(payload)
        loop.endpoint.send = no_final  # type: ignore[method-assign]


def _replace(s: ControllerStatus, **fix) -> ControllerStatus:  # type: ignore[no-untyped-def]
    return replace(s, **fix) if fix else s


def _patch_encode(loop: ControllerLoop, has) -> None:  # type: ignore[no-untyped-def]
    ep = loop.endpoint
    codec = ep.codec
    encode = ep.encode

    def encode_wrongly(payload):  # type: ignore[no-untyped-def]
        msg = encode(payload)
        spec_ = codec.spec_of(payload)
        data = bytearray(msg.data)
        if has("session-zero") and ep.session:
            _, data = codec.encode(payload, data[2], 0)
        if has("frozen-counter"):
            data[2] = 0
        if has("dirty-unused-bits") and isinstance(payload, Command):
            data[15] |= 0x80  # bit 127: unused
        how = "swapped-id" if has("crc-swapped-id") else "no-data-id" if has("crc-no-data-id") else "right"
        msg.data = _recrc(data, spec_.data_id, how)
        return msg
    ep.encode = encode_wrongly  # type: ignore[method-assign]


class ThreadController:
    """A (broken) built-in controller loop in a thread, behind the checker's launcher interface."""

    def __init__(self, channel: str, defects: tuple[str, ...] = (), session: int | None = None,
                 version: int | None = None, realtime: RealTime | None = None) -> None:
        self.channel = channel
        self.defects = defects
        self.realtime = realtime
        self.session = session
        self.version = version
        self.description = "in-thread controller" + (f" with {', '.join(defects)}" if defects else "")
        self.loop: ControllerLoop | None = None
        self.thread: threading.Thread | None = None
        self.bus: can.BusABC | None = None
        self.lines: collections.deque[str] = collections.deque(maxlen=200)
        self.code: int | None = None
        self.crash: str | None = None

    def start(self) -> None:
        self.bus = open_bus("rotorbus", self.channel, frame_path="python")  # the defects live in Python code
        self.code = None
        self.loop = make_loop(self.defects, self.bus, self.session, version=self.version,
                              log=lambda line: self.lines.append(f"controller: {line}"), realtime=self.realtime)
        self.thread = threading.Thread(target=self._run, daemon=True, name="fixture-controller")
        self.thread.start()

    def _run(self) -> None:
        loop = self.loop
        try:
            loop.run()  # type: ignore[union-attr]
        except Exception:  # noqa: BLE001 (a crash: its traceback is the stderr)
            self.lines.extend(traceback.format_exc().splitlines())
            self.code = 1
            return
        if loop.stop.failure:  # type: ignore[union-attr]
            self.lines.append(f"rotor-cosim controller: {loop.stop.reason}")  # type: ignore[union-attr]
        sigterm = loop.stop.reason == "SIGTERM" and "sigterm-exit-1" in self.defects  # type: ignore[union-attr]
        self.code = 1 if loop.stop.failure or sigterm else 0  # type: ignore[union-attr]

    def alive(self) -> bool:
        return self.thread is not None and self.thread.is_alive()

    def exit_status(self) -> int | None:
        return None if self.alive() else self.code

    def stderr_tail(self, n: int = 5) -> list[str]:
        return list(self.lines)[-n:]

    def terminate(self) -> None:
        if self.loop is not None:
            self.loop.stop.set("SIGTERM")

    def wait(self, timeout: float) -> int | None:
        if self.thread is not None:
            self.thread.join(timeout)
        return self.exit_status()

    def stop(self, timeout: float = 5.0) -> int | None:
        if self.loop is not None and self.alive():
            self.loop.stop.set("test over")
        code = self.wait(timeout)
        if self.bus is not None:
            self.bus.shutdown()
            self.bus = None
        return code

    def restart(self) -> None:
        self.stop()
        self.start()


