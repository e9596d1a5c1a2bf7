"""Pseudo-arclength continuation of equilibria with fold and Hopf detection.

Test functions (Kuznetsov, *Elements of Applied Bifurcation Theory*, sec. 10.2):
a fold (LP) is a sign change of the ``p``-component of the tangent; a Hopf point
(H) is a change of the number of *complex* eigenvalues of ``f_x`` in the open
right half plane together with a change of the total count (so a neutral saddle
or a real pair turning complex is not reported).  Both are located by the
Illinois method on the arclength of the step, the Hopf point on the real part of
the critical complex eigenvalue.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .arclength import (
    BorderedFactor,
    NewtonSettings,
    correct,
    illinois,
    next_step,
    predict_correct,
    tangent,
)
from .options import check_choice, check_int, check_positive

__all__ = [
    "EquilibriumBranch",
    "EquilibriumOptions",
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
    ``special``: located :class:`HopfPoint` / :class:`FoldPoint` in branch order.
    """

    x: np.ndarray
    p: np.ndarray
    eigenvalues: np.ndarray
    stable: np.ndarray
    n_unstable: np.ndarray
    special: list[HopfPoint | FoldPoint] = field(default_factory=list)
    status: str = ""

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


class _EqProblem:
    def __init__(self, f: RHS, jac: Jacobian | None, f_p: RHS | None, n: int,
                 opts: EquilibriumOptions):
        self.f, self.jac, self.f_p, self.n, self.opts = f, jac, f_p, n, opts
        self._W = np.ones(n + 1)
        self._W[-1] = opts.weight_parameter
        self.floor = 0.0  # Newton corrections below this are rounding noise (set by arclength.correct)
        self.row_scale: np.ndarray | None = None  # sum_j |J_ij| max(|u_j|, 1) per residual row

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

    def linearize(self, u: np.ndarray) -> _EqLinearization:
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

    def converged(self, u: np.ndarray, du: np.ndarray) -> bool:
        o = self.opts
        x_tol = o.atol + o.rtol * np.linalg.norm(u[:-1], np.inf) + self.floor
        x_ok = np.linalg.norm(du[:-1], np.inf) <= x_tol
        return bool(x_ok and abs(du[-1]) <= o.atol + o.rtol * abs(u[-1]) + self.floor)


def _is_complex(lam: np.ndarray) -> np.ndarray:
    return np.abs(lam.imag) > 1e-9 * np.maximum(1.0, np.abs(lam))


def _eig_sorted(A: np.ndarray) -> np.ndarray:
    lam = np.linalg.eigvals(A)
    return lam[np.lexsort((-lam.imag, -lam.real))]


def _hopf_pair(lam_a: np.ndarray, lam_b: np.ndarray) -> tuple[complex, complex] | None:
    """The complex eigenvalue (``Im > 0``) crossing the imaginary axis between a and b."""
    ca = lam_a[_is_complex(lam_a) & (lam_a.imag > 0)]
    cb = lam_b[_is_complex(lam_b) & (lam_b.imag > 0)]
    if ca.size == 0 or cb.size == 0:
        return None
    ua, ub = ca[ca.real > 0], cb[cb.real > 0]
    if ub.size > ua.size:
        b = ub[np.argmin(ub.real)]
        a = ca[np.argmin(np.abs(ca - b))]
    elif ua.size > ub.size:
        a = ua[np.argmin(ua.real)]
        b = cb[np.argmin(np.abs(cb - a))]
    else:
        return None
    if a.real * b.real > 0:
        return None
    return complex(a), complex(b)


def _tracked(lam: np.ndarray, target: complex) -> complex | None:
    c = lam[_is_complex(lam) & (lam.imag > 0)]
    if c.size == 0:
        return None
    return complex(c[np.argmin(np.abs(c - target))])


def _hopf_counts(lam: np.ndarray) -> tuple[int, int]:
    return int(np.sum(lam.real > 0)), int(np.sum((lam.real > 0) & _is_complex(lam)))


def _hopf_point(x: np.ndarray, p: float, A: np.ndarray, index: int,
                target: complex) -> HopfPoint:
    lam, V = np.linalg.eig(A)
    cand = np.flatnonzero(_is_complex(lam) & (lam.imag > 0))
    i = cand[np.argmin(np.abs(lam[cand] - target))]
    q = V[:, i] / np.linalg.norm(V[:, i])
    s = np.sum(q * q)
    if abs(s) > 0:
        q = q * np.exp(-0.5j * np.angle(s))
    order = np.lexsort((-lam.imag, -lam.real))
    return HopfPoint(x=x.copy(), p=p, omega=float(lam[i].imag), q=q,
                     eigenvalues=lam[order], index=index)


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
    x0 = np.asarray(x0, dtype=float).ravel()
    n = x0.size
    if p_end == p0:
        raise ValueError("p_end must differ from p0")
    prob = _EqProblem(f, jac, f_p, n, opts)
    newton = NewtonSettings(opts.max_newton, opts.newton)
    full = NewtonSettings(opts.max_newton, "full")
    e_p = np.zeros(n + 1)
    e_p[-1] = 1.0
    direction = float(np.sign(p_end - p0))

    res = correct(prob, np.append(x0, p0), e_p, p0, None, full)
    if res is None:
        raise RuntimeError(f"Newton did not converge to an equilibrium at p0={p0}")
    u = res.u
    lin = prob.linearize(u)
    t = tangent(prob, lin, direction * e_p)
    lam = _eig_sorted(lin.dense_jac())

    xs, ps, eigs = [u[:-1].copy()], [u[-1]], [lam]
    special: list[HopfPoint | FoldPoint] = []
    h = opts.step
    status = "max_steps reached"
    W = prob.metric()

    for _ in range(opts.max_steps):
        out = predict_correct(prob, u, t, lin, h, opts.step_min, newton)
        if out is None:
            status = "step size fell below step_min"
            break
        res, h_used = out
        u_new = res.u
        done = (u_new[-1] - p_end) * direction >= 0
        if done:
            theta = (p_end - u[-1]) / (u_new[-1] - u[-1])
            pred = u + theta * (u_new - u)
            land = correct(prob, pred, e_p, p_end, None, full)
            if land is not None:
                u_new = land.u
        lin_new = prob.linearize(u_new)
        t_new = tangent(prob, lin_new, t)
        lam_new = _eig_sorted(lin_new.dense_jac())
        k = len(ps) - 1
        s_new = float(np.sum(W * t * (u_new - u)))
        row, base = W * t, float(np.sum(W * t * u))

        def point_at(s: float, u=u, row=row, base=base, lin=lin, t=t) -> np.ndarray | None:
            r = correct(prob, u + s * t, row, base + s, lin, newton)
            return None if r is None else r.u

        found: list[tuple[float, HopfPoint | FoldPoint]] = []
        if opts.detect_fold and t[-1] * t_new[-1] < 0:

            def g_fold(s: float, t=t) -> tuple[float, Any] | None:
                us = point_at(s)
                if us is None:
                    return None
                return float(tangent(prob, prob.linearize(us), t)[-1]), us

            loc = illinois(g_fold, 0.0, t[-1], s_new, t_new[-1], tol=opts.locate_tol,
                           max_iter=opts.max_locate_iter)
            if loc is not None:
                us = loc[2]
                A = prob.linearize(us).dense_jac()
                found.append((loc[0], FoldPoint(us[:-1].copy(), float(us[-1]),
                                                _eig_sorted(A), k)))
        ca, cb = _hopf_counts(lam), _hopf_counts(lam_new)
        pair = _hopf_pair(lam, lam_new)
        if opts.detect_hopf and ca[0] != cb[0] and ca[1] != cb[1] and pair is not None:
            la, lb = pair

            def g_hopf(s: float, la=la, lb=lb, s_new=s_new) -> tuple[float, Any] | None:
                us = point_at(s)
                if us is None:
                    return None
                lam_s = np.linalg.eigvals(prob.linearize(us).dense_jac())
                val = _tracked(lam_s, la + (lb - la) * s / s_new)
                return None if val is None else (val.real, (us, val))

            loc = illinois(g_hopf, 0.0, la.real, s_new, lb.real, tol=opts.locate_tol,
                           max_iter=opts.max_locate_iter)
            if loc is not None:
                us, lam_s = loc[2]
                A = prob.linearize(us).dense_jac()
                found.append((loc[0], _hopf_point(us[:-1], float(us[-1]), A, k, lam_s)))
        special.extend(sp_ for _, sp_ in sorted(found, key=lambda item: item[0]))

        xs.append(u_new[:-1].copy())
        ps.append(float(u_new[-1]))
        eigs.append(lam_new)
        u, t, lin, lam = u_new, t_new, lin_new, lam_new
        if done:
            status = "reached p_end"
            break
        h = next_step(h_used, res, theta=opts.step_theta, max_iter=opts.max_newton,
                      h_min=opts.step_min, h_max=opts.step_max)

    E = np.array(eigs)
    return EquilibriumBranch(
        x=np.array(xs), p=np.array(ps), eigenvalues=E,
        stable=np.all(E.real < 0, axis=1), n_unstable=np.sum(E.real > 0, axis=1),
        special=special, status=status,
    )
