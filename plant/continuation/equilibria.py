"""Equilibria of ``dx/dt = f(x, p)`` as a continuation problem, with fold and Hopf detection.

:class:`EquilibriumProblem` is ``F(x, p) = f(x, p) = 0`` (``u = (x, p)``, the Euclidean metric
with weight ``weight_parameter`` on ``p``) for the driver of :mod:`.driver`; its point record
holds the eigenvalues of ``f_x``.  Folds (LP, a sign change of ``dp/ds``) and Hopf points (H,
:mod:`.hopf`) are found by the detectors of :mod:`.detectors` and located by Illinois on the
arclength of the step (Kuznetsov, *Elements of Applied Bifurcation Theory*, sec. 10.2).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .arclength import BorderedFactor, NewtonSettings
from .detectors import FoldDetector, HopfDetector, ParameterBound
from .driver import DriverSettings, follow
from .events import Detector, Event
from .hopf import is_complex, sorted_eigenvalues
from .options import check_choice, check_int, check_positive
from .problem import ContinuationProblem, Start
from .status import EventKind, Status

__all__ = [
    "EquilibriumBranch",
    "EquilibriumOptions",
    "EquilibriumPoint",
    "EquilibriumProblem",
    "FoldPoint",
    "HopfPoint",
    "continue_equilibria",
]

Vector = np.ndarray
RHS = Callable[[np.ndarray, float], np.ndarray]
Jacobian = Callable[[np.ndarray, float], Any]


@dataclass(frozen=True)
class EquilibriumOptions:
    """Options of :func:`continue_equilibria` (steps are in the arclength of ``(x, p)``)."""

    step: float = 0.01
    step_min: float = 1e-8
    step_max: float = 0.1
    max_steps: int = 1000
    rtol: float = 1e-10
    atol: float = 1e-12
    max_newton: int = 10
    newton: str = "full"
    step_theta: float = 0.05
    detect_hopf: bool = True
    detect_fold: bool = True
    locate_tol: float = 1e-11
    max_locate_iter: int = 50
    weight_parameter: float = 1.0
    fd_step: float = 1e-6

    def __post_init__(self) -> None:
        check_positive("step", self.step)
        check_positive("step_min", self.step_min)
        check_positive("step_max", self.step_max)
        if not self.step_min <= self.step <= self.step_max:
            raise ValueError(
                f"step must lie in [step_min, step_max] = [{self.step_min}, {self.step_max}], "
                f"got {self.step}"
            )
        check_int("max_steps", self.max_steps, 1)
        check_positive("rtol", self.rtol)
        check_positive("atol", self.atol)
        check_int("max_newton", self.max_newton, 1)
        check_choice("newton", self.newton, ("full", "chord"))
        check_positive("locate_tol", self.locate_tol)
        check_positive("step_theta", self.step_theta)
        check_int("max_locate_iter", self.max_locate_iter, 1)
        check_positive("weight_parameter", self.weight_parameter)
        check_positive("fd_step", self.fd_step)


@dataclass
class EquilibriumPoint:
    """The record of one equilibrium: ``x``, ``p`` and the eigenvalues of ``f_x`` by decreasing
    real part."""

    x: Vector
    p: float
    eigenvalues: np.ndarray


@dataclass
class HopfPoint:
    """A located Hopf point: ``f_x(x, p) q = i omega q``.

    ``q`` is normalised as in Kuznetsov (``|q| = 1``, ``Re q . Im q = 0``,
    ``|Re q| >= |Im q|``), so the linear cycle is ``x + eps Re(q e^{i omega t})``.
    ``index`` is the branch point after which it was found.
    """

    x: Vector
    p: float
    omega: float
    q: np.ndarray
    eigenvalues: np.ndarray
    index: int
    kind: str = "H"

    @property
    def period(self) -> float:
        """Period ``2 pi / omega`` of the emerging cycle."""
        return 2.0 * np.pi / self.omega


@dataclass
class FoldPoint:
    """A located fold (limit point) of equilibria."""

    x: Vector
    p: float
    eigenvalues: np.ndarray
    index: int
    kind: str = "LP"


@dataclass
class EquilibriumBranch:
    """Result of :func:`continue_equilibria`.

    ``x[k]``, ``p[k]``: the points; ``eigenvalues[k]``: the eigenvalues of
    ``f_x`` sorted by decreasing real part; ``stable[k]``: all real parts < 0;
    ``special``: located :class:`HopfPoint` / :class:`FoldPoint` in branch order;
    ``status``: why it ended (at ``p_end``: :attr:`Status.UPPER_BOUND` or
    :attr:`Status.LOWER_BOUND`); ``message``: that in words.
    """

    x: np.ndarray
    p: np.ndarray
    eigenvalues: np.ndarray
    stable: np.ndarray
    n_unstable: np.ndarray
    special: list[HopfPoint | FoldPoint] = field(default_factory=list)
    status: Status = Status.MAX_STEPS
    message: str = ""

    @property
    def hopf_points(self) -> list[HopfPoint]:
        """The located Hopf points."""
        return [s for s in self.special if isinstance(s, HopfPoint)]

    @property
    def folds(self) -> list[FoldPoint]:
        """The located folds."""
        return [s for s in self.special if isinstance(s, FoldPoint)]


class _EqLinearization:
    """``J = [f_x, f_p]`` with bordered solves."""

    def __init__(self, A: Any, fp: np.ndarray):
        self.A = A
        n = fp.size
        if sp.issparse(A):
            J = sp.hstack([sp.csr_matrix(A), sp.csr_matrix(fp.reshape(n, 1))]).tocsr()

            def factor(R: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
                lu = spla.splu(sp.vstack([J, sp.csr_matrix(R)]).tocsc())
                return lu.solve
        else:
            J = np.column_stack([np.asarray(A, dtype=float), fp])

            def factor(R: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
                lu = sla.lu_factor(np.vstack([J, R]), check_finite=False)
                return lambda b: sla.lu_solve(lu, b, check_finite=False)

        self._bf = BorderedFactor(factor)

    def solve(self, rhs: np.ndarray, row: np.ndarray, rhs_row: float) -> np.ndarray:
        return self._bf.solve(np.append(rhs, rhs_row), row.reshape(1, -1))

    def dense_jac(self) -> np.ndarray:
        return self.A.toarray() if sp.issparse(self.A) else np.asarray(self.A, dtype=float)


class EquilibriumProblem(ContinuationProblem[EquilibriumPoint]):
    """``f(x, p) = 0`` in ``u = (x, p)``; the first point is ``x0`` corrected at ``p = p0``.

    Jacobian structure: ``[f_x, f_p]`` dense (LU) or scipy.sparse (SuperLU), ``f_x`` from ``jac``
    or forward differences, ``f_p`` from ``f_p`` or central differences.  Metric: 1 on ``x``,
    ``weight_parameter`` on ``p``.  Point record: :class:`EquilibriumPoint` with the eigenvalues of
    ``f_x``.
    """

    def __init__(self, f: RHS, jac: Jacobian | None, x0: np.ndarray, p0: float, direction: float,
                 *, f_p: RHS | None = None, options: EquilibriumOptions | None = None):
        super().__init__()
        self.opts = opts = options or EquilibriumOptions()
        self.f, self.jac, self.f_p = f, jac, f_p
        self.x0, self.p0, self.direction = np.asarray(x0, dtype=float).ravel(), float(p0), direction
        self.n = self.x0.size
        self._W = np.ones(self.n + 1)
        self._W[-1] = opts.weight_parameter

    def residual(self, u: np.ndarray) -> np.ndarray:
        return np.asarray(self.f(u[:-1], float(u[-1])), dtype=float)

    def _fd_jac(self, x: np.ndarray, p: float) -> np.ndarray:
        f0 = self.f(x, p)
        A = np.empty((self.n, self.n))
        for i in range(self.n):
            d = self.opts.fd_step * max(1.0, abs(x[i]))
            xp = x.copy()
            xp[i] += d
            A[:, i] = (np.asarray(self.f(xp, p)) - f0) / d
        return A

    def _linearize(self, u: np.ndarray) -> _EqLinearization:
        x, p = u[:-1], float(u[-1])
        A = self.jac(x, p) if self.jac is not None else self._fd_jac(x, p)
        if self.f_p is not None:
            fp = np.asarray(self.f_p(x, p), dtype=float)
        else:
            d = self.opts.fd_step * max(1.0, abs(p))
            fp = (np.asarray(self.f(x, p + d)) - np.asarray(self.f(x, p - d))) / (2 * d)
        self.row_scale = abs(A) @ np.maximum(np.abs(x), 1.0)
        return _EqLinearization(A, fp)

    def metric(self) -> np.ndarray:
        return self._W

    def converged(self, u: np.ndarray, du: np.ndarray, floor: float) -> bool:
        o = self.opts
        x_tol = o.atol + o.rtol * np.linalg.norm(u[:-1], np.inf) + floor
        x_ok = np.linalg.norm(du[:-1], np.inf) <= x_tol
        return bool(x_ok and abs(du[-1]) <= o.atol + o.rtol * abs(u[-1]) + floor)

    def start(self) -> Start:
        e_p = np.zeros(self.n + 1)
        e_p[-1] = 1.0
        return Start(np.append(self.x0, self.p0), e_p, self.p0, self.direction * e_p,
                     f"Newton did not converge to an equilibrium at p0={self.p0}")

    def point(self, u: np.ndarray, lin: _EqLinearization) -> EquilibriumPoint:
        return EquilibriumPoint(u[:-1].copy(), float(u[-1]), sorted_eigenvalues(lin.dense_jac()))


def _hopf_point(x: np.ndarray, p: float, A: np.ndarray, index: int,
                target: complex) -> HopfPoint:
    lam, V = np.linalg.eig(A)
    cand = np.flatnonzero(is_complex(lam) & (lam.imag > 0))
    i = cand[np.argmin(np.abs(lam[cand] - target))]
    q = V[:, i] / np.linalg.norm(V[:, i])
    s = np.sum(q * q)
    if abs(s) > 0:
        q = q * np.exp(-0.5j * np.angle(s))
    order = np.lexsort((-lam.imag, -lam.real))
    return HopfPoint(x=x.copy(), p=p, omega=float(lam[i].imag), q=q,
                     eigenvalues=lam[order], index=index)


def _special(ev: Event[EquilibriumPoint]) -> HopfPoint | FoldPoint:
    pt = ev.point
    if ev.kind is EventKind.H:
        lin = ev.sample.lin
        assert isinstance(lin, _EqLinearization)
        return _hopf_point(pt.x, pt.p, lin.dense_jac(), ev.index, ev.critical)
    return FoldPoint(pt.x.copy(), pt.p, pt.eigenvalues, ev.index)


def continue_equilibria(
    f: RHS,
    jac: Jacobian | None,
    x0: np.ndarray,
    p0: float,
    p_end: float,
    *,
    f_p: RHS | None = None,
    options: EquilibriumOptions | None = None,
) -> EquilibriumBranch:
    """Continue equilibria of ``dx/dt = f(x, p)`` from ``(x0, p0)`` towards ``p_end``.

    ``jac(x, p)`` returns ``f_x`` as a dense array or a scipy.sparse matrix
    (``None``: forward differences).  ``f_p(x, p)`` is ``df/dp`` (default: central
    differences).  ``x0`` is first corrected at ``p = p0``.  The branch ends at
    ``p = p_end`` exactly (or at ``max_steps`` / a failed step); Hopf points and
    folds found on the way are located and returned in ``special``.
    """
    opts = options or EquilibriumOptions()
    if p_end == p0:
        raise ValueError("p_end must differ from p0")
    direction = float(np.sign(p_end - p0))
    prob = EquilibriumProblem(f, jac, x0, p0, direction, f_p=f_p, options=opts)
    settings = DriverSettings(
        step=opts.step, step_min=opts.step_min, step_max=opts.step_max, max_steps=opts.max_steps,
        step_theta=opts.step_theta, newton=NewtonSettings(opts.max_newton, opts.newton),
        anchored=NewtonSettings(opts.max_newton, "full"), locate_tol=opts.locate_tol,
        max_locate_iter=opts.max_locate_iter)
    detectors: list[Detector] = [ParameterBound(p_end, int(direction), label="p_end")]
    if opts.detect_fold:
        detectors.append(FoldDetector())
    if opts.detect_hopf:
        detectors.append(HopfDetector())
    br = follow(prob, settings, detectors=detectors)
    E = np.array([q.eigenvalues for q in br.points])
    return EquilibriumBranch(
        x=np.array([q.x for q in br.points]), p=np.array(br.p), eigenvalues=E,
        stable=np.all(E.real < 0, axis=1), n_unstable=np.sum(E.real > 0, axis=1),
        special=[_special(ev) for ev in br.events if ev.located], status=br.status,
        message=br.message,
    )
