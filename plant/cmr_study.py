"""The CMR study around omega_w (Fig. 3): normal form at onset, predicted branch over speed, fold of cycles.

At a fixed order every speed is reduced at that order; by default (``order=None``) the order is adapted
(:func:`adaptive_study`): the fold by :func:`plant.fold.converged_fold`, each speed's cycles by
:func:`plant.cmr_convergence.converged_reduction`, within one CPU-time budget.

Layer 6 (studies): may import layers 0-6 (everything below, and other studies).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from plant.cmr import OrderControl
from plant.cmr_convergence import ConvergedReduction, converged_reduction
from plant.fold import converged_fold, locate_fold
from plant.linear import instability_speed
from plant.model import RotorModel
from plant.rotor_cmr import RPM, PredictedCycle, RotorReduction, reduce_rotor
from plant.sampled_control import SampledActuator


@dataclass
class CMRStudy:
    """The CMR around omega_w: the reduction there, the predicted branch and the fold."""

    order: int
    gamma: float
    instability_speed_rad_s: float
    at_onset: RotorReduction
    branch: list[tuple[float, PredictedCycle]]  # (speed offset rpm, cycle), invalid cycles flagged
    fold: dict | None
    convergence: dict | None = None  # the adaptive order's report (None: fixed order)

    def to_dict(self) -> dict:
        red = self.at_onset
        return {
            "order": self.order,
            "gamma": self.gamma,
            "instability_speed_rad_s": self.instability_speed_rad_s,
            "instability_speed_rpm": self.instability_speed_rad_s * RPM,
            "normal_form": red.normal_form(),
            "resonant_coefficients": red.higher_coefficients(),
            "classification": red.classification(),
            "series_radius_amplitude": red.series_radius_amplitude(),
            "fold": self.fold,
            "branch": [{"speed_offset_rpm": off, **c.to_dict()} for off, c in self.branch],
            "convergence": self.convergence,
            "warnings": red.param.warnings,
        }


def predicted_branch(model: RotorModel, omega_w: float, offsets_rpm: np.ndarray, *, order: int, gamma: float,
                     x0: np.ndarray | None = None,
                     actuator: SampledActuator | None = None) -> list[tuple[float, PredictedCycle]]:
    """Predicted cycles at each speed offset, recomputing the reduction at every speed (invalid ones flagged)."""
    out = []
    sigma = None
    for off in offsets_rpm:
        red = reduce_rotor(model, omega_w + off / RPM, order=order, gamma=gamma, x0=x0, sigma=sigma,
                           actuator=actuator)
        x0, sigma = red.equilibrium.x, red.param.lam
        out.extend((float(off), c) for c in red.cycles(include_invalid=True))
    return out


def cmr_study(model: RotorModel, *, order: int | None = None, gamma: float | None = None,
              offsets_rpm: np.ndarray | None = None, omega_w: float | None = None,
              control: OrderControl | None = None, actuator: SampledActuator | None = None) -> CMRStudy:
    """The CMR at omega_w, the predicted branch over ``offsets_rpm`` and the fold of cycles.

    ``order=None`` (default) adapts the order to the fold and to every cycle until they stop moving
    (:func:`adaptive_study`, tolerances and time budget in ``control``); an integer fixes it.
    ``actuator``: the cubic force through a sampled, delayed actuator (plant.sampled_control).
    """
    gamma = model.gamma if gamma is None else float(gamma)
    if omega_w is None:
        omega_w = instability_speed(model).speed_rad_s
    if offsets_rpm is None:
        offsets_rpm = np.arange(-20.0, 20.5, 1.0)
    offsets_rpm = np.asarray(offsets_rpm, dtype=float)
    if order is None:
        return adaptive_study(model, omega_w, offsets_rpm, gamma=gamma, control=control or OrderControl(),
                              actuator=actuator)
    onset = reduce_rotor(model, omega_w, order=order, gamma=gamma, actuator=actuator)
    branch = predicted_branch(model, omega_w, offsets_rpm, order=order, gamma=gamma, x0=onset.equilibrium.x,
                              actuator=actuator)
    fold = locate_fold(model, omega_w, onset, order=order, gamma=gamma, actuator=actuator)
    return CMRStudy(order, gamma, omega_w, onset, branch, fold)


def adaptive_study(model: RotorModel, omega_w: float, offsets_rpm: np.ndarray, *, gamma: float,
                   control: OrderControl, actuator: SampledActuator | None = None) -> CMRStudy:
    """:func:`cmr_study` with the order adapted: the fold first (half the time budget at most), then each
    speed of the branch on its own, each with an equal share of the time left."""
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
