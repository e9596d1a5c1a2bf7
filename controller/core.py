"""The controller's state machine: law + watchdog + statistics, free of I/O and clocks.

Every method takes ``now`` (seconds, any monotonic clock) so tests can inject time and a
sweep can run the controller in-process. Lock-step outputs depend only on the sequence
of measurements, never on ``now``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from buscontract.messages import (
    Command,
    ControllerMode,
    ControllerState,
    ControllerStatus,
    Measurement,
)
from controller.law import ControlLaw, CubicLaw
from controller.stats import ControllerStats
from controller.watchdog import Watchdog

WATCHDOG_MAX = 3600.0


class Mode(StrEnum):
    """Timing mode of the controller."""

    LOCKSTEP = "lockstep"
    REALTIME = "realtime"


def default_watchdog_timeout(mode: Mode, sample_rate: float) -> float:
    """1 s in lock-step (the master may pause); 20 samples, at least 50 ms, in real time."""
    if mode is Mode.LOCKSTEP:
        return 1.0
    return max(0.05, 20.0 / sample_rate)


@dataclass(frozen=True)
class CoreConfig:
    """The law (with its sample rate), timing mode, watchdog timeout [s]."""

    law: ControlLaw
    mode: Mode = Mode.LOCKSTEP
    watchdog_timeout: float | None = None

    def __post_init__(self) -> None:
        wd = self.watchdog_timeout
        if wd is not None and not (math.isfinite(wd) and 0 < wd <= WATCHDOG_MAX):
            raise ValueError(f"watchdog_timeout must be in (0, {WATCHDOG_MAX:g}] s, got {wd!r}")

    @property
    def sample_rate(self) -> float:
        """The law's sample rate [Hz]."""
        return self.law.sample_rate_hz

    @property
    def timeout(self) -> float:
        """Effective watchdog timeout [s]."""
        if self.watchdog_timeout is not None:
            return self.watchdog_timeout
        return default_watchdog_timeout(self.mode, self.sample_rate)


class ControllerCore:
    """step(measurement) -> command, plus the watchdog state machine (docs/controller-contract.md, section 6).

    Both modes answer every accepted measurement at once with one command echoing its sample index,
    computed from sample k - N through the delay line; the master decides when it takes effect (lock-step:
    at once, it waits for it; real time: at sample k + L, its latency budget). No clock enters the numbers,
    so a real-time run without a missed deadline is the lock-step run with N + L samples of delay.

    On a watchdog trip (no measurement for the timeout) :meth:`poll_watchdog` returns one zero-force failsafe
    command echoing the last answered sample. Lock-step keeps the delay line, so the answers stay bit-for-bit
    reproducible; real time empties it, so stale forces never reappear. The next measurement recovers.
    """

    def __init__(self, config: CoreConfig, stats: ControllerStats | None = None) -> None:
        self.config = config
        self.law = CubicLaw(config.law)
        self.watchdog = Watchdog(config.timeout)
        self.stats = stats if stats is not None else ControllerStats()
        self.mode = config.mode
        self.latest: Measurement | None = None
        self._lockstep = config.mode is Mode.LOCKSTEP

    @property
    def state(self) -> ControllerState:
        """RUNNING while measurements are on time, FAILSAFE otherwise, INIT before any."""
        if self.watchdog.healthy:
            return ControllerState.RUNNING
        if self.latest is None:
            return ControllerState.INIT
        return ControllerState.FAILSAFE

    def _law_command(self, m: Measurement) -> Command:
        out = self.law.step(m.u_yf[0], m.u_yf[1])
        stats = self.stats
        stats.control_samples += 1
        stats.record_command(out.saturated, False)
        return Command(m.sample_index, out.force, out.saturated, False)

    def _failsafe_command(self) -> Command:
        idx = self.latest.sample_index if self.latest is not None else 0
        self.stats.record_command((False, False), True)
        return Command(idx, (0.0, 0.0), (False, False), True)

    def on_measurement(self, m: Measurement, now: float) -> Command:
        """A valid measurement arrived at ``now``: its command (from sample k - N)."""
        if self.watchdog.feed(now):
            self.stats.watchdog_recoveries += 1
        self.latest = m
        self.stats.last_sample_index = m.sample_index
        return self._law_command(m)

    def answered_late(self, arrived: float, sent: float) -> None:
        """Real time: count a deadline miss when the answer left more than one sample period after the
        measurement arrived (the controller's own share of the master's latency budget overran)."""
        if not self._lockstep and sent - arrived > 1.0 / self.config.sample_rate:
            self.stats.deadline_misses += 1

    def poll_watchdog(self, now: float) -> Command | None:
        """Check the timeout; on a trip return the failsafe command to send (real time also empties the line)."""
        if not self.watchdog.poll(now):
            return None
        self.stats.watchdog_trips += 1
        if not self._lockstep:
            self.law.reset()
        return self._failsafe_command()

    def status(self, state: ControllerState | None = None,
               contract_version: int = 0) -> ControllerStatus:
        """ControllerStatus payload (``state`` overrides, e.g. SHUTDOWN)."""
        mode = ControllerMode.LOCKSTEP if self._lockstep else ControllerMode.REALTIME
        return self.stats.to_status(self.state if state is None else state, mode,
                                    contract_version)
