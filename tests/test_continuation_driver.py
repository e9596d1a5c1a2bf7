"""The driver's contract (plant.continuation.driver.follow) on small problems with closed-form branches."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pytest

from plant.continuation import (
    ContinuationProblem,
    Crossing,
    DriverSettings,
    EquilibriumProblem,
    EventKind,
    FoldDetector,
    HopfDetector,
    Limit,
    ParameterBound,
    Start,
    StartError,
    Status,
    follow,
)
from plant.continuation.arclength import NewtonSettings


@dataclass
class Rec:
    """The parabola's point record."""

    x: float
    p: float
    compacted: bool = False


class _Dense:
    def __init__(self, J: np.ndarray):
        self.J = J

    def solve(self, rhs: np.ndarray, row: np.ndarray, rhs_row: float) -> np.ndarray:
        return np.linalg.solve(np.vstack([self.J, row]), np.append(rhs, rhs_row))


class Parabola(ContinuationProblem[Rec]):
    """``F(x, p) = x^2 + p``: the branch ``p = -x^2`` with a fold at ``(0, 0)``, started at ``x = x0``
    with ``x`` increasing.  ``F`` is NaN for ``x > nan_beyond`` (a region the corrector cannot enter).
    The unknown is ``u = (scale x, p)``; with ``refine_every = k`` the problem re-discretises every
    ``k`` steps by switching ``scale`` between 1 and 2 (the metric keeps lengths geometric).  Records
    every hook call."""

    def __init__(self, x0: float = -1.0, nan_beyond: float = np.inf, refine_every: int = 0):
        super().__init__()
        self.x0, self.nan_beyond, self.refine_every = x0, nan_beyond, refine_every
        self.scale = 1.0
        self.accepted: list[np.ndarray] = []
        self.refined: list[int] = []

    def residual(self, u: np.ndarray) -> np.ndarray:
        x, p = u[0] / self.scale, u[1]
        return np.array([x * x + p if x <= self.nan_beyond else np.nan])

    def _linearize(self, u: np.ndarray) -> _Dense:
        return _Dense(np.array([[2.0 * u[0] / self.scale**2, 1.0]]))

    def metric(self) -> np.ndarray:
        return np.array([1.0 / self.scale**2, 1.0])

    def converged(self, u: np.ndarray, du: np.ndarray, floor: float) -> bool:
        return bool(np.max(np.abs(du)) <= 1e-13 * max(1.0, np.max(np.abs(u))) + floor)

    def start(self) -> Start:
        p0 = -self.x0 * self.x0
        return Start(np.array([1.1 * self.x0, p0]), np.array([0.0, 1.0]), p0, np.array([1.0, 0.0]),
                     "the parabola's start did not converge")

    def point(self, u: np.ndarray, lin: _Dense) -> Rec:
        return Rec(float(u[0] / self.scale), float(u[1]))

    def accept(self, u: np.ndarray) -> None:
        self.accepted.append(np.array([u[0] / self.scale, u[1]]))

    def refine(self, u: np.ndarray, t: np.ndarray, step: int) -> tuple[np.ndarray, np.ndarray] | None:
        self.refined.append(step)
        if not (self.refine_every and step % self.refine_every == 0):
            return None
        ratio = (3.0 - self.scale) / self.scale
        self.scale = 3.0 - self.scale
        u, t = u * [ratio, 1.0], t * [ratio, 1.0]
        return u, t / np.sqrt(np.sum(self.metric() * t * t))

    def compact(self, point: Rec) -> Rec:
        return Rec(point.x, point.p, compacted=True)


def settings(**kw) -> DriverSettings:
    base = dict(step=0.1, step_min=1e-6, step_max=0.2, max_steps=200, step_theta=0.05,
                newton=NewtonSettings(10, "full"), anchored=NewtonSettings(10, "full"),
                locate_tol=1e-12, max_locate_iter=60)
    base.update(kw)
    return DriverSettings(**base)


def test_fold_located_and_branch_lands_on_the_bound():
    """Oracle: x^2 + p = 0 is p = -x^2, a fold at (0, 0); from x = -1 (p = -1) the branch rises to the fold
    and comes back down to p = -1 at x = +1, where the lower bound ends it exactly."""
    prob = Parabola()
    br = follow(prob, settings(), detectors=[ParameterBound(-1.0, -1), FoldDetector()])
    x = np.array([r.x for r in br.points])
    p = np.array(br.p)
    np.testing.assert_allclose(p, -x * x, atol=1e-12)
    assert br.status is Status.LOWER_BOUND
    assert br.p[-1] == -1.0 and br.points[-1].x == pytest.approx(1.0, abs=1e-12)
    assert br.end is not None and br.end.kind is EventKind.BOUND and br.end.located and br.end.terminal
    assert br.message == "stopped at the lower parameter bound p = -1"
    (fold,) = br.events
    assert fold.kind is EventKind.LP and fold.located and not fold.terminal
    assert abs(fold.point.x) < 1e-9 and abs(fold.p) < 1e-15
    assert abs(fold.critical) < 1e-9  # dp/ds = 0 at the fold
    assert x[fold.index] < 0 < x[fold.index + 1]  # between the two points it is reported after
    # the driver's guarantees: points in branch order, accept() once per point, steps <= step_max
    assert np.all(np.diff(x) > 0)
    np.testing.assert_array_equal(np.array(prob.accepted), np.column_stack([x, p]))
    assert np.max(np.hypot(np.diff(x), np.diff(p))) <= 0.2 * 1.01
    assert len(br.points) > 3 / 0.2  # the arclength from x = -1 to 1 is 2.96
    # compact() on all but the first and the latest point; refine() after every step but the last
    assert [r.compacted for r in br.points] == [False] + [True] * (len(x) - 2) + [False]
    assert prob.refined == list(range(1, len(x) - 1))


def test_refined_points_keep_the_branch():
    """Oracle: p = -x^2 again, with the unknown rescaled (x or 2x) every other step: the driver continues
    from the re-discretised point and tangent in the new metric, so the branch is the same closed-form
    curve, in order, with geometric steps <= step_max, one fold, and the end exactly on the bound."""
    prob = Parabola(refine_every=2)
    br = follow(prob, settings(newton=NewtonSettings(10, "chord")),
                detectors=[ParameterBound(-1.0, -1), FoldDetector()])
    x = np.array([r.x for r in br.points])
    np.testing.assert_allclose(br.p, -x * x, atol=1e-12)
    assert np.all(np.diff(x) > 0) and np.max(np.hypot(np.diff(x), np.diff(br.p))) <= 0.2 * 1.01
    assert br.status is Status.LOWER_BOUND and x[-1] == pytest.approx(1.0, abs=1e-12)
    (fold,) = br.events
    assert abs(fold.point.x) < 1e-9


def test_hopf_of_the_normal_form_on_the_equilibrium_problem():
    """Oracle: the Hopf normal form x' = (p + i omega) x - |x|^2 x has the equilibrium 0 for every p with
    eigenvalues p +- i omega: one Hopf point at p = 0 with critical eigenvalue i omega."""
    w = 2.0

    def f(x, p):
        r2 = x[0] ** 2 + x[1] ** 2
        return np.array([p * x[0] - w * x[1] - r2 * x[0], w * x[0] + p * x[1] - r2 * x[1]])

    def jac(x, p):
        return np.array([[p - 3 * x[0] ** 2 - x[1] ** 2, -w - 2 * x[0] * x[1]],
                         [w - 2 * x[0] * x[1], p - x[0] ** 2 - 3 * x[1] ** 2]])

    prob = EquilibriumProblem(f, jac, np.array([1e-3, 0.0]), -0.45, +1.0)
    br = follow(prob, settings(step=0.07, step_max=0.13), detectors=[ParameterBound(0.5, +1), HopfDetector()])
    assert br.status is Status.UPPER_BOUND and br.p[-1] == 0.5
    for q in br.points:
        np.testing.assert_allclose(q.x, 0.0, atol=1e-14)
        np.testing.assert_allclose(np.sort_complex(q.eigenvalues), [q.p - 1j * w, q.p + 1j * w], atol=1e-12)
    (h,) = br.events
    assert h.kind is EventKind.H and h.located
    assert abs(h.p) < 1e-12
    assert h.critical == pytest.approx(1j * w, abs=1e-12)


def test_limit_is_located_and_ends_the_branch_after_it():
    """Oracle: on p = -x^2 the limit x <= 0.5 is reached at (0.5, -0.25): the branch's last point is the
    first one past it, and the end event is the located crossing."""
    br = follow(Parabola(), settings(), detectors=[Limit("x", lambda r: 0.5 - r.x)])
    x = [r.x for r in br.points]
    assert br.status is Status.LIMIT
    assert x[-1] >= 0.5 and all(v < 0.5 for v in x[:-1])
    assert br.end is not None and br.end.located and br.end.label == "x"
    assert br.end.point.x == pytest.approx(0.5, abs=1e-9)
    assert br.end.p == pytest.approx(-0.25, abs=1e-9)
    assert br.message.startswith("x reached its limit at p = -0.25")


def test_max_steps_callback_and_step_min():
    """Oracle: the stopping rules by construction: max_steps = 3 gives 4 points; a callback that asks to
    stop at its third call gives 3 points; a residual that is NaN beyond x = 0.3 stops the branch with
    the step fallen below step_min, its last point at x <= 0.3 on p = -x^2."""
    br = follow(Parabola(), settings(max_steps=3))
    assert br.status is Status.MAX_STEPS and len(br.points) == 4
    calls = []
    br = follow(Parabola(), settings(), callback=lambda r: calls.append(r) or len(calls) == 3)
    assert br.status is Status.CALLBACK and len(br.points) == 3 and calls[-1] is br.points[-1]
    br = follow(Parabola(nan_beyond=0.3), settings())
    assert br.status is Status.STEP_MIN
    assert br.points[-1].x <= 0.3 and br.points[-1].p == pytest.approx(-br.points[-1].x ** 2, abs=1e-12)
    assert br.points[-1].x > 0.3 - 1e-4  # halved down to step_min = 1e-6 just before the NaN region


def test_a_start_that_fails_raises_with_the_problems_message():
    """Oracle: the contract: Start.failure is the error's message."""
    with pytest.raises(StartError, match="the parabola's start did not converge"):
        follow(Parabola(x0=-1.0, nan_beyond=-2.0), settings())


def test_statuses_are_identifiers_with_messages_and_crossings_are_checked():
    """Oracle: the documented types: Status values are unique identifiers that serialise as such in JSON,
    each with a message; a Crossing needs exactly one of a test function and an affine form."""
    values = [s.value for s in Status]
    assert len(set(values)) == len(values) and all(v.isidentifier() for v in values)
    assert all(s.message for s in Status)
    assert json.loads(json.dumps({"s": Status.LOWER_BOUND})) == {"s": "lower_bound"}
    assert Status("upper_bound") is Status.UPPER_BOUND
    with pytest.raises(ValueError, match="exactly one"):
        Crossing(EventKind.LP, 1.0, -1.0)
    with pytest.raises(ValueError, match="exactly one"):
        Crossing(EventKind.BOUND, 1.0, -1.0, test=lambda s, f: (0.0, 0.0), form=(np.ones(2), 0.0))
    with pytest.raises(ValueError, match="side"):
        ParameterBound(1.0, 0)


def test_the_package_imports_nothing_of_plant_above_it():
    """Oracle: the layering stated in plant/continuation/__init__.py: importing the package in a fresh
    interpreter loads no plant module outside plant.continuation (pure numerics)."""
    import subprocess
    import sys

    code = ("import sys, plant.continuation; print(sorted(m for m in sys.modules if m.startswith('plant')"
            " and m != 'plant' and not m.startswith('plant.continuation')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "[]"
