"""Continuation of the rotor's limit cycles in speed, seeded from the CMR-predicted cycle (validation).

The continuation works in scaled coordinates, so that every unknown is O(1):
y = (w - w_ref) / s, with s = c_r for displacements and c_r * omega_w for velocities, and the
parameter p = speed offset from omega_w in rpm. Orthogonal collocation, pseudo-arclength and Floquet
multipliers come from :mod:`plant.continuation`. The definitions of amplitude and eccentricity are
those of the CMR (bearing 1, relative to the equilibrium at the cycle's own speed).

Layer 6 (studies): may import layers 0-6 (everything below, and other studies).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plant.continuation import CycleSeed, Limit, PeriodicBranch, PeriodicOptions, Status, continue_periodic_orbits
from plant.continuation import floquet as fl
from plant.equilibrium import solve_equilibrium
from plant.linear import critical_eigenvalue, eigenvalues, instability_speed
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


MAX_NTST = 400


class ContinuationError(RuntimeError):
    """The continuation of the rotor could not start or failed (one line, for the CLI)."""


def _cmr_seeds(model: RotorModel, omega_w: float, sr: ScaledRotor, offsets_rpm: list[float], gamma: float,
               order: int) -> list[CycleSeed]:
    """The smallest valid CMR cycle at each offset that has one, as a seed in scaled coordinates.

    Each reduction follows the critical pair from the Hopf point (eigenvalue i omega at omega_w): off
    omega_w another, nearly undamped pair (e.g. a stiff overhang's 1e5 rad/s modes) can have the larger
    real part, and the reduction must not pick it."""
    seeds = []
    lam_hopf = critical_eigenvalue(eigenvalues(model, solve_equilibrium(model, omega_w), gamma=gamma))
    for off in offsets_rpm:
        red = reduce_rotor(model, omega_w + off / RPM, order=order, gamma=gamma, sigma=1j * lam_hopf.imag)
        cycles = sorted(red.cycles(), key=lambda c: c.a)
        if not cycles:
            continue
        cyc = cycles[0]
        period = 1.0 / cyc.frequency_hz
        states = red.equilibrium.state[:, None] + red.param.evaluate(cyc.a * np.exp(1j * cyc.theta))
        Y = (states - sr.w_ref[:, None]) / sr.scale[:, None]
        seeds.append(CycleSeed(t=cyc.theta / (2 * np.pi) * period, x=Y, period=period, p=off))
    return seeds


def end_message(status: Status, p: float, omega_w: float, *, max_steps: int | None = None,
                wall: float | None = None) -> str:
    """Why a continuation in speed ended, for a person: ``p`` is the speed offset (rpm) where it ended."""
    rpm = omega_w * RPM + p
    where = f"{rpm:.1f} rpm ({p:+.4g} rpm from omega_w)"
    if status is Status.UPPER_BOUND:
        return f"stopped at the upper speed bound {where}"
    if status is Status.LOWER_BOUND:
        return f"stopped at the lower speed bound {where}"
    if status is Status.LIMIT and wall is not None:
        return f"stopped where a journal's eccentricity reached the wall {wall:g} c_r, at {where}"
    if status is Status.MAX_STEPS:
        steps = f"maximum of {max_steps} steps" if max_steps is not None else "maximum number of steps"
        return f"stopped after the {steps}, at {where}"
    if status is Status.STEP_MIN:
        return f"stopped at {where}: the corrector did not converge even at the smallest step"
    return f"{status.message}, at {where}"


def wall_contact(model: RotorModel, sr: ScaledRotor, wall: float) -> Limit:
    """Terminal detector: a journal's eccentricity (max over the cycle) reaches ``wall`` (eps -> 1 is contact)."""
    n = model.n_dof

    def margin(point) -> float:
        X = sr.unscale(point.orbit.sample(64)[1])
        return wall - float(np.max(model.eccentricity(X[:n])))

    return Limit("contact", margin)


@dataclass
class ContinuedBranch:
    """The continued branch in the CMR's terms, plus the special points found along it.

    ``status``: why it ended (a :class:`plant.continuation.Status`, its JSON value an identifier such as
    ``"lower_bound"``); ``message``: that for a person, with the speed in rpm."""

    points: list[dict]
    special_points: list[dict]
    status: Status
    raw: PeriodicBranch
    ntst: int | None = None  # the mesh the seed converged on (twice the request after a retry)
    seed_offset_rpm: float | None = None
    attempts: list[str] | None = None  # the seeds that failed before this one
    message: str = ""

    def to_dict(self) -> dict:
        return {"branch": self.points, "special_points": self.special_points, "status": self.status.value,
                "status_message": self.message, "ntst": self.ntst, "seed_offset_rpm": self.seed_offset_rpm,
                "failed_attempts": self.attempts or []}


def continue_rotor_cycles(model: RotorModel, *, gamma: float | None = None, omega_w: float | None = None,
                          seed_offset_rpm: float | None = None, p_range_rpm: tuple[float, float] = (-20.0, 20.0),
                          max_steps: int = 100, wall: float = 0.9, ntst: int = 80, order: int = 11,
                          direction: int | None = None, step: float = 0.1,
                          eliminate_positions: bool = True) -> ContinuedBranch:
    """Continue the limit cycles born at omega_w, from the CMR cycle at ``seed_offset_rpm``.

    The seed defaults to +/-1 rpm on the side where the CMR predicts cycles. ``direction`` (default:
    the sign of the seed offset) is the way the speed moves first, away from the Hopf point. The
    branch stops at ``max_steps``, at the ends of ``p_range_rpm``, or when a journal's eccentricity
    reaches ``wall`` (:func:`wall_contact`, located on the branch); ``status`` and ``message`` say which.
    A seed Newton cannot correct is retried on a mesh twice as fine, then from the next seed closer to
    omega_w (0.5 and 0.25 of the offset); :class:`ContinuationError` names every attempt when all fail.
    ``eliminate_positions`` condenses the exact rows q' = v out of the collocation blocks before their LUs
    (``PeriodicOptions.n_kinematic``; False: the general solver).
    """
    gamma = model.gamma if gamma is None else float(gamma)
    if omega_w is None:
        omega_w = instability_speed(model).speed_rad_s
    if seed_offset_rpm is None:
        onset = reduce_rotor(model, omega_w, order=5, gamma=gamma)
        side = 1.0 if onset.classification() == "supercritical" else -1.0
        candidates = [side * x for x in (1.0, 0.5, 0.25, 0.1)]  # a fold close to omega_w needs a close seed
    else:
        candidates = [seed_offset_rpm] + [seed_offset_rpm * f for f in (0.5, 0.25)]  # then closer to omega_w
    sr = scaled_rotor(model, omega_w, gamma)
    seeds = _cmr_seeds(model, omega_w, sr, candidates, gamma, order)
    if not seeds:
        raise ContinuationError(f"the CMR predicts no valid cycle at {candidates} rpm to seed the continuation from")
    n = model.n_dof
    c = model.bearing.clearance
    contact = wall_contact(model, sr, wall)

    # a seed that Newton cannot correct is retried on a finer mesh, then from closer to the Hopf point
    attempts = [(seed, m) for seed in seeds for m in (ntst, min(2 * ntst, MAX_NTST))]
    failures = []
    for seed, mesh in attempts:
        if not p_range_rpm[0] <= seed.p <= p_range_rpm[1]:
            failures.append(f"seed at {seed.p:+g} rpm lies outside the range {p_range_rpm}")
            continue
        dirn = direction if direction is not None else (1 if seed.p >= 0 else -1)
        opts = PeriodicOptions(ntst=mesh, p_min=p_range_rpm[0], p_max=p_range_rpm[1], max_steps=max_steps,
                               direction=dirn, step=step, step_max=10 * step, hopf_amplitude=0.01,
                               n_kinematic=n if eliminate_positions else 0)
        try:
            branch = continue_periodic_orbits(sr.f, sr.jac, seed, f_batch=sr.f_batch, jac_batch=sr.jac_batch,
                                              detectors=[contact], options=opts)
            break
        except RuntimeError as exc:
            failures.append(f"seed at {seed.p:+g} rpm, NTST {mesh}: {exc}")
    else:
        raise ContinuationError("no seed could be corrected to a periodic orbit (" + "; ".join(failures) + ")")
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
    special = []  # of the cycles; the Hopf point comes from continue_rotor_equilibria
    names = {"LP": "fold", "PD": "period_doubling", "NS": "neimark_sacker"}
    for sp in branch.special:
        kind = names.get(sp.kind)
        if kind is None:
            continue
        X = sr.unscale(sp.orbit.sample(256)[1])
        eq = solve_equilibrium(model, sr.speed(float(sp.p)))
        r = model.relative(X[:n])[0]
        d = r - np.array(eq.bearings[0].journal_displacement_m)[:, None]
        mu = fl.split_trivial(sp.multipliers)[1]
        crit = complex(mu[np.argmin(np.abs(np.abs(mu) - 1.0))]) if mu.size else complex(np.nan)
        special.append({"type": kind, "speed_offset_rpm": float(sp.p),
                        "amplitude_rms_bearing1": float(np.sqrt(np.mean(np.sum(d * d, axis=0))) / c),
                        "period_s": float(sp.period), "located": bool(sp.located),
                        "critical_multiplier": [crit.real, crit.imag]})
    p_end = branch.end.p if branch.end is not None else float(branch.p[-1])
    message = end_message(branch.status, p_end, omega_w, max_steps=max_steps, wall=wall)
    return ContinuedBranch(points, special, branch.status, branch, mesh, float(seed.p), failures, message)


def continue_rotor_equilibria(model: RotorModel, *, omega_w: float | None = None, gamma: float | None = None,
                              range_rpm: tuple[float, float] = (-300.0, 300.0)) -> dict:
    """Pseudo-arclength continuation of the equilibrium in speed over ``range_rpm`` (offsets from omega_w),
    with Hopf and fold detection (an independent check on :func:`plant.linear.instability_speed`, which
    scans and uses Brent's method)."""
    from plant.continuation import EquilibriumOptions, HopfPoint, continue_equilibria

    gamma = model.gamma if gamma is None else float(gamma)
    if omega_w is None:
        omega_w = instability_speed(model).speed_rad_s
    sr = scaled_rotor(model, omega_w, gamma)
    p0, p1 = range_rpm
    span = abs(p1 - p0)
    eq0 = solve_equilibrium(model, sr.speed(p0))
    y0 = (eq0.state - sr.w_ref) / sr.scale
    # steps of at most a tenth of the range: the eigenvalue test sees every crossing between two points
    opts = EquilibriumOptions(step=min(2.0, span / 20), step_max=min(20.0, span / 10))
    try:
        br = continue_equilibria(sr.f, sr.jac, y0, p0, p1, options=opts)
    except RuntimeError as exc:
        raise ContinuationError(f"equilibrium continuation: {exc}") from None
    hopf = [sp for sp in br.special if isinstance(sp, HopfPoint)]
    return {
        "points": len(br.p),
        "status": br.status.value,
        "status_message": end_message(br.status, float(br.p[-1]), omega_w, max_steps=opts.max_steps),
        "range_rpm": [float(p0), float(p1)],
        "hopf_points": [{"speed_offset_rpm": float(h.p), "speed_rad_s": sr.speed(float(h.p)),
                         "whirl_frequency_hz": float(h.omega / (2 * np.pi))} for h in hopf],
        "folds": [{"speed_offset_rpm": float(f.p), "speed_rad_s": sr.speed(float(f.p))} for f in br.folds],
        "stable": [bool(s) for s in br.stable],
        "speed_offset_rpm": [float(p) for p in br.p],
    }
