"""When a command takes effect, and how late commands really were (docs/timing.md).

Lock-step: the command answering sample k is awaited and takes effect at sample k. Real time with a
latency budget of L whole samples: it takes effect at the start of sample k + L, never earlier; one
that has not arrived by then is a deadline miss (the previous force is held) and is not applied when it
comes. So the plant sees the controller's delay N plus L, deterministically, and a real-time run without
a miss is the lock-step run with N + L samples of delay.

:class:`LatencyBudget` keeps, for every command, its realized latency: the sample during which the
master first saw it minus the sample it answers (``SampleIndexEcho``), counted per whole sample.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from buscontract.messages import Command


@dataclass
class LatencyBudget:
    """Realized latency per command and, in real time (``budget`` = L), which command is due at each sample."""

    budget: int | None = None  # None: lock-step (a command takes effect on arrival)
    counts: dict[int, int] = field(default_factory=dict)  # realized latency [samples] -> commands
    misses: int = 0  # samples whose command had not arrived by its deadline (force held)
    late: int = 0  # commands that came after their deadline (not applied)
    _pending: dict[int, Command] = field(default_factory=dict, repr=False)

    def arrive(self, cmd: Command, k: int) -> int:
        """``cmd`` was first seen by the master during sample ``k``; returns its latency in samples."""
        lat = k - cmd.sample_index
        self.counts[lat] = self.counts.get(lat, 0) + 1
        if self.budget is not None:
            if lat > self.budget:
                self.late += 1
            else:
                self._pending[cmd.sample_index] = cmd
        return lat

    def due(self, k: int) -> Command | None:
        """Real time: the command that takes effect at sample ``k`` (answering k - L), or None (a miss once
        k - L >= 0)."""
        j = k - self.budget
        cmd = self._pending.pop(j, None)
        if cmd is None and j >= 0:
            self.misses += 1
        if len(self._pending) > 4 * self.budget + 4:  # answers to samples whose deadline passed (repeats)
            for old in [i for i in self._pending if i < j]:
                del self._pending[old]
        return cmd

    @property
    def commands(self) -> int:
        return sum(self.counts.values())

    def summary(self) -> dict:
        """The realized latency distribution and its declared budget (the run summary's ``latency``)."""
        counts = {str(k): v for k, v in sorted(self.counts.items())}
        n = self.commands
        worst = max(self.counts) if self.counts else None
        typical = max(self.counts, key=self.counts.get) if self.counts else None
        return {"budget_samples": self.budget, "commands": n, "counts_by_samples": counts,
                "typical_samples": typical, "max_samples": worst, "deadline_misses": self.misses,
                "late_commands": self.late,
                "on_time_fraction": None if not n or self.budget is None else
                sum(v for k, v in self.counts.items() if k <= self.budget) / n}
