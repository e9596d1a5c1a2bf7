"""The CMR reference limit cycle for a run's speed and gamma (the co-simulation's yardstick)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plant.operating_point import OperatingPoint
from plant.rotor_cmr import PredictedCycle


@dataclass(frozen=True)
class Reference:
    cycle: PredictedCycle | None  # None: no cycle predicted at this speed (stable equilibrium, no whip cycle)
    all_cycles: list[PredictedCycle]
    order: int

    def to_dict(self) -> dict:
        return {
            "order": self.order,
            "cycle": None if self.cycle is None else self.cycle.to_dict(),
            "cycles": [c.to_dict() for c in self.all_cycles],
        }

    def summary_dict(self) -> dict | None:
        """What the outcome test needs of the reference: amplitude, frequency, stability (None: no cycle)."""
        c = self.cycle
        if c is None:
            return None
        return {"amplitude_rms_bearing1": c.amplitude_rms(0), "frequency_hz": c.frequency_hz, "stable": c.stable}


def reference_cycle(op: OperatingPoint, gamma: float, *, order: int = 11) -> Reference:
    """The stable predicted cycle if there is one (what a run should settle on), else the unstable one."""
    cycles = op.reduction(gamma, order).cycles()
    stable = [c for c in cycles if c.stable]
    chosen = min(stable, key=lambda c: c.a) if stable else (min(cycles, key=lambda c: c.a) if cycles else None)
    return Reference(chosen, cycles, order)


def reference_message(ref: Reference) -> tuple:
    """Values for the /reference channel (messages.REFERENCE)."""
    c = ref.cycle
    if c is None:
        return (0.0, np.nan, np.nan, 0.0, 0.0, 0.0, False, [], [], [])
    rel = c.relative[0]
    gamma = float(np.ravel(c.gamma)[0])  # one per actuator when they differ: the first's (slot 1)
    return (0.0, c.speed_rad_s, gamma, c.amplitude_rms(0), c.eccentricity_max(0), c.frequency_hz, c.stable,
            rel[0], rel[1], c.foundation[0, 0])
