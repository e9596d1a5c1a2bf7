"""The reference limit cycle for a run's speed, gamma and sampled actuator (the co-simulation's yardstick).

The run's controller samples u_yf at f_s and applies sat(gamma u_yf^3, F_max) through a zero-order hold N
samples late, so by default the reference is the reduction with that hold and delay in the cubic force
(plant.sampled_control; Eqs. 10, 23a): the continuous reduction ignores the lag and misses the 1 kHz default job
by 23 %. The order is chosen so that the reference cycle is converged (plant.cmr_convergence,
:data:`REFERENCE_CONTROL`): near the fold the delayed series converges slowly (P >= 15 for 1 %).

Where the series is out of its depth -- no valid cycle at this speed (none found, or only roots outside its
radius), not converged, or a cycle whose peak force exceeds the actuator's limit (the series has no saturation)
-- the reference is the full model's own periodic orbit, by collocation (plant.exact_cycle): the ODE for a
continuous actuator, the delay-differential equation with the hold and N-sample delay as a delay of
(N + 1/2) samples for a sampled one, saturation included. It says which cycles exist at the run's speed and,
when it followed the branch born at the Hopf point to the wall, that no other exists on it: the evidence a whip
verdict needs (plant.transient.label_outcome). Where neither holds the reference says that none is available.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from plant.actuated_rotor import ActuatorLaw
from plant.cmr import OrderControl
from plant.cmr_convergence import ErrorEstimate, adapt_order, cycles_estimate
from plant.exact_cycle import CycleSearch, ExactCycle, search_cycles
from plant.operating_point import OperatingPoint
from plant.rotor_cmr import PredictedCycle, RotorReduction
from plant.sampled_control import SampledActuator

#: the reference's adaptive order: the chosen cycle's RMS to 1e-4 c_r (0.25 % of the default job's
#: cycle), orders 11, 15, ... up to max_order. The run starts on this cycle, so the order must not
#: depend on the machine's speed: no time budget applies here (``time_budget_s`` is not used), the
#: cost is bounded by max_order (P = 31: about 2.5 s of CPU on a quiet machine).
REFERENCE_CONTROL = OrderControl(amplitude_tol=1e-4, first_order=11, order_step=4, max_order=31, time_budget_s=20.0)

SOURCES = ("series", "collocation", "none")


class ReferenceCycle(Protocol):
    """What a run reads of its reference cycle (plant.rotor_cmr.PredictedCycle and plant.exact_cycle.ExactCycle)."""

    speed_rad_s: float
    gamma: float
    stable: bool
    frequency_hz: float
    error_rms: float | None

    @property
    def relative(self) -> np.ndarray: ...

    @property
    def foundation(self) -> np.ndarray: ...

    def amplitude_rms(self, bearing: int = 0) -> float: ...

    def eccentricity_max(self, bearing: int = 0) -> float: ...

    def peak_control_force_n(self) -> float: ...

    def to_dict(self) -> dict: ...


@dataclass(frozen=True)
class Reference:
    cycle: ReferenceCycle | None  # None: no cycle at this speed (see source and search)
    all_cycles: list
    order: int
    actuator: SampledActuator | None = None  # the hold and delay in the reference (None: continuous force)
    gamma: float = 0.0
    converged: bool | None = None  # the series' cycle: None when it has none (or a fixed order, not checked)
    error_rms: float | None = None  # the chosen cycle's estimated error, c_r
    seconds: float = 0.0  # CPU time of the reduction(s) and of the collocation
    reduction: RotorReduction | None = None
    source: str = "series"  # series (the CMR), collocation (the full model's orbit) or none (no exact reference)
    fallback_reason: str | None = None  # why the series was not used (None: it was)
    search: CycleSearch | None = None  # the collocation's search, when it ran
    force_limit_n: tuple[float, ...] | None = None

    @property
    def complete(self) -> bool:
        """The cycles known here are every cycle on the branch born at the Hopf point below the wall."""
        return self.search is not None and self.search.complete

    @property
    def model_description(self) -> str:
        """What the reference includes, in words (summary, log metadata)."""
        a = self.actuator
        if np.all(np.asarray(self.gamma) == 0.0):
            return "no control force (gamma = 0)"
        limit = "" if self.source != "collocation" or self.force_limit_n is None else \
            f", limited to {min(self.force_limit_n):g} N"
        if a is None:
            return f"continuous cubic force (no hold, no delay){limit}"
        how = "in the cubic force" if self.source == "series" else \
            f"as a delay of {a.delay_samples + 0.5:g} samples (a delay-differential equation)"
        return (f"ZOH + {a.delay_samples}-sample delay at {a.sample_rate_hz:g} Hz "
                f"(lag {a.lag_s * 1e3:.3g} ms) {how}{limit}")

    @property
    def method(self) -> str:
        """How the reference was computed, in words."""
        if self.source == "series":
            return f"the series (CMR), P = {self.order}"
        if self.source == "none":
            return "no exact reference available"
        cyc = self.cycle
        if cyc is not None and isinstance(cyc, ExactCycle):
            return f"collocation of the full model ({cyc.how}, NTST {cyc.ntst})"
        return "collocation of the full model"

    @property
    def statement(self) -> str:
        """What the reference says about the cycles at this speed, in words."""
        s = self.search
        if self.source == "series":
            return "the series' cycle" if self.cycle is not None else "the series finds no cycle"
        if self.source == "none":
            return f"unknown: {self.fallback_reason}" + ("" if s is None or not s.failures else
                                                         f" ({'; '.join(s.failures)})")
        assert s is not None
        stable = [c for c in s.cycles if c.stable]
        if stable:
            return f"a stable cycle at this speed ({s.message})"
        head = "no stable cycle at this speed"
        if s.complete:
            return f"{head} below eps {s.wall:g} on the branch born at the Hopf point ({s.message})"
        return f"{head} found ({s.message}); beyond it nothing is known"

    def to_dict(self) -> dict:
        return {
            "order": self.order,
            "model": self.model_description,
            "source": self.source,
            "method": self.method,
            "statement": self.statement,
            "fallback_reason": self.fallback_reason,
            "delay_in_reference": self.actuator is not None and bool(np.any(np.asarray(self.gamma) != 0.0)),
            "actuator": None if self.actuator is None else self.actuator.to_dict(),
            "converged": self.converged,
            "error_rms_estimate": self.error_rms,
            "seconds": self.seconds,
            "cycle": None if self.cycle is None else self.cycle.to_dict(),
            "cycles": [c.to_dict() for c in self.all_cycles],
            "search": None if self.search is None else self.search.to_dict(),
        }

    def metadata(self) -> dict[str, str]:
        """The log's "reference" metadata record: the chosen cycle and how it was computed."""
        out = {k: str(v) for k, v in (self.cycle.to_dict() if self.cycle else {"cycle": "none"}).items()}
        out.update(reference_model=self.model_description, reference_order=str(self.order),
                   delay_in_reference=str(self.actuator is not None and self.gamma != 0.0),
                   reference_converged=str(self.converged),
                   reference_sample_rate_hz="" if self.actuator is None else repr(self.actuator.sample_rate_hz),
                   reference_delay_samples="" if self.actuator is None else str(self.actuator.delay_samples),
                   reference_source=self.source, reference_method=self.method,
                   reference_statement=self.statement, reference_complete=str(self.complete),
                   reference_cycles=" ".join(f"{a!r}:{int(s)}" for a, s in self._known()))
        return out

    def _known(self) -> list[tuple[float, bool]]:
        """(RMS amplitude of bearing 1, stable) of every cycle the reference knows at this speed."""
        if self.search is not None:
            return [(c.amplitude_rms(0), c.stable) for c in self.search.cycles]
        return [(c.amplitude_rms(0), bool(c.stable)) for c in self.all_cycles]

    def summary_dict(self) -> dict | None:
        """What the outcome test needs of the reference: the chosen cycle's amplitude, frequency and stability,
        every known cycle and whether they are all (None: the reference says nothing)."""
        c = self.cycle
        if c is None and not self.complete:
            return None
        out = {"amplitude_rms_bearing1": None, "frequency_hz": None, "stable": None,
               "cycles": [{"amplitude_rms_bearing1": a, "stable": s} for a, s in self._known()],
               "complete": self.complete}
        if c is not None:
            out.update(amplitude_rms_bearing1=c.amplitude_rms(0), frequency_hz=c.frequency_hz, stable=c.stable)
        return out

    def start_state(self, amplitude: float, equilibrium_state: np.ndarray | None = None) -> np.ndarray:
        """The state on this reference's cycle family whose bearing-1 RMS is ``amplitude`` (fraction of c_r).

        A collocated cycle gives its own state at phase 0 at its own amplitude, and that state's deviation from
        ``equilibrium_state`` scaled for another amplitude."""
        if isinstance(self.cycle, ExactCycle):
            w = self.cycle.state_at(0)
            if equilibrium_state is None or amplitude == self.cycle.amplitude_rms(0):
                return w
            return equilibrium_state + (w - equilibrium_state) * (amplitude / self.cycle.amplitude_rms(0))
        from scipy.optimize import brentq

        red = self.reduction
        if red is None:
            raise ValueError("this reference keeps no reduction to start from")
        a = brentq(lambda s: red.cycle(s).amplitude_rms(0) - amplitude, 1e-9, max(3 * amplitude, 1e-6), xtol=1e-12)
        return red.equilibrium.state + red.param.evaluate(np.array([a + 0j]))[:, 0]


def _choose(cycles: list) -> PredictedCycle | None:
    """The stable predicted cycle if there is one (what a run should settle on), else the smallest one."""
    stable = [c for c in cycles if c.stable]
    return min(stable, key=lambda c: c.a) if stable else (min(cycles, key=lambda c: c.a) if cycles else None)


def out_of_depth(red: RotorReduction, chosen: PredictedCycle | None, converged: bool | None,
                 force_limit_n: tuple[float, ...] | None) -> str | None:
    """Why the series cannot be the reference at this speed (None: it can): no valid cycle, not converged, or a
    cycle whose peak force exceeds the actuator's limit."""
    if chosen is None:
        flagged = [c for c in red.cycles(include_invalid=True) if not c.valid]
        if flagged:
            return "the series' cycle here is not valid: " + "; ".join(flagged[0].invalid_reasons)
        return "the series has no cycle at this speed (which is not the same as no cycle)"
    if converged is False:
        return f"the series is not converged at P = {red.order} (estimated error {chosen.error_rms:.2g} c_r)"
    if force_limit_n is not None and chosen.peak_control_force_n() > min(force_limit_n):
        return (f"the series' cycle needs a peak force of {chosen.peak_control_force_n():.3g} N, above the "
                f"actuator's limit {min(force_limit_n):g} N (the series has no saturation)")
    return None


def reference_cycle(op: OperatingPoint, gamma: float, *, order: int | None = 11,
                    actuator: SampledActuator | None = None, control: OrderControl | None = None,
                    force_limit_n: float | tuple[float, ...] | None = None, exact: bool = True) -> Reference:
    """The reference at ``op`` for ``gamma`` through ``actuator`` (None: a continuous force), limited to
    ``force_limit_n`` (None: unlimited; one value or one per actuator).

    ``order=None``: the adaptive order (``control``, default :data:`REFERENCE_CONTROL`) until the chosen
    cycle is converged; the reductions use ``op``'s equilibrium (nothing is re-solved) and are memoized
    on ``op``. Where the series is out of its depth (:func:`out_of_depth`) and ``exact``, the full model's
    orbit by collocation (module docstring).
    """
    gamma = float(gamma) if np.ndim(gamma) == 0 else tuple(float(g) for g in np.ravel(gamma))  # or one per actuator
    act = actuator if np.any(np.asarray(gamma) != 0.0) else None  # no force: the hold and delay act on nothing
    limits = None if force_limit_n is None else tuple(float(f) for f in np.broadcast_to(
        np.asarray(force_limit_n, dtype=float), (max(op.model.n_actuators, 1),)))
    t0 = time.process_time()
    if order is None:
        red, converged = _converged(op, gamma, act, control or REFERENCE_CONTROL)
    else:
        red, converged = op.reduction(gamma, order, act), None
    cycles = red.cycles()
    chosen = _choose(cycles)
    if chosen is None:
        converged = None  # nothing was converged: the series has no cycle to vouch for
    why = out_of_depth(red, chosen, converged, limits if np.any(np.asarray(gamma) != 0.0) else None)
    if why is None or not exact:
        err = None if chosen is None else chosen.error_rms
        return Reference(chosen, cycles, red.order, actuator, gamma, converged, err, time.process_time() - t0, red,
                         force_limit_n=limits)
    search, failure = _exact(op, red, gamma, act, limits)
    seconds = time.process_time() - t0
    if search is None:
        return Reference(None, cycles, red.order, actuator, gamma, converged, None, seconds, red, "none",
                         f"{why}; the collocation failed: {failure}", None, limits)
    cyc = search.chosen
    return Reference(cyc, cycles, red.order, actuator, gamma, converged, None if cyc is None else cyc.error_rms,
                     seconds, red, "collocation", why, search, limits)


def _exact(op: OperatingPoint, red: RotorReduction, gamma, act: SampledActuator | None,
           limits: tuple[float, ...] | None) -> tuple[CycleSearch | None, str]:
    """The collocation's search at ``op`` (plant.exact_cycle.search_cycles), or (None, why it could not run)."""
    from plant.linear import instability_speed

    model = op.model
    omega_w = op.omega_w_rad_s if op.omega_w_rad_s is not None else instability_speed(model).speed_rad_s
    active = bool(np.any(np.asarray(gamma) != 0.0))
    law = ActuatorLaw.of(model, gamma, limits if active else None, act.lag_s if act is not None else 0.0)
    seeds = [(red, c) for c in red.cycles(include_invalid=True)]
    try:
        return search_cycles(model, omega_w, op.speed_rad_s, law, seeds=seeds, sampled=act,
                             r_e=op.relative_offset_m), ""
    except (RuntimeError, ValueError, np.linalg.LinAlgError) as exc:
        return None, str(exc)


def _converged(op: OperatingPoint, gamma: float, actuator: SampledActuator | None,
               control: OrderControl) -> tuple[RotorReduction, bool]:
    """The lowest order (from control.first_order) at which the cycle the run is measured against has an
    estimated error <= control.amplitude_tol (plant.cmr_convergence.adapt_order, applied to that one
    cycle: other roots of the amplitude equation do not hold the reference back; no cycle: nothing to raise
    the order for, and :func:`reference_cycle` reports it as not converged)."""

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


def evidence_from_metadata(meta: dict[str, str]) -> dict | None:
    """The outcome test's reference (as :meth:`Reference.summary_dict`) from a log's "reference" metadata record
    (None for a log that records no more than the chosen cycle: replay then reads its /reference message)."""
    if "reference_complete" not in meta:
        return None
    cycles = []
    for item in meta.get("reference_cycles", "").split():
        a, s = item.rsplit(":", 1)
        cycles.append({"amplitude_rms_bearing1": float(a), "stable": s == "1"})
    complete = meta["reference_complete"] == "True"
    if "amplitude_rms_bearing1" not in meta:
        if not complete:
            return None
        return {"amplitude_rms_bearing1": None, "frequency_hz": None, "stable": None, "cycles": cycles,
                "complete": True}
    return {"amplitude_rms_bearing1": float(meta["amplitude_rms_bearing1"]),
            "frequency_hz": float(meta["frequency_hz"]), "stable": meta["stable"] == "True", "cycles": cycles,
            "complete": complete}
