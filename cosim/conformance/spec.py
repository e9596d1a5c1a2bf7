"""What the controller under test was configured with, and how patient the checker is.

The checks hold a controller to the law it was started with (``law``: per slot gamma, force limit and
delay) and to its timing (mode, watchdog, status period, heartbeat timeout); the master's own deadlines
(the lock-step command timeout, the real-time latency budget) are those ``rotor-cosim run`` applies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.law import ControlLaw

#: the lock-step master's wait for each command [s] (cosim.run.setup.RunConfig.command_timeout_s, whose
#: default tests/test_check_controller.py holds this to)
MASTER_COMMAND_TIMEOUT_S = 0.25
#: a bound controller's default master-heartbeat timeout [s] (docs/controller-contract.md, section 6a)
HEARTBEAT_TIMEOUT_S = 3.0
MODES = ("lockstep", "realtime")


def default_watchdog_timeout(mode: str, sample_rate: float) -> float:
    """1 s in lock-step; 20 samples, at least 50 ms, in real time (the contract's defaults)."""
    return 1.0 if mode == "lockstep" else max(0.05, 20.0 / sample_rate)


@dataclass(frozen=True)
class ControllerSpec:
    """The controller's configuration (what its answers are judged against) and the checker's patience.

    ``law``: per-slot gamma [N/m^3], force limit [N] and delay [samples], and the sample rate [Hz] (sent in
    PlantStatus; real time: the rate the checker streams at); ``mode`` lockstep or realtime;
    ``latency_budget`` [samples] (real time: a command answering sample k must arrive before sample
    k + L starts); ``watchdog_timeout`` [s] (None: the mode's default); ``status_period`` [s];
    ``heartbeat_timeout`` [s] (the controller's, for the heartbeat-loss check); ``command_timeout`` [s]
    (the lock-step master's deadline); ``force_tolerance`` [N] (0: bit for bit); ``startup_timeout`` [s];
    ``reply_timeout`` [s] (how long the checker waits for a reply, to tell late from missing);
    ``max_late_fraction`` (real time: answers later than the budget allowed, as a fraction);
    ``shutdown`` (end with PlantStatus STOP); ``session`` (that of a controller started bound, else None).
    """

    law: ControlLaw
    mode: str = "lockstep"
    latency_budget: int = 1
    watchdog_timeout: float | None = None
    status_period: float = 0.1
    heartbeat_timeout: float = HEARTBEAT_TIMEOUT_S
    command_timeout: float = MASTER_COMMAND_TIMEOUT_S
    force_tolerance: float = 0.0
    startup_timeout: float = 10.0
    reply_timeout: float = 2.0
    max_late_fraction: float = 0.01
    shutdown: bool = True
    session: int | None = None

    @property
    def watchdog(self) -> float:
        """The effective watchdog timeout [s]."""
        if self.watchdog_timeout is not None:
            return self.watchdog_timeout
        return default_watchdog_timeout(self.mode, self.sample_rate)

    @property
    def realtime(self) -> bool:
        return self.mode == "realtime"

    @property
    def sample_rate(self) -> float:
        """[Hz] (the law's)."""
        return self.law.sample_rate_hz

    @property
    def gammas(self) -> tuple[float, float]:
        return self.law.gammas  # type: ignore[return-value]

    @property
    def force_limits(self) -> tuple[float, float]:
        return self.law.force_limits_n  # type: ignore[return-value]

    @property
    def delays(self) -> tuple[int, int]:
        return self.law.delays  # type: ignore[return-value]

    def validate(self) -> None:
        """Raise ValueError naming the first parameter outside its allowed range."""
        if self.mode not in MODES:
            raise ValueError(f"mode must be lockstep or realtime, got {self.mode!r}")
        checks = [
            ("status_period", 0 < self.status_period <= 10, "(0, 10] s (the checker needs periodic status)"),
            ("heartbeat_timeout", 0 < self.heartbeat_timeout <= 600, "(0, 600] s"),
            ("command_timeout", 0 < self.command_timeout <= 10, "(0, 10] s"),
            ("force_tolerance", 0 <= self.force_tolerance <= 1, "[0, 1] N"),
            ("startup_timeout", 0 < self.startup_timeout <= 600, "(0, 600] s"),
            ("reply_timeout", 0 < self.reply_timeout <= 60, "(0, 60] s"),
            ("max_late_fraction", 0 <= self.max_late_fraction <= 1, "[0, 1]"),
        ]
        if self.watchdog_timeout is not None:
            checks.append(("watchdog_timeout", 0 < self.watchdog_timeout <= 60, "(0, 60] s"))
        for name, ok, allowed in checks:
            value = getattr(self, name)
            if not (math.isfinite(value) and ok):
                raise ValueError(f"{name} must be in {allowed}, got {value!r}")
        if not (isinstance(self.latency_budget, int) and 1 <= self.latency_budget <= 1000):
            raise ValueError(f"latency_budget must be an integer in [1, 1000] samples, got {self.latency_budget!r}")
        if self.session is not None and not 1 <= self.session <= 0xFFFF:
            raise ValueError(f"session must be in [1, 65535], got {self.session}")
        if self.reply_timeout <= self.command_timeout and not self.realtime:
            raise ValueError(f"reply_timeout must exceed command_timeout ({self.command_timeout:g} s), so that a late "
                             f"reply is told from a missing one, got {self.reply_timeout:g}")
