"""Adaptive expansion order of the CMR: raise P until the fold and the cycles stop moving.

The invariance equation (18) is solved order by order, so a reduction at order P contains the ones at
P-2 and P-4 exactly (:meth:`plant.cmr.Parameterization.truncated`). The estimated error of a quantity at
order P is its change from P-2, enlarged by the geometric tail (:func:`plant.cmr.truncation_error`):

- a cycle's RMS amplitude: the same root of Eq. (24a) at the three truncations (``PredictedCycle.error_rms``);
- the fold's speed: the fold condition b1(Omega) = b1_f of each truncated amplitude equation, linearized in
  Omega at the fold found at order P.

Time is the process's CPU time (``time.process_time``), so a loaded machine changes how long the answer
takes, not the answer. The order jumps to where the observed contraction of the changes predicts the
tolerance is met (one ``OrderControl.order_step`` when it does not contract), cut to what the time
budget allows (cost ~ P^4),
until every estimate is below its tolerance, the maximum order is reached or no higher order fits in
the time left; the report says which.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from plant.cmr import OrderControl, fold_of_cycles, orders_needed, truncation_error
from plant.model import RotorModel
from plant.rotor_cmr import RPM, CMRStudy, PredictedCycle, RotorReduction, fold_reduction, reduce_rotor

__all__ = ["ConvergedReduction", "adaptive_study", "converged_fold", "converged_reduction", "next_order"]


@dataclass
class ConvergedReduction:
    """A reduction at the order the adaptive rule chose, with its cycles (invalid ones flagged)."""

    reduction: RotorReduction
    cycles: list[PredictedCycle]
    converged: bool  # every plausible cycle's estimated error <= control.amplitude_tol
    error_rms: float  # the largest estimated error of a plausible cycle, c_r (0: no cycle)
    seconds: float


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


def converged_reduction(model: RotorModel, speed_rad_s: float, *, gamma: float, control: OrderControl,
                        x0: np.ndarray | None = None, sigma: complex | None = None,
                        deadline: float | None = None, equilibrium=None, actuator=None) -> ConvergedReduction:
    """The reduction at ``speed_rad_s`` at the lowest order whose plausible cycles are converged.

    Plausible: not excluded by the series radius, the bearing wall or the frequency (a root that is
    an artefact of the truncation is not chased to higher orders). ``equilibrium``: the one at this speed,
    if known (then nothing is re-solved); ``actuator``: the sampled actuator of the cubic force.
    """
    start = time.process_time()
    deadline = start + control.time_budget_s if deadline is None else deadline
    order = control.first_order
    while True:
        t0 = time.process_time()
        red = reduce_rotor(model, speed_rad_s, order=order, gamma=gamma, x0=x0, sigma=sigma,
                           equilibrium=equilibrium, actuator=actuator)
        seconds = time.process_time() - t0
        cycles = red.cycles(include_invalid=True)
        plausible = [c for c in cycles if c.plausible]
        worst = max((c.error_rms or 0.0 for c in plausible), default=0.0)
        ok = worst <= control.amplitude_tol
        needs = [orders_needed(c.error_history or [], control.amplitude_tol) for c in plausible]
        steps = None if None in needs or not needs else max(needs)
        nxt = None if ok else next_order(order, control, steps, seconds, deadline)
        if nxt is None:
            return ConvergedReduction(red, cycles, ok, float(worst), time.process_time() - start)
        order, x0, sigma = nxt, red.equilibrium.x, red.param.lam


def _fold_history_rpm(red: RotorReduction, speed: float, slope: float, omega_w: float) -> list[float]:
    """The fold's speed offset at orders P-4, P-2, P from the truncated amplitude equations at ``speed``."""
    values = []
    for k in (red.order - 4, red.order - 2, red.order):
        fold = fold_of_cycles(red.truncated(k).param.amplitude_coefficients)
        values.append(np.nan if fold is None else (speed + (fold[1] - red.param.lam.real) / slope - omega_w) * RPM)
    return values


def converged_fold(model: RotorModel, omega_w: float, onset: RotorReduction, *, gamma: float,
                   control: OrderControl, deadline: float | None = None, actuator=None) -> dict | None:
    """The fold of cycles at the lowest order whose estimated error is <= ``control.fold_tol_rpm``.

    The dict is :func:`plant.rotor_cmr.locate_fold`'s plus ``order``, ``error_rpm`` and ``converged``.
    """
    start = time.process_time()
    deadline = start + control.time_budget_s if deadline is None else deadline
    order, speed0 = control.first_order, None
    while True:
        t0 = time.process_time()
        found = fold_reduction(model, omega_w, onset, order=order, gamma=gamma, speed0=speed0, actuator=actuator)
        seconds = time.process_time() - t0
        if found is None:
            return None
        fold, red, slope = found
        history = _fold_history_rpm(red, fold["speed_rad_s"], slope, omega_w)
        err = truncation_error(history)
        ok = err <= control.fold_tol_rpm
        steps = orders_needed(history, control.fold_tol_rpm)
        nxt = None if ok else next_order(order, control, steps, seconds, deadline)
        if nxt is None:
            radius = red.series_radius_amplitude()
            inside = radius is None or fold["normal_form_amplitude"] < radius
            return {**fold, "error_rpm": err, "converged": ok, "within_series_radius": inside,
                    "valid": bool(inside and err <= 0.1 * max(abs(fold["speed_offset_rpm"]), 1e-3))}
        order, speed0 = nxt, fold["speed_rad_s"]


def adaptive_study(model: RotorModel, omega_w: float, offsets_rpm: np.ndarray, *, gamma: float,
                   control: OrderControl, actuator=None) -> CMRStudy:
    """:func:`plant.rotor_cmr.cmr_study` with the order adapted: the fold first (half the time budget at
    most), then each speed of the branch on its own, each with an equal share of the time left."""
    start = time.process_time()
    onset = reduce_rotor(model, omega_w, order=control.first_order, gamma=gamma, actuator=actuator)
    fold = converged_fold(model, omega_w, onset, gamma=gamma, control=control,
                          deadline=start + 0.5 * control.time_budget_s, actuator=actuator)
    deadline = start + control.time_budget_s
    branch: list[tuple[float, PredictedCycle]] = []
    reports: list[ConvergedReduction] = []
    x0, sigma = onset.equilibrium.x, onset.param.lam
    offsets = np.asarray(offsets_rpm, dtype=float)
    for i, off in enumerate(offsets):
        share = time.process_time() + (deadline - time.process_time()) / (offsets.size - i)  # fair share
        cr = converged_reduction(model, omega_w + off / RPM, gamma=gamma, control=control, x0=x0, sigma=sigma,
                                 deadline=share, actuator=actuator)
        x0, sigma = cr.reduction.equilibrium.x, cr.reduction.param.lam
        branch.extend((float(off), c) for c in cr.cycles)
        reports.append(cr)
    at_zero = [cr.reduction for off, cr in zip(offsets_rpm, reports, strict=True) if off == 0.0]
    at_onset = max([onset, *at_zero], key=lambda r: r.order)
    orders = [cr.reduction.order for cr in reports]
    cycles_ok = all(cr.converged for cr in reports)
    fold_ok = fold is None or fold["converged"]
    convergence = {
        "adaptive": True,
        "tolerances": {"fold_rpm": control.fold_tol_rpm, "amplitude_rms": control.amplitude_tol,
                       "time_budget_s": control.time_budget_s},
        "fold": None if fold is None else {"order": fold["order"], "error_rpm": fold["error_rpm"],
                                           "converged": fold["converged"]},
        "cycles": {"orders": orders, "max_error_rms": max((cr.error_rms for cr in reports), default=0.0),
                   "converged": cycles_ok},
        "converged": bool(cycles_ok and fold_ok),
        "elapsed_s": time.process_time() - start,
    }
    order = fold["order"] if fold is not None else max(orders, default=at_onset.order)
    return CMRStudy(order, gamma, omega_w, at_onset, branch, fold, convergence)
