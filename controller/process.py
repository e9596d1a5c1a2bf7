"""The controller's I/O loop: bus in, ControllerCore, bus out; signals, status frames, pairing.

A controller is bound to one master session (``session``, given by the master that starts
it) or starts unbound and binds to the first master heartbeat that asks for a free
controller (PlantStatus with PairRequest = 1). Once bound it ends when its master sends
PlantStatus STOP or falls silent for ``heartbeat_timeout`` s (no PlantStatus of its session).
A master on another bus contract version ends it with a one-line reason.

Hot path: on a compiled rotorbus (:mod:`buscontract.fastpath`) one C call receives, validates and
decodes the next measurement and one encodes, protects and sends the command; other frames (status,
foreign, corrupt) take the Python checks as before. ``frame_path`` says which path the loop uses. The
cyclic garbage collector is kept out of the loop (:func:`buscontract.realtime.gc_paused`).
"""

from __future__ import annotations

import contextlib
import math
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import FrameType

import can

from buscontract.codec import Codec
from buscontract.endpoint import SESSION_MAX, Endpoint
from buscontract.messages import (
    Command,
    ControllerState,
    ControllerStatus,
    Measurement,
    Payload,
    PlantState,
    PlantStatus,
)
from buscontract.realtime import gc_paused
from buscontract.spec import CONTROLLER_NODE
from controller.core import ControllerCore, CoreConfig
from controller.options import HEARTBEAT_TIMEOUT
from controller.stats import ControllerStats

MAX_WAIT = 0.05  # longest blocking receive, bounds the reaction time to signals [s]


_PAYLOADS = frozenset((Measurement, Command, PlantStatus, ControllerStatus))


class StopFlag:
    """Set by SIGINT/SIGTERM (or a PlantStatus STOP frame) to end the loop cleanly.

    ``failure`` marks a stop that is an error (lost master, contract mismatch): exit code 1.
    """

    def __init__(self) -> None:
        self.requested = False
        self.reason = ""
        self.failure = False

    def set(self, reason: str, failure: bool = False) -> None:
        """Request the loop to stop."""
        if not self.requested:
            self.requested = True
            self.reason = reason
            self.failure = failure

    def handler(self, signum: int, _frame: FrameType | None) -> None:
        """Signal handler."""
        self.set(signal.Signals(signum).name)

    def install(self) -> None:
        """Route SIGINT and SIGTERM to this flag."""
        signal.signal(signal.SIGINT, self.handler)
        signal.signal(signal.SIGTERM, self.handler)


@dataclass(frozen=True)
class LoopConfig:
    """Core configuration plus the status-frame period [s] (0 disables periodic status)."""

    core: CoreConfig
    status_period: float = 0.1
    session: int | None = None  # None: unbound, pair with the first master asking for one
    heartbeat_timeout: float = HEARTBEAT_TIMEOUT

    def __post_init__(self) -> None:
        if not (math.isfinite(self.status_period) and 0 <= self.status_period <= 3600):
            raise ValueError(f"status_period must be in [0, 3600] s, got {self.status_period}")
        if self.session is not None and not 1 <= self.session <= SESSION_MAX:
            raise ValueError(f"session must be in [1, {SESSION_MAX}], got {self.session}")
        if not (math.isfinite(self.heartbeat_timeout) and 0 < self.heartbeat_timeout <= 3600):
            raise ValueError(f"heartbeat_timeout must be in (0, 3600] s, got {self.heartbeat_timeout}")


class ControllerLoop:
    """Runs a ControllerCore on a python-can bus until stopped; returns its statistics."""

    def __init__(self, bus: can.BusABC, config: LoopConfig, stop: StopFlag | None = None,
                 clock: Callable[[], float] = time.monotonic, codec: Codec | None = None,
                 log: Callable[[str], None] | None = None) -> None:
        self.bus = bus
        self.config = config
        self.stop = stop if stop is not None else StopFlag()
        self.clock = clock
        self.log = log if log is not None else _stderr
        self.stats = ControllerStats()
        self.core = ControllerCore(config.core, self.stats)
        self.endpoint = Endpoint(bus, CONTROLLER_NODE, codec, rx=self.stats.rx,
                                 session=config.session or 0)
        self.endpoint.on_foreign = self._on_foreign
        self.frame_path = self.endpoint.frame_path
        self.stats.frame_path = self.frame_path
        self.version = self.endpoint.codec.contract.version
        self.plant_rate: float | None = None
        self._next_status = math.inf
        self._heartbeat_expires = math.inf  # armed while bound
        self._foreign_logged: set[int] = set()
        self._mismatch_logged: set[str] = set()
        self._bind_to: int | None = None

    @property
    def session(self) -> int:
        """The session this controller is bound to (0: unbound)."""
        return self.endpoint.session

    # ------------------------------------------------------------------ frames
    def _send_status(self, now: float, state: ControllerState | None = None) -> None:
        self.stats.status_sent += 1  # counted before encoding so the frame includes itself
        self.endpoint.send(self.core.status(state, self.version))
        period = self.config.status_period
        self._next_status = now + period if period > 0 else math.inf

    def _on_foreign(self, payload: Payload) -> None:
        """A frame of another session: pair with it if it asks for us, else log it once."""
        if isinstance(payload, PlantStatus) and self.endpoint.session == 0 and payload.pair_request \
                and payload.state is PlantState.INIT and self._bind_to is None:
            self._bind_to = payload.session
            if payload.contract_version != self.version:
                self._mismatch(payload.contract_version)
            return
        session = payload.session
        if session not in self._foreign_logged and session != 0:
            self._foreign_logged.add(session)
            self.log(f"ignoring frames of session 0x{session:04X} (another master-controller "
                     f"pair on this bus); this controller: "
                     + (f"session 0x{self.session:04X}" if self.session else "unbound"))

    def _mismatch(self, theirs: int) -> None:
        shown = f"version {theirs}" if theirs else "version 1 (unversioned)"
        self.stop.set(f"the master speaks bus contract {shown}, this controller version "
                      f"{self.version}", failure=True)

    def _bind(self, now: float) -> None:
        session, self._bind_to = self._bind_to, None
        if self.stop.requested or session is None:
            return
        self.endpoint.bind(session)
        self._heartbeat_expires = now + self.config.heartbeat_timeout
        self.log(f"paired with master session 0x{session:04X}")
        self._send_status(now)  # the answer the master waits for

    def _handle(self, msg: can.Message, now: float) -> None:
        why = self.endpoint.codec.status_mismatch(msg)
        if why is not None and why not in self._mismatch_logged:  # another length: undecodable
            self._mismatch_logged.add(why)
            self.log(f"ignoring a master of another contract version: {why}")
        payload = self.endpoint.accept(msg)
        if self._bind_to is not None:
            self._bind(now)
        if payload is not None:
            self._act(payload, now)

    def _source(self) -> Callable[[float], object]:
        """What the loops call for the next item: ``recv(timeout)`` of the bus, or on the compiled path the C
        receive that returns a payload it accepted, a frame for the Python checks, or None."""
        fast = self.endpoint._fast
        return fast.receive if fast is not None and fast.fused else self.bus.recv

    def _dispatch(self, item: object, now: float) -> None:
        """One item from ``_source()``: a payload the C side accepted, or a frame (Message or Frame) to check."""
        if type(item) not in _PAYLOADS:
            self._handle(item, now)  # type: ignore[arg-type]
            return
        if self._bind_to is not None:
            self._bind(now)
        self._act(item, now)  # type: ignore[arg-type]

    def _act(self, payload: Payload, now: float) -> None:
        if isinstance(payload, Measurement):
            self.endpoint.send(self.core.on_measurement(payload, now))
            self.core.answered_late(now, self.clock())
        elif isinstance(payload, PlantStatus):
            self._heartbeat_expires = now + self.config.heartbeat_timeout
            if payload.contract_version != self.version:
                self._mismatch(payload.contract_version)
                return
            rate = self.config.core.sample_rate
            if self.plant_rate is None and payload.sample_rate > 0 and \
                    abs(payload.sample_rate - rate) > 1e-6 * rate:
                self.log(f"warning: the master reports {payload.sample_rate:g} Hz, "
                         f"--sample-rate is {rate:g} Hz (the delay counts samples)")
            self.plant_rate = payload.sample_rate
            if payload.state is PlantState.STOP:
                self.stop.set("PlantStatus STOP")

    def _check_heartbeat(self, now: float) -> None:
        if now > self._heartbeat_expires and not self.stop.requested:
            self.stop.set(f"master heartbeat lost: no PlantStatus of session 0x{self.session:04X} "
                          f"for {self.config.heartbeat_timeout:g} s", failure=True)

    def _housekeeping(self, now: float) -> None:
        self._check_heartbeat(now)
        cmd = self.core.poll_watchdog(now)
        if cmd is not None:
            self.endpoint.send(cmd)
        if now >= self._next_status:
            self._send_status(now)

    # ------------------------------------------------------------------ loops
    def _serve(self) -> None:
        """Answer each measurement as it arrives (both modes); between frames, heartbeat, watchdog, status."""
        nxt, clock, stop, core = self._source(), self.clock, self.stop, self.core
        while not stop.requested:
            now = clock()
            wake = min(self._next_status, core.watchdog.expires_at, self._heartbeat_expires,
                       now + MAX_WAIT)
            item = nxt(max(wake - now, 0.0))
            while item is not None:  # drain what queued up: a descheduled process judges the heartbeat and
                self._dispatch(item, clock())  # watchdog only after it has read the frames that renew them
                if stop.requested:
                    break
                item = nxt(0.0)
            self._housekeeping(clock())

    def run(self) -> ControllerStats:
        """Announce (status frame), loop until stopped, send a final SHUTDOWN status.

        The garbage collector's one full collection (and freeze) comes before the announcement: the master
        starts on it, and a collection after it would make the first answers late.
        """
        with gc_paused():
            self.stats.gc_paused = True
            now = self.clock()
            if self.session:
                self._heartbeat_expires = now + self.config.heartbeat_timeout
            self._send_status(now)
            try:
                self._serve()
            finally:
                self._send_status(self.clock(), ControllerState.SHUTDOWN)
        return self.stats


def _stderr(line: str) -> None:
    """Default log sink: one line on stderr, silently dropped when stderr is gone."""
    with contextlib.suppress(BrokenPipeError, OSError, ValueError):
        print(f"controller: {line}", file=sys.stderr, flush=True)
