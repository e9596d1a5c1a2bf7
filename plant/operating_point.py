"""The operating point of a study or run: model, omega_w, speed and the equilibrium there, computed once.

Everything downstream (the reference cycle, the start state, the summary's equilibrium offset, the
FMU's nominal speed) takes this object instead of re-deriving omega_w or the equilibrium. The
reductions (Eqs. 11-24) are memoized by (gamma, order, actuator), so a run's reference and start state
share one CMR.

Layer 4 (rotor reduction): may import layers 0-4 (jets, reduction core, actuator, model, rotor reduction).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from plant.equilibrium import Equilibrium, solve_equilibrium
from plant.linear import instability_speed
from plant.model import RotorModel
from plant.rotor_cmr import RotorReduction, reduce_rotor
from plant.sampled_control import SampledActuator
from plant.units import RAD_S_PER_RPM, rad_s_to_rpm, rpm_to_rad_s

# rpm exists only at the user interface (CLI, JSON, sweep files); the conversions are plant.units' (re-exported)
__all__ = ["RAD_S_PER_RPM", "OperatingPoint", "rad_s_to_rpm", "rpm_to_rad_s"]


@dataclass(frozen=True, eq=False)
class OperatingPoint:
    """model + omega_w + speed + the static equilibrium at that speed (Eq. 2); reductions memoized."""

    model: RotorModel
    omega_w_rad_s: float | None  # the instability speed; None when the caller never needed it
    speed_rad_s: float
    equilibrium: Equilibrium
    _reductions: dict = field(default_factory=dict, repr=False)

    @classmethod
    def at(cls, model: RotorModel, *, speed_rad_s: float | None = None, speed_offset_rad_s: float | None = None,
           omega_w_rad_s: float | None = None) -> OperatingPoint:
        """The operating point at an absolute speed, or at ``speed_offset_rad_s`` past omega_w.

        omega_w is located (once) unless given; the equilibrium is solved once, from a cold start,
        so the same speed gives bit for bit the same equilibrium whether omega_w was given or found.
        """
        if (speed_rad_s is None) == (speed_offset_rad_s is None):
            raise ValueError("give exactly one of speed_rad_s and speed_offset_rad_s")
        if omega_w_rad_s is None:
            omega_w_rad_s = instability_speed(model).speed_rad_s
        omega_w = float(omega_w_rad_s)
        speed = float(speed_rad_s) if speed_rad_s is not None else omega_w + float(speed_offset_rad_s)
        if not (np.isfinite(speed) and speed > 0):
            raise ValueError(f"speed {rad_s_to_rpm(speed):g} rpm must be positive")
        return cls(model, omega_w, speed, solve_equilibrium(model, speed))

    @classmethod
    def at_speed(cls, model: RotorModel, speed_rad_s: float) -> OperatingPoint:
        """An operating point whose omega_w is not needed (plant-level callers: transients, tests)."""
        return cls(model, None, float(speed_rad_s), solve_equilibrium(model, float(speed_rad_s)))

    @property
    def speed_offset_rad_s(self) -> float | None:
        return None if self.omega_w_rad_s is None else self.speed_rad_s - self.omega_w_rad_s

    @property
    def relative_offset_m(self) -> np.ndarray:
        """Equilibrium journal-minus-foundation displacement (y, z) of each bearing, shape (n_bearings, 2), m."""
        return self.model.relative(self.equilibrium.x)

    def reduction(self, gamma: float | None = None, order: int = 11,
                  actuator: SampledActuator | None = None) -> RotorReduction:
        """The CMR at this speed at the fixed ``order`` for ``gamma`` (None: the scenario's control.gamma;
        one value for every actuator or one per actuator), memoized.

        ``actuator``: the sampled actuator the cubic force goes through (None: the continuous force of
        Eq. 10). The adaptive order over these reductions: cosim.run.reference.
        """
        g = self.model.gamma if gamma is None else gamma
        g = float(g) if np.ndim(g) == 0 else tuple(float(v) for v in np.ravel(g))
        key = (g, int(order)) if actuator is None else (g, int(order), actuator)
        red = self._reductions.get(key)
        if red is None:
            red = self._reductions[key] = reduce_rotor(self.model, self.speed_rad_s, order=int(order), gamma=g,
                                                       equilibrium=self.equilibrium, actuator=actuator)
        return red
