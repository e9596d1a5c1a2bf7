"""Measurement watchdog; time is always passed in."""

from __future__ import annotations

import math
from enum import Enum


class WatchdogState(Enum):
    """WAITING: no frame yet; OK: frames on time; TRIPPED: timed out."""

    WAITING = "waiting"
    OK = "ok"
    TRIPPED = "tripped"


class Watchdog:
    """Trips when no frame was fed for more than ``timeout`` seconds (injectable clock)."""

    __slots__ = ("timeout", "state", "last_feed", "trips", "recoveries")

    def __init__(self, timeout: float) -> None:
        if not (math.isfinite(timeout) and timeout > 0):
            raise ValueError(f"watchdog timeout must be a positive number of seconds, got {timeout}")
        self.timeout = timeout
        self.state = WatchdogState.WAITING
        self.last_feed = -math.inf
        self.trips = 0
        self.recoveries = 0

    @property
    def healthy(self) -> bool:
        """True while frames arrive on time."""
        return self.state is WatchdogState.OK

    @property
    def expires_at(self) -> float:
        """Time at which the watchdog trips unless fed (inf unless OK)."""
        return self.last_feed + self.timeout if self.state is WatchdogState.OK else math.inf

    def feed(self, now: float) -> bool:
        """A frame arrived at ``now``; True if this recovers from TRIPPED."""
        self.last_feed = now
        if self.state is WatchdogState.OK:
            return False
        recovered = self.state is WatchdogState.TRIPPED
        if recovered:
            self.recoveries += 1
        self.state = WatchdogState.OK
        return recovered

    def poll(self, now: float) -> bool:
        """True exactly when the watchdog trips at this check."""
        if self.state is WatchdogState.OK and now - self.last_feed > self.timeout:
            self.state = WatchdogState.TRIPPED
            self.trips += 1
            return True
        return False
