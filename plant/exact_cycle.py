"""The full model's limit cycles at one speed, by collocation: the exact reference where the series is not.

The CMR (Eqs. 11-24) is a series in the cycle's amplitude; beyond its radius, unconverged, or with a saturated
actuator it says nothing reliable, and a speed where it finds no cycle is not a speed where none exists. There
the cycles of the full model (Eqs. 1-9 with the actuator of Eq. 10 as the run applies it:
:mod:`plant.actuated_rotor`) are computed directly:

1. **from the series' cycles** at the speed (also those it flags as outside its radius or unconverged): each
   is corrected by Newton on the collocation equations (:func:`plant.continuation.refine_periodic_orbit`, or
   :func:`plant.continuation.refine_delayed_orbit` for a sampled, delayed actuator); a stable one ends the
   search;
2. otherwise **along the branch born at the Hopf point**: seeded by the series near omega_w (where it
   converges), the branch is continued in speed (:func:`plant.continuation.continue_periodic_orbits` /
   :func:`plant.continuation.continue_delayed_orbits`) and every cycle at the run's speed is located on it
   exactly (a :class:`plant.continuation.ParameterValue` detector), until a stable one is found, a journal
   reaches ``wall``, or the branch leaves its speed window. Followed to the wall without a stable cycle, the
   branch shows that none exists on it below the wall (:attr:`CycleSearch.complete`).

Each cycle's estimated error combines the mesh (the same cycle on half the intervals) and, for a sampled
actuator, the part of the hold the delay model leaves out (the same cycle with gamma times ``sinc(w T/2)``).

Layer 6 (studies): may import layers 0-6 (everything below, and other studies).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from plant.actuated_rotor import ActuatedRotor, ActuatorLaw
from plant.continuation import (
    CycleSeed,
    DelaySystem,
    Limit,
    ParameterValue,
    PeriodicBranch,
    PeriodicOptions,
    PeriodicOrbit,
    PeriodicPoint,
    PeriodicSpecialPoint,
    continue_delayed_orbits,
    continue_periodic_orbits,
    refine_delayed_orbit,
    refine_periodic_orbit,
    split_trivial,
)
from plant.equilibrium import solve_equilibrium
from plant.linear import critical_eigenvalue, eigenvalues
from plant.model import RotorModel
from plant.rotor_cmr import FREQUENCY_TOLERANCE, PredictedCycle, RotorReduction, reduce_rotor
from plant.sampled_control import SampledActuator
from plant.units import RPM_PER_RAD_S

WALL = 0.9  # eccentricity ratio at which the branch is not followed further (the continuation's default wall)
N_THETA = 256  # samples per cycle (as the CMR's cycles)
NTST = 40  # collocation intervals (degree 4): the whirl orbit is smooth, 40 resolve it to ~1e-6 of c_r
NTST_BRANCH = 20  # the branch only has to locate the cycles at the run's speed (then corrected on NTST) and the wall
SEED_OFFSETS_RPM = (1.0, 0.5, 0.25)  # where the branch is seeded from the series, away from omega_w
SEED_ORDER = 11
P_WINDOW_RPM = 1200.0  # the branch is followed within omega_w -+ this (never below 0.5 omega_w)
MAX_STEPS = 200
#: what a collocation that cannot be done raises (Newton without convergence, a singular block, a bad delay)
FAILURES = (RuntimeError, np.linalg.LinAlgError, ValueError)
STEP_MAX = 60.0  # pseudo-arclength (orbit L2 in c_r, period, rpm): the branch far from omega_w is nearly straight
STEP_THETA = 0.15  # the step adapts to about this turning angle per step (the driver's step_theta)


@dataclass
class ExactCycle:
    """One limit cycle of the full model at one speed (collocation), sampled uniformly in time.

    The interface the run's reference reads (as :class:`plant.rotor_cmr.PredictedCycle`'s): ``amplitude_rms``,
    ``eccentricity_max``, ``frequency_hz``, ``stable``, ``relative``, ``foundation``, ``peak_control_force_n``,
    ``to_dict``.
    """

    speed_rad_s: float
    gamma: float | tuple[float, ...]
    stable: bool
    period_s: float
    states: np.ndarray  # (n_state, N_THETA) physical states over one period from phase 0
    max_multiplier: float  # the largest nontrivial Floquet multiplier's modulus
    trivial_multiplier_error: float  # |mu_trivial - 1| (a check of the discretisation)
    journal: np.ndarray  # (n_bearings, 2, N_THETA), m
    foundation: np.ndarray
    r_e: np.ndarray  # (n_bearings, 2) equilibrium relative displacement at this speed
    clearances: np.ndarray
    law: ActuatorLaw
    actuator_bearings: tuple[int, ...]
    how: str  # "Newton from the series' cycle" or "continued from the Hopf point"
    ntst: int = NTST
    error_rms: float | None = None  # estimated error of amplitude_rms(0), c_r
    error_parts: dict[str, float] = field(default_factory=dict)
    orbit: PeriodicOrbit | None = None  # in the continuation's scaled coordinates

    @property
    def frequency_hz(self) -> float:
        return 1.0 / self.period_s

    @property
    def relative(self) -> np.ndarray:
        return self.journal - self.foundation

    def amplitude_rms(self, bearing: int = 0) -> float:
        d = self.relative[bearing] - self.r_e[bearing][:, None]
        return float(np.sqrt(np.mean(np.sum(d * d, axis=0))) / self.clearances[bearing])

    def eccentricity_max(self, bearing: int = 0) -> float:
        return float(np.max(np.hypot(*self.relative[bearing])) / self.clearances[bearing])

    def control_force(self) -> np.ndarray:
        """The actuators' force over the cycle (the delay shifts it in time, not in size), N."""
        return self.law.force(self.foundation[list(self.actuator_bearings), 0])

    def peak_control_force_n(self) -> float:
        f = self.control_force()
        return float(np.max(np.abs(f))) if f.size else 0.0

    def state_at(self, k: int = 0) -> np.ndarray:
        """The full physical state at phase sample ``k`` (a run started there starts on the cycle)."""
        return self.states[:, k].copy()

    def to_dict(self) -> dict:
        return {
            "speed_rad_s": self.speed_rad_s,
            "amplitude_rms_bearing1": self.amplitude_rms(0),
            "eccentricity_max_bearing1": self.eccentricity_max(0),
            "frequency_hz": self.frequency_hz,
            "stable": self.stable,
            "floquet_max_abs": self.max_multiplier,
            "trivial_multiplier_error": self.trivial_multiplier_error,
            "method": f"collocation ({self.how}), NTST {self.ntst}",
            "error_rms_estimate": self.error_rms,
            "error_parts": dict(self.error_parts),
            "peak_control_force_n": self.peak_control_force_n(),
        }


@dataclass
class CycleSearch:
    """The cycles of the full model found at one speed, and how far the search went."""

    speed_rad_s: float
    cycles: list[ExactCycle]
    complete: bool  # the branch born at the Hopf point was followed to the wall: it has no other cycle here
    wall: float
    message: str  # what was done, in words
    seconds: float  # CPU time
    failures: list[str] = field(default_factory=list)

    @property
    def chosen(self) -> ExactCycle | None:
        """The stable cycle (the smallest if several: what a run settles on), else the smallest one."""
        stable = [c for c in self.cycles if c.stable]
        pool = stable or self.cycles
        return min(pool, key=lambda c: c.amplitude_rms(0)) if pool else None

    def to_dict(self) -> dict:
        return {"complete": self.complete, "wall_eccentricity": self.wall, "message": self.message,
                "seconds": self.seconds, "failures": list(self.failures),
                "cycles": [c.to_dict() for c in self.cycles]}


def usable_seed(cycle: PredictedCycle) -> bool:
    """A series root worth correcting: inside the bearing and near the whirl frequency (outside the series
    radius or unconverged is what the correction is for)."""
    f, fw = cycle.frequency_hz, cycle.whirl_frequency_hz
    eps = max(cycle.eccentricity_max(b) for b in range(cycle.relative.shape[0]))
    return bool(np.isfinite(f) and np.isfinite(eps) and eps < 1.0
                and (not np.isfinite(fw) or abs(f / fw - 1.0) <= FREQUENCY_TOLERANCE))


class _Solver:
    """Newton and continuation on the collocation equations of one :class:`ActuatedRotor` (ODE or DDE)."""

    def __init__(self, rotor: ActuatedRotor, ntst: int):
        self.rotor, self.ntst = rotor, ntst
        self.delayed = rotor.law.delay_s > 0.0 and rotor.law.active
        n = rotor.model.n_dof
        self.opts = PeriodicOptions(ntst=ntst, n_kinematic=0 if self.delayed else n)

    def system(self) -> DelaySystem:
        r = self.rotor
        return DelaySystem(r.f_delayed, r.jac_delayed, r.delayed, r.law.delay_s)

    def refine(self, seed: CycleSeed | PeriodicOrbit, *, ntst: int | None = None, adapt: int = 2) -> PeriodicPoint:
        opts = self.opts if ntst is None else replace(self.opts, ntst=ntst)
        if self.delayed:
            return refine_delayed_orbit(self.system(), seed, options=opts, adapt=adapt)
        r = self.rotor
        return refine_periodic_orbit(r.f, r.jac, seed, f_batch=r.f_batch, jac_batch=r.jac_batch, options=opts,
                                     adapt=adapt)

    def follow(self, seed: CycleSeed | PeriodicOrbit, target_rpm: float, direction: int, wall: float,
               p_range: tuple[float, float], callback, *, step: float = 0.5, step_max: float = STEP_MAX,
               max_steps: int = MAX_STEPS) -> PeriodicBranch:
        r = self.rotor
        n = r.model.n_dof

        def margin(point: PeriodicPoint) -> float:
            X = r.unscale(point.orbit.sample(64)[1])
            return wall - float(np.max(r.model.eccentricity(X[:n])))

        opts = replace(self.opts, p_min=p_range[0], p_max=p_range[1], max_steps=max_steps, direction=direction,
                       step=min(step, step_max), step_max=step_max, step_theta=STEP_THETA, detect=("LP",))
        dets = [ParameterValue(target_rpm, "run speed"), Limit("contact", margin)]
        if self.delayed:
            return continue_delayed_orbits(self.system(), seed, detectors=dets, options=opts, callback=callback)
        return continue_periodic_orbits(r.f, r.jac, seed, f_batch=r.f_batch, jac_batch=r.jac_batch, detectors=dets,
                                        options=opts, callback=callback)


def _seed(rotor: ActuatedRotor, red: RotorReduction, cycle: PredictedCycle, p: float) -> CycleSeed:
    period = 1.0 / cycle.frequency_hz
    states = red.equilibrium.state[:, None] + red.param.evaluate(cycle.a * np.exp(1j * cycle.theta))
    return CycleSeed(t=cycle.theta / (2 * np.pi) * period, x=rotor.scaled(states), period=period, p=p)


class _Builder:
    """Turns collocated orbits at the run's speed into :class:`ExactCycle` s (with their error estimates)."""

    def __init__(self, model: RotorModel, rotor: ActuatedRotor, solver: _Solver, speed: float, r_e: np.ndarray,
                 hold_s: float):
        self.model, self.rotor, self.solver, self.speed, self.r_e, self.hold_s = model, rotor, solver, speed, r_e, \
            hold_s

    def cycle(self, pt: PeriodicPoint, how: str) -> ExactCycle:
        """The collocated orbit ``pt`` (at the run's speed) sampled in physical coordinates."""
        m = self.model
        assert pt.orbit is not None
        t = np.arange(N_THETA) * (pt.period / N_THETA)
        W = self.rotor.unscale(pt.orbit(t))
        fd = np.where(m.foundation_dofs < 0, m.journal_dofs, m.foundation_dofs)
        journal = W[m.journal_dofs.ravel()].reshape(m.n_bearings, 2, -1)
        found = W[fd.ravel()].reshape(m.n_bearings, 2, -1)
        found[m.grounded] = 0.0
        triv, rest = split_trivial(pt.multipliers)
        mmax = float(np.max(np.abs(rest))) if rest.size else float("nan")
        law = self.rotor.law
        g = law.gamma[0] if len(set(law.gamma)) == 1 else law.gamma
        return ExactCycle(self.speed, g, bool(mmax < 1.0), float(pt.period), W, mmax, float(abs(triv - 1.0)),
                          journal, found, self.r_e, m.clearances, law, m.actuator_bearings, how, self.solver.ntst,
                          orbit=pt.orbit)

    def estimate(self, c: ExactCycle) -> None:
        """The mesh error (the cycle on half the intervals) and, for a sampled actuator, the hold's magnitude
        (the cycle with gamma times sinc(w T/2)); their sum is ``error_rms`` (None when one could not be had)."""
        a = c.amplitude_rms(0)
        parts: dict[str, float] = {}
        try:
            coarse = self.solver.refine(c.orbit, ntst=max(self.solver.ntst // 2, 8), adapt=1)
            parts["mesh"] = abs(self.cycle(coarse, c.how).amplitude_rms(0) - a)
        except FAILURES:
            parts["mesh"] = float("nan")
        if self.hold_s > 0.0 and self.rotor.law.active:
            x = np.pi * c.frequency_hz * self.hold_s  # w T / 2
            factor = float(np.sin(x) / x)
            law = self.rotor.law
            held = ActuatorLaw(tuple(g * factor for g in law.gamma), law.force_limit_n, law.delay_s)
            other = _Solver(ActuatedRotor(self.model, self.rotor.omega_w, held, self.rotor.w_ref), self.solver.ntst)
            try:
                pt2 = other.refine(c.orbit, adapt=0)
                parts["hold_as_delay"] = abs(self.cycle(pt2, c.how).amplitude_rms(0) - a)
            except FAILURES:
                parts["hold_as_delay"] = float("nan")
        c.error_parts = parts
        total = float(sum(parts.values()))
        c.error_rms = total if np.isfinite(total) else None


def _same(a: ExactCycle, cycles: Sequence[ExactCycle]) -> bool:
    return any(abs(a.amplitude_rms(0) - b.amplitude_rms(0)) <= 1e-6 + 1e-4 * b.amplitude_rms(0) for b in cycles)


def search_cycles(model: RotorModel, omega_w: float, speed_rad_s: float, law: ActuatorLaw, *,
                  seeds: Sequence[tuple[RotorReduction, PredictedCycle]] = (),
                  sampled: SampledActuator | None = None, wall: float = WALL, ntst: int = NTST,
                  r_e: np.ndarray | None = None) -> CycleSearch:
    """The limit cycles of the full model at ``speed_rad_s`` with ``law`` (module docstring).

    ``seeds``: the series' cycles at this speed with their reductions (step 1); ``sampled``: the digital actuator
    the delay stands for (its hold enters the error estimate); ``r_e``: bearing equilibrium relative displacements
    at this speed (solved when None).
    """
    t0 = time.process_time()
    rotor = ActuatedRotor(model, omega_w, law)
    solver = _Solver(rotor, ntst)
    p_run = rotor.offset_rpm(speed_rad_s)
    if r_e is None:
        r_e = model.relative(solve_equilibrium(model, speed_rad_s).x)
    build = _Builder(model, rotor, solver, speed_rad_s, r_e, 0.0 if sampled is None else sampled.period_s)
    failures: list[str] = []
    found = _from_seeds(build, seeds, p_run, failures)
    if any(c.stable for c in found):
        out = CycleSearch(speed_rad_s, found, False, wall, "Newton on the collocation equations from the series' "
                          "cycle", 0.0, failures)
    else:
        coarse = _Solver(rotor, min(NTST_BRANCH, ntst))
        branch, note, complete = _along_branch(model, omega_w, rotor, coarse, law, sampled, p_run, wall, failures)
        if branch is not None:
            located = [sp for sp in branch.special if sp.kind == "UZ" and sp.located]
            located += _across_folds(coarse, branch, p_run, wall, failures)
            for sp in located:
                try:  # the cycle located on the branch, corrected on the full mesh
                    c = build.cycle(solver.refine(sp.orbit, adapt=1), "continued from the Hopf point")
                except FAILURES as exc:
                    failures.append(f"the branch's cycle at the run's speed on NTST {ntst}: {exc}")
                    continue
                if not _same(c, found):
                    found.append(c)
        out = CycleSearch(speed_rad_s, found, complete, wall, note, 0.0, failures)
    if out.chosen is not None:
        build.estimate(out.chosen)
    out.seconds = time.process_time() - t0
    return out


def _from_seeds(build: _Builder, seeds: Sequence[tuple[RotorReduction, PredictedCycle]], p_run: float,
                failures: list[str]) -> list[ExactCycle]:
    """Step 1: each usable series cycle corrected by Newton at the run's speed (distinct results only)."""
    found: list[ExactCycle] = []
    for red, cyc in seeds:
        if not usable_seed(cyc):
            continue
        try:
            c = build.cycle(build.solver.refine(_seed(build.rotor, red, cyc, p_run)), "Newton from the series' cycle")
        except FAILURES as exc:
            failures.append(f"series cycle RMS {cyc.amplitude_rms(0):.4g} c_r: {exc}")
            continue
        if not _same(c, found):
            found.append(c)
    return found


def _across_folds(solver: _Solver, branch: PeriodicBranch, p_run: float, wall: float,
                  failures: list[str]) -> list[PeriodicSpecialPoint]:
    """The cycles at ``p_run`` a step stepped over: a fold between two points on the same side of ``p_run``, the
    fold itself beyond it, hides two crossings in one step (the sign test sees none). Each such step is followed
    again from its first point with steps of an eighth of its reach, and the cycles at ``p_run`` located on it."""
    out: list[PeriodicSpecialPoint] = []
    for lp in branch.of_kind("LP"):
        k = lp.index
        if k + 1 >= len(branch.points):
            continue
        a, b = branch.points[k], branch.points[k + 1]
        side = np.sign(a.p - p_run)
        if side == 0 or np.sign(b.p - p_run) != side or np.sign(lp.p - p_run) != -side or a.orbit is None:
            continue
        reach = max(abs(lp.p - a.p), abs(lp.p - b.p))
        try:
            again = solver.follow(a.orbit, p_run, int(np.sign(lp.p - a.p)), wall, (-np.inf, np.inf),
                                  _Returned(p_run, side), step=reach / 8, step_max=reach / 8, max_steps=40)
        except FAILURES as exc:
            failures.append(f"the fold at {lp.p:+.4g} rpm beyond the run's speed: {exc}")
            continue
        out += [sp for sp in again.special if sp.kind == "UZ" and sp.located]
    return out


class _Returned:
    """A callback: stop once the branch is back on the ``side`` of ``p_run`` it started on, after leaving it."""

    def __init__(self, p_run: float, side: float):
        self.p_run, self.side, self.left = p_run, side, False

    def __call__(self, point: PeriodicPoint) -> bool:
        here = np.sign(point.p - self.p_run)
        if here == -self.side:
            self.left = True
        return self.left and here == self.side


class _StableCrossing:
    """The continuation's callback: stop once a step passed ``p_run`` with both its ends stable (the cycle located
    at ``p_run`` on that step is then stable too)."""

    def __init__(self, p_run: float):
        self.p_run, self.prev = p_run, None

    def __call__(self, point: PeriodicPoint) -> bool:
        prev, self.prev = self.prev, point
        if prev is None:
            return False
        return (prev.p - self.p_run) * (point.p - self.p_run) <= 0 and prev.stable and point.stable


def _along_branch(model: RotorModel, omega_w: float, rotor: ActuatedRotor, solver: _Solver, law: ActuatorLaw,
                  sampled: SampledActuator | None, p_run: float, wall: float, failures: list[str]):
    """The branch born at the Hopf point, seeded by the series near omega_w and followed until a stable cycle at
    ``p_run`` is located, the wall, or the speed window's end. Returns (branch or None, message, complete)."""
    gamma = law.gamma[0] if len(set(law.gamma)) == 1 else np.array(law.gamma)
    act = sampled if law.delay_s > 0.0 and law.active else None
    eq0 = solve_equilibrium(model, omega_w)
    lam = critical_eigenvalue(eigenvalues(model, eq0, gamma=0.0))
    onset = reduce_rotor(model, omega_w, order=5, gamma=gamma, equilibrium=eq0, actuator=act, sigma=lam)
    side = 1.0 if onset.classification() == "supercritical" else -1.0
    lo = max(-P_WINDOW_RPM, -0.5 * omega_w * RPM_PER_RAD_S)
    p_range = (lo, P_WINDOW_RPM)

    for off in SEED_OFFSETS_RPM:
        p0 = side * off
        red = reduce_rotor(model, rotor.speed(p0), order=SEED_ORDER, gamma=gamma, actuator=act,
                           sigma=1j * lam.imag, x0=eq0.x)
        cycles = sorted([c for c in red.cycles() if usable_seed(c)], key=lambda c: c.a)
        if not cycles:
            failures.append(f"no series cycle at {p0:+g} rpm to seed the branch from")
            continue
        direction = 1 if p0 > 0 else -1
        try:
            branch = solver.follow(_seed(rotor, red, cycles[0], p0), p_run, direction, wall, p_range,
                                   _StableCrossing(p_run))
        except FAILURES as exc:
            failures.append(f"branch from {p0:+g} rpm: {exc}")
            continue
        status = str(branch.status)
        complete = status == "limit"
        where = f"from {p0:+g} rpm to {branch.p[-1]:+.4g} rpm"
        if complete:
            note = f"the branch born at the Hopf point, followed {where} where a journal reaches eps {wall:g}"
        elif status == "callback":
            note = f"the branch born at the Hopf point, followed {where}, to its stable cycle at this speed"
        else:
            note = f"the branch born at the Hopf point, followed {where} ({branch.message}): not to the wall"
        return branch, note, complete
    return None, "no branch from the Hopf point could be followed", False
