"""Continuation of the rotor's limit cycles in speed, seeded from the CMR-predicted cycle (validation).

The continuation works in scaled coordinates, so that every unknown is O(1):
y = (w - w_ref) / s, with s = c_r for displacements and c_r * omega_w for velocities, and the
parameter p = speed offset from omega_w in rpm. Orthogonal collocation, pseudo-arclength and Floquet
multipliers come from :mod:`plant.continuation`. The definitions of amplitude and eccentricity are
those of the CMR (bearing 1, relative to the equilibrium at the cycle's own speed).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plant.continuation import CycleSeed, PeriodicOptions, continue_periodic_orbits
from plant.equilibrium import solve_equilibrium
from plant.linear import instability_speed
from plant.model import RotorModel
from plant.rotor_cmr import RPM, reduce_rotor


@dataclass
class ScaledRotor:
    model: RotorModel
    omega_w: float
    w_ref: np.ndarray
    scale: np.ndarray
    gamma: float

    def speed(self, p: float) -> float:
        return self.omega_w + p / RPM

    def f(self, y: np.ndarray, p: float) -> np.ndarray:
        return self.model.rhs(self.w_ref + self.scale * y, self.speed(p), self.gamma) / self.scale

    def f_batch(self, Y: np.ndarray, p: float) -> np.ndarray:
        W = self.w_ref[:, None] + self.scale[:, None] * Y
        return self.model.rhs(W, self.speed(p), self.gamma) / self.scale[:, None]

    def jac(self, y: np.ndarray, p: float) -> np.ndarray:
        J = self.model.jacobian(self.w_ref + self.scale * y, self.speed(p), self.gamma)
        return J * (self.scale[None, :] / self.scale[:, None])

    def jac_batch(self, Y: np.ndarray, p: float) -> np.ndarray:
        W = self.w_ref[:, None] + self.scale[:, None] * Y
        J = self.model.jacobian_batch(W, self.speed(p), self.gamma)
        return J * (self.scale[None, None, :] / self.scale[None, :, None])

    def unscale(self, Y: np.ndarray) -> np.ndarray:
        return self.w_ref[:, None] + self.scale[:, None] * Y


def scaled_rotor(model: RotorModel, omega_w: float, gamma: float) -> ScaledRotor:
    eq = solve_equilibrium(model, omega_w)
    n = model.n_dof
    c = model.bearing.clearance
    scale = np.concatenate([np.full(n, c), np.full(n, c * omega_w)])
    return ScaledRotor(model, omega_w, eq.state, scale, gamma)


@dataclass
class ContinuedBranch:
    """The continued branch in the CMR's terms, plus the special points found along it."""

    points: list[dict]
    special_points: list[dict]
    status: str
    raw: object  # the PeriodicBranch

    def to_dict(self) -> dict:
        return {"branch": self.points, "special_points": self.special_points, "status": self.status}


def continue_rotor_cycles(model: RotorModel, *, gamma: float | None = None, omega_w: float | None = None,
                          seed_offset_rpm: float | None = None, p_range_rpm: tuple[float, float] = (-20.0, 20.0),
                          max_steps: int = 100, wall: float = 0.9, ntst: int = 80, order: int = 11,
                          direction: int | None = None, step: float = 0.1) -> ContinuedBranch:
    """Continue the limit cycles born at omega_w, from the CMR cycle at ``seed_offset_rpm``.

    The seed defaults to +/-1 rpm on the side where the CMR predicts cycles. ``direction`` (default:
    the sign of the seed offset) is the way the speed moves first, away from the Hopf point. The
    branch stops at ``max_steps``, at the ends of ``p_range_rpm``, or when a journal's eccentricity
    reaches ``wall``.
    """
    gamma = model.gamma if gamma is None else float(gamma)
    if omega_w is None:
        omega_w = instability_speed(model).speed_rad_s
    if seed_offset_rpm is None:
        onset = reduce_rotor(model, omega_w, order=5, gamma=gamma)
        side = 1.0 if onset.classification() == "supercritical" else -1.0
        candidates = [side * x for x in (1.0, 0.5, 0.25, 0.1)]  # a fold close to omega_w needs a close seed
    else:
        candidates = [seed_offset_rpm]
    for seed_offset_rpm in candidates:
        red = reduce_rotor(model, omega_w + seed_offset_rpm / RPM, order=order, gamma=gamma)
        cycles = sorted(red.cycles(), key=lambda c: c.a)
        if cycles:
            break
    else:
        raise ValueError(f"the CMR predicts no cycle at {candidates} rpm to seed the continuation from")
    cyc = cycles[0]
    sr = scaled_rotor(model, omega_w, gamma)
    theta = cyc.theta
    period = 1.0 / cyc.frequency_hz
    states = red.equilibrium.state[:, None] + red.param.evaluate(cyc.a * np.exp(1j * theta))
    Y = (states - sr.w_ref[:, None]) / sr.scale[:, None]
    seed = CycleSeed(t=theta / (2 * np.pi) * period, x=Y, period=period, p=seed_offset_rpm)
    n = model.n_dof
    c = model.bearing.clearance

    def eps_max(orbit_states: np.ndarray) -> float:
        return float(np.max(model.eccentricity(orbit_states[:n])))

    def near_wall(point) -> bool:
        X = sr.unscale(point.orbit.sample(64)[1])
        return eps_max(X) >= wall

    if direction is None:
        direction = 1 if seed_offset_rpm >= 0 else -1
    opts = PeriodicOptions(ntst=ntst, p_min=p_range_rpm[0], p_max=p_range_rpm[1], max_steps=max_steps,
                           direction=direction, step=step, step_max=10 * step, hopf_amplitude=0.01)
    branch = continue_periodic_orbits(sr.f, sr.jac, seed, f_batch=sr.f_batch, jac_batch=sr.jac_batch,
                                      callback=near_wall, options=opts)
    points = []
    x_eq = None
    for k, pt in enumerate(branch.points):
        p = float(branch.p[k])
        eq = solve_equilibrium(model, sr.speed(p), x_eq)
        x_eq = eq.x
        _, Yk = pt.orbit.sample(256)
        X = sr.unscale(Yk)
        r = model.relative(X[:n])[0]
        r_e = np.array(eq.bearings[0].journal_displacement_m)
        d = r - r_e[:, None]
        points.append({
            "speed_rad_s": sr.speed(p), "speed_offset_rpm": p,
            "amplitude_rms_bearing1": float(np.sqrt(np.mean(np.sum(d * d, axis=0))) / c),
            "eccentricity_max_bearing1": float(np.max(np.hypot(*r)) / c),
            "period_s": float(branch.period[k]), "frequency_hz": float(1.0 / branch.period[k]),
            "stable": bool(branch.stable[k]), "floquet_max_abs": float(branch.max_multiplier[k]),
        })
    special = [{"type": "hopf", "speed_offset_rpm": 0.0, "amplitude_rms_bearing1": 0.0}]
    names = {"LP": "fold", "PD": "period_doubling", "NS": "neimark_sacker"}
    for sp in branch.special:
        kind = names.get(sp.kind)
        if kind is None:
            continue
        X = sr.unscale(sp.orbit.sample(256)[1])
        eq = solve_equilibrium(model, sr.speed(float(sp.p)))
        r = model.relative(X[:n])[0]
        d = r - np.array(eq.bearings[0].journal_displacement_m)[:, None]
        special.append({"type": kind, "speed_offset_rpm": float(sp.p),
                        "amplitude_rms_bearing1": float(np.sqrt(np.mean(np.sum(d * d, axis=0))) / c),
                        "period_s": float(sp.period), "located": bool(sp.located)})
    return ContinuedBranch(points, special, str(branch.status), branch)


def continue_rotor_equilibria(model: RotorModel, *, omega_w: float | None = None, gamma: float | None = None,
                              range_rpm: tuple[float, float] = (-300.0, 300.0)) -> dict:
    """Pseudo-arclength continuation of the equilibrium in speed, with Hopf detection (an independent
    check on :func:`plant.linear.instability_speed`, which scans and uses Brent's method)."""
    from plant.continuation import EquilibriumOptions, HopfPoint, continue_equilibria

    gamma = model.gamma if gamma is None else float(gamma)
    if omega_w is None:
        omega_w = instability_speed(model).speed_rad_s
    sr = scaled_rotor(model, omega_w, gamma)
    p0, p1 = range_rpm
    eq0 = solve_equilibrium(model, sr.speed(p0))
    y0 = (eq0.state - sr.w_ref) / sr.scale
    br = continue_equilibria(sr.f, sr.jac, y0, p0, p1, options=EquilibriumOptions(step=2.0, step_max=20.0))
    hopf = [sp for sp in br.special if isinstance(sp, HopfPoint)]
    return {
        "points": len(br.p),
        "status": br.status,
        "hopf_points": [{"speed_offset_rpm": float(h.p), "speed_rad_s": sr.speed(float(h.p)),
                         "whirl_frequency_hz": float(h.omega / (2 * np.pi))} for h in hopf],
        "stable": [bool(s) for s in br.stable],
        "speed_offset_rpm": [float(p) for p in br.p],
    }
