"""The fold of cycles (saddle-node of the limit cycles, the 18.75 mm case of Fig. 3): where Eq. (24a) turns.

The fold at a fixed order (:func:`locate_fold`): the turning point g'(s) = 0 of the amplitude equation
(24a) at one speed gives the b1 there, and the speed is moved until b1 = Re(lambda_1) (Eqs. 23-24)
matches it. :func:`converged_fold` raises the order (:func:`plant.cmr_convergence.adapt_order`) until
the fold's speed, estimated from the truncations at P-4, P-2, P, stops moving.

Layer 6 (studies): may import layers 0-6 (everything below, and other studies).
"""

from __future__ import annotations

import time

import numpy as np

from plant.cmr import OrderControl, fold_of_cycles, truncation_error
from plant.cmr_convergence import ErrorEstimate, adapt_order
from plant.linear import growth_rate
from plant.model import RotorModel
from plant.rotor_cmr import RPM, RotorReduction, reduce_rotor
from plant.sampled_control import SampledActuator


def locate_fold(model: RotorModel, omega_w: float, onset: RotorReduction, *, order: int, gamma: float,
                iterations: int = 4, speed0: float | None = None,
                actuator: SampledActuator | None = None) -> dict | None:
    """Fold of cycles: where the amplitude equation turns (g'(s) = 0), refined at the fold's own speed.

    ``speed0``: a first guess of the fold's speed (e.g. the fold at a lower order); the iteration then
    starts with a reduction there instead of at ``onset``.
    """
    found = fold_reduction(model, omega_w, onset, order=order, gamma=gamma, iterations=iterations,
                           speed0=speed0, actuator=actuator)
    return None if found is None else found[0]


def fold_reduction(model: RotorModel, omega_w: float, onset: RotorReduction, *, order: int, gamma: float,
                   iterations: int = 4, speed0: float | None = None, tol_rad_s: float = 1e-8,
                   actuator: SampledActuator | None = None) -> tuple[dict, RotorReduction, float] | None:
    """:func:`locate_fold` plus the reduction at the fold's speed and d Re(lambda_1)/d Omega there."""
    red = onset
    if speed0 is not None:
        red = reduce_rotor(model, speed0, order=order, gamma=gamma, x0=onset.equilibrium.x, sigma=onset.param.lam,
                           actuator=actuator)
    fold = fold_of_cycles(red.param.amplitude_coefficients)
    if fold is None:
        return None
    speed = red.speed_rad_s
    slope = _b1_slope(model, speed, gamma, red)
    for _ in range(iterations):
        s_f, b1_f = fold
        # the speed at which b1 = Re(lambda_1) reaches b1_f (b1 is monotone near omega_w)
        speed_new = speed + (b1_f - red.param.lam.real) / slope
        if not np.isfinite(speed_new) or speed_new <= 0 or abs(speed_new - omega_w) > 0.5 * omega_w:
            return None
        step, speed = abs(speed_new - speed), speed_new
        red = reduce_rotor(model, speed, order=order, gamma=gamma, x0=red.equilibrium.x, sigma=red.param.lam,
                           actuator=actuator)
        fold = fold_of_cycles(red.param.amplitude_coefficients)
        if fold is None:
            return None
        if step < tol_rad_s:
            break
        slope = _b1_slope(model, speed, gamma, red)
    s_f, _ = fold
    cyc = red.cycle(np.sqrt(s_f), stable=False)
    return {
        "speed_offset_rpm": (speed - omega_w) * RPM,
        "speed_rad_s": speed,
        "amplitude_rms_bearing1": cyc.amplitude_rms(0),
        "eccentricity_max_bearing1": cyc.eccentricity_max(0),
        "normal_form_amplitude": float(np.sqrt(s_f)),
        "order": red.order,
    }, red, slope


def _b1_slope(model: RotorModel, speed: float, gamma: float, red: RotorReduction) -> float:
    """d Re(lambda_1) / d Omega at ``speed`` by central differences (the fold's speed update)."""
    h = 1e-4 * speed
    hi, _, _ = growth_rate(model, speed + h, red.equilibrium.x, gamma)
    lo, _, _ = growth_rate(model, speed - h, red.equilibrium.x, gamma)
    return (hi - lo) / (2 * h)


def _fold_history_rpm(red: RotorReduction, speed: float, slope: float, omega_w: float) -> list[float]:
    """The fold's speed offset at orders P-4, P-2, P from the truncated amplitude equations at ``speed``."""
    values = []
    for k in (red.order - 4, red.order - 2, red.order):
        fold = fold_of_cycles(red.truncated(k).param.amplitude_coefficients)
        values.append(np.nan if fold is None else (speed + (fold[1] - red.param.lam.real) / slope - omega_w) * RPM)
    return values


def converged_fold(model: RotorModel, omega_w: float, onset: RotorReduction, *, gamma: float,
                   control: OrderControl, deadline: float | None = None,
                   actuator: SampledActuator | None = None) -> dict | None:
    """The fold of cycles at the lowest order whose estimated error is <= ``control.fold_tol_rpm``.

    Each order starts from the fold's speed at the order before; ``deadline``: CPU time (None:
    ``control.time_budget_s`` from now). The dict is :func:`locate_fold`'s plus ``error_rpm``,
    ``converged``, ``within_series_radius`` and ``valid``; None: no fold at some order.
    """
    deadline = time.process_time() + control.time_budget_s if deadline is None else deadline

    def compute(order: int, previous: tuple | None) -> tuple[dict, RotorReduction, float] | None:
        speed0 = None if previous is None else previous[0]["speed_rad_s"]
        return fold_reduction(model, omega_w, onset, order=order, gamma=gamma, speed0=speed0, actuator=actuator)

    def estimate(found: tuple[dict, RotorReduction, float]) -> ErrorEstimate:
        fold, red, slope = found
        history = _fold_history_rpm(red, fold["speed_rad_s"], slope, omega_w)
        return ErrorEstimate(truncation_error(history), [history])

    run = adapt_order(compute, estimate, control, control.fold_tol_rpm, deadline=deadline)
    if run is None:
        return None
    fold, red, _ = run.result
    err = run.estimate.error
    radius = red.series_radius_amplitude()
    inside = radius is None or fold["normal_form_amplitude"] < radius
    return {**fold, "error_rpm": err, "converged": run.converged, "within_series_radius": inside,
            "valid": bool(inside and err <= 0.1 * max(abs(fold["speed_offset_rpm"]), 1e-3))}
