"""The adaptive expansion order of the CMR: raise P until the tracked quantities stop moving.

The invariance equation (18) is solved order by order, so a reduction at order P contains the ones at
P-2 and P-4 exactly (:meth:`plant.cmr.Parameterization.truncated`). The estimated error of a quantity at
order P is its change from P-2, enlarged by the geometric tail (:func:`plant.cmr.truncation_error`):

- a cycle's RMS amplitude: the same root of Eq. (24a) at the three truncations (``PredictedCycle.error_rms``);
- the fold's speed: the fold condition b1(Omega) = b1_f of each truncated amplitude equation, linearized in
  Omega at the fold found at order P (:func:`plant.fold.converged_fold`).

:func:`adapt_order` is the one loop every adaptive caller uses (the rotor's cycles at one speed here,
the fold and the study in :mod:`plant.fold` and :mod:`plant.cmr_study`, the run's reference cycle in
cosim.run.reference). The order jumps to where the observed contraction of the changes predicts the
tolerance is met (one ``OrderControl.order_step`` when it does not contract), cut to what the time
budget allows (cost ~ P^4), until the estimate is below its tolerance, the maximum order is reached
or no higher order fits in the time left; the result says which. Time is the process's CPU time
(``time.process_time``), so a loaded machine changes how long the answer takes, not the answer; a
deadline of ``math.inf`` (the run's reference) makes the orders independent of the machine.

Layer 5 (adaptive order): may import layers 0-4 (jets, reduction core, actuator, model, rotor reduction).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

from plant.cmr import OrderControl, orders_needed
from plant.model import RotorModel
from plant.rotor_cmr import PredictedCycle, RotorReduction, reduce_rotor
from plant.sampled_control import SampledActuator

__all__ = ["AdaptedOrder", "ConvergedReduction", "ErrorEstimate", "adapt_order", "converged_reduction",
           "cycles_estimate", "next_order"]

R = TypeVar("R")

COST_EXPONENT = 4.0  # a reduction's time: ~P^2 at low orders (0.56 s at P = 11, 2.2 s at 21), steeper above


def next_order(order: int, control: OrderControl, steps: int | None, last_seconds: float,
               deadline: float) -> int | None:
    """The order to try next: ``steps`` steps of 2 ahead (the predicted need; None: one order_step), cut to
    what the time left allows; None when no higher order fits."""
    if order >= control.max_order:
        return None
    ahead = control.order_step if steps is None else max(2, 2 * steps)
    nxt = min(order + ahead, control.max_order)
    left = deadline - time.process_time()
    if left <= 0:
        return None
    affordable = order * (left / max(last_seconds, 1e-3)) ** (1.0 / COST_EXPONENT)
    if affordable < nxt:
        nxt = int(affordable) - (int(affordable) + 1) % 2  # the largest odd order that fits
    return nxt if nxt > order else None


@dataclass(frozen=True)
class ErrorEstimate:
    """What one order's result is judged by: its estimated truncation error and the values (at orders
    P-4, P-2, P) of each tracked quantity, from which the order still needed is predicted."""

    error: float | None  # None: not estimated (never converged)
    histories: Sequence[Sequence[float]] = ()


@dataclass(frozen=True)
class AdaptedOrder(Generic[R]):
    """The result at the order the adaptive rule stopped at."""

    result: R
    order: int
    converged: bool  # the estimated error <= the tolerance
    estimate: ErrorEstimate
    seconds: float  # CPU time of the whole search


def adapt_order(compute: Callable[[int, R | None], R | None], estimate: Callable[[R], ErrorEstimate],
                control: OrderControl, tol: float, *, deadline: float = math.inf) -> AdaptedOrder[R] | None:
    """Raise the order from ``control.first_order`` until ``estimate(compute(order, previous))`` is
    within ``tol``, or :func:`next_order` finds no higher order (``control.max_order``, ``deadline``).

    ``compute(order, previous)``: the result at ``order`` (``previous``: the one at the order before, or
    None; e.g. to start from its equilibrium); None stops the search with None (nothing at this order).
    The time :func:`next_order` extrapolates from is ``compute``'s; ``deadline``: in
    ``time.process_time`` seconds (``math.inf``: no time budget, the same orders on any machine).
    """
    start = time.process_time()
    order, previous = control.first_order, None
    while True:
        t0 = time.process_time()
        result = compute(order, previous)
        seconds = time.process_time() - t0
        if result is None:
            return None
        est = estimate(result)
        ok = est.error is not None and est.error <= tol
        needs = [orders_needed(list(h), tol) for h in est.histories]
        steps = None if None in needs or not needs else max(needs)
        nxt = None if ok else next_order(order, control, steps, seconds, deadline)
        if nxt is None:
            return AdaptedOrder(result, order, ok, est, time.process_time() - start)
        order, previous = nxt, result


def cycles_estimate(cycles: Sequence[PredictedCycle]) -> ErrorEstimate:
    """The estimate over the cycles to converge: the largest estimated RMS error (0 without a cycle; a cycle
    without an estimate is not converged) and each cycle's RMS at orders P-4, P-2, P."""
    errors = [math.inf if c.error_rms is None else c.error_rms for c in cycles]
    return ErrorEstimate(max(errors, default=0.0), [c.error_history or [] for c in cycles])


@dataclass
class ConvergedReduction:
    """A reduction at the order the adaptive rule chose, with its cycles (invalid ones flagged)."""

    reduction: RotorReduction
    cycles: list[PredictedCycle]
    converged: bool  # every plausible cycle's estimated error <= control.amplitude_tol
    error_rms: float  # the largest estimated error of a plausible cycle, c_r (0: no cycle)
    seconds: float


def converged_reduction(model: RotorModel, speed_rad_s: float, *, gamma: float, control: OrderControl,
                        x0: np.ndarray | None = None, sigma: complex | None = None,
                        deadline: float | None = None, equilibrium=None,
                        actuator: SampledActuator | None = None) -> ConvergedReduction:
    """The reduction at ``speed_rad_s`` at the lowest order whose plausible cycles are converged.

    Plausible: not excluded by the series radius, the bearing wall or the frequency (a root that is
    an artefact of the truncation is not chased to higher orders). Each order starts from the previous
    one's equilibrium and eigenvalue. ``deadline``: CPU time (None: ``control.time_budget_s`` from now);
    ``equilibrium``: the one at this speed, if known (then nothing is re-solved); ``actuator``: the
    sampled actuator of the cubic force.
    """
    deadline = time.process_time() + control.time_budget_s if deadline is None else deadline

    def compute(order: int, previous: RotorReduction | None) -> RotorReduction:
        x, s = (x0, sigma) if previous is None else (previous.equilibrium.x, previous.param.lam)
        return reduce_rotor(model, speed_rad_s, order=order, gamma=gamma, x0=x, sigma=s,
                            equilibrium=equilibrium, actuator=actuator)

    def plausible(red: RotorReduction) -> list[PredictedCycle]:
        return [c for c in red.cycles(include_invalid=True) if c.plausible]

    run = adapt_order(compute, lambda red: cycles_estimate(plausible(red)), control, control.amplitude_tol,
                      deadline=deadline)
    return ConvergedReduction(run.result, run.result.cycles(include_invalid=True), run.converged,
                              float(run.estimate.error), run.seconds)
