"""The CMR reference limit cycle for a run's speed, gamma and sampled actuator (the co-simulation's yardstick).

The run's controller samples u_yf at f_s and applies gamma u_yf^3 through a zero-order hold N samples
late, so by default the reference is the reduction with that hold and delay in the cubic force
(plant.sampled_control; Eqs. 10, 23a): the continuous reduction ignores the lag and misses the 1 kHz
default job by 23 %. The order is chosen so that the reference cycle is converged
(plant.cmr_convergence, :data:`REFERENCE_CONTROL`): near the fold the delayed series converges slowly
(P >= 15 for 1 %).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from plant.cmr import OrderControl
from plant.cmr_convergence import ErrorEstimate, adapt_order, cycles_estimate
from plant.operating_point import OperatingPoint
from plant.rotor_cmr import PredictedCycle, RotorReduction
from plant.sampled_control import SampledActuator

#: the reference's adaptive order: the chosen cycle's RMS to 1e-4 c_r (0.25 % of the default job's
#: cycle), orders 11, 15, ... up to max_order. The run starts on this cycle, so the order must not
#: depend on the machine's speed: no time budget applies here (``time_budget_s`` is not used), the
#: cost is bounded by max_order (P = 31: about 2.5 s of CPU on a quiet machine).
REFERENCE_CONTROL = OrderControl(amplitude_tol=1e-4, first_order=11, order_step=4, max_order=31, time_budget_s=20.0)


@dataclass(frozen=True)
class Reference:
    cycle: PredictedCycle | None  # None: no cycle predicted at this speed (stable equilibrium, no whip cycle)
    all_cycles: list[PredictedCycle]
    order: int
    actuator: SampledActuator | None = None  # the hold and delay in the reduction (None: continuous force)
    gamma: float = 0.0
    converged: bool | None = None  # None: a fixed order, not checked
    error_rms: float | None = None  # the chosen cycle's estimated truncation error, c_r
    seconds: float = 0.0  # CPU time of the reduction(s)
    reduction: RotorReduction | None = None

    @property
    def model_description(self) -> str:
        """What the reference includes, in words (summary, log metadata)."""
        a = self.actuator
        if self.gamma == 0.0:
            return "no control force (gamma = 0)"
        if a is None:
            return "continuous cubic force (no hold, no delay)"
        return (f"ZOH + {a.delay_samples}-sample delay at {a.sample_rate_hz:g} Hz "
                f"(lag {a.lag_s * 1e3:.3g} ms) in the cubic force")

    def to_dict(self) -> dict:
        return {
            "order": self.order,
            "model": self.model_description,
            "delay_in_reference": self.actuator is not None and self.gamma != 0.0,
            "actuator": None if self.actuator is None else self.actuator.to_dict(),
            "converged": self.converged,
            "error_rms_estimate": self.error_rms,
            "seconds": self.seconds,
            "cycle": None if self.cycle is None else self.cycle.to_dict(),
            "cycles": [c.to_dict() for c in self.all_cycles],
        }

    def metadata(self) -> dict[str, str]:
        """The log's "reference" metadata record: the chosen cycle and how it was computed."""
        out = {k: str(v) for k, v in (self.cycle.to_dict() if self.cycle else {"cycle": "none"}).items()}
        out.update(reference_model=self.model_description, reference_order=str(self.order),
                   delay_in_reference=str(self.actuator is not None and self.gamma != 0.0),
                   reference_converged=str(self.converged),
                   reference_sample_rate_hz="" if self.actuator is None else repr(self.actuator.sample_rate_hz),
                   reference_delay_samples="" if self.actuator is None else str(self.actuator.delay_samples))
        return out

    def summary_dict(self) -> dict | None:
        """What the outcome test needs of the reference: amplitude, frequency, stability (None: no cycle)."""
        c = self.cycle
        if c is None:
            return None
        return {"amplitude_rms_bearing1": c.amplitude_rms(0), "frequency_hz": c.frequency_hz, "stable": c.stable}

    def start_state(self, amplitude: float) -> np.ndarray:
        """The state on this reference's cycle family whose bearing-1 RMS is ``amplitude`` (fraction of c_r)."""
        from scipy.optimize import brentq

        red = self.reduction
        if red is None:
            raise ValueError("this reference keeps no reduction to start from")
        a = brentq(lambda s: red.cycle(s).amplitude_rms(0) - amplitude, 1e-9, max(3 * amplitude, 1e-6), xtol=1e-12)
        return red.equilibrium.state + red.param.evaluate(np.array([a + 0j]))[:, 0]


def _choose(cycles: list[PredictedCycle]) -> PredictedCycle | None:
    """The stable predicted cycle if there is one (what a run should settle on), else the smallest one."""
    stable = [c for c in cycles if c.stable]
    return min(stable, key=lambda c: c.a) if stable else (min(cycles, key=lambda c: c.a) if cycles else None)


def reference_cycle(op: OperatingPoint, gamma: float, *, order: int | None = 11,
                    actuator: SampledActuator | None = None, control: OrderControl | None = None) -> Reference:
    """The reference at ``op`` for ``gamma`` through ``actuator`` (None: a continuous force).

    ``order=None``: the adaptive order (``control``, default :data:`REFERENCE_CONTROL`) until the chosen
    cycle is converged; the reductions use ``op``'s equilibrium (nothing is re-solved) and are memoized
    on ``op``.
    """
    gamma = float(gamma) if np.ndim(gamma) == 0 else tuple(float(g) for g in np.ravel(gamma))  # or one per actuator
    act = actuator if np.any(np.asarray(gamma) != 0.0) else None  # no force: the hold and delay act on nothing
    t0 = time.process_time()
    if order is None:
        red, converged = _converged(op, gamma, act, control or REFERENCE_CONTROL)
    else:
        red, converged = op.reduction(gamma, order, act), None
    cycles = red.cycles()
    chosen = _choose(cycles)
    err = None if chosen is None else chosen.error_rms
    return Reference(chosen, cycles, red.order, actuator, gamma, converged, err, time.process_time() - t0, red)


def _converged(op: OperatingPoint, gamma: float, actuator: SampledActuator | None,
               control: OrderControl) -> tuple[RotorReduction, bool]:
    """The lowest order (from control.first_order) at which the cycle the run is measured against has an
    estimated error <= control.amplitude_tol (plant.cmr_convergence.adapt_order, applied to that one
    cycle: other roots of the amplitude equation do not hold the reference back; no cycle: converged)."""

    def estimate(red: RotorReduction) -> ErrorEstimate:
        target = _choose([c for c in red.cycles(include_invalid=True) if c.plausible])
        return cycles_estimate([] if target is None else [target])

    # deterministic: no time budget, the same orders on a fast, a loaded or an emulated machine
    run = adapt_order(lambda order, _previous: op.reduction(gamma, order, actuator), estimate, control,
                      control.amplitude_tol, deadline=math.inf)
    return run.result, run.converged


def reference_message(ref: Reference) -> tuple:
    """Values for the /reference channel (messages.REFERENCE)."""
    c = ref.cycle
    if c is None:
        return (0.0, np.nan, np.nan, 0.0, 0.0, 0.0, False, [], [], [])
    rel = c.relative[0]
    gamma = float(np.ravel(c.gamma)[0])  # one per actuator when they differ: the first's (slot 1)
    return (0.0, c.speed_rad_s, gamma, c.amplitude_rms(0), c.eccentricity_max(0), c.frequency_hz, c.stable,
            rel[0], rel[1], c.foundation[0, 0])
