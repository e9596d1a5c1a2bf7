"""Pseudo-arclength predictor--corrector shared by equilibria and periodic orbits.

Keller's pseudo-arclength continuation (H. B. Keller, 1977; Kuznetsov, *Elements of
Applied Bifurcation Theory*, sec. 10.2): for ``F: R^(N+1) -> R^N`` the branch is
followed by the tangent predictor ``u_pred = u_k + h t_k`` and Newton's method on
``F(u) = 0, <t_k, u - u_k>_W = h``.  The tangent solves ``[J; (W t_prev)^T] t =
[0; 1]``.  ``W`` is a problem-supplied diagonal metric (the L2 norm of the orbit
for cycles, as in AUTO).  The corrector is a chord (Newton--chord) iteration by
default: the Jacobian factorised at the last accepted point is reused and only
re-factorised when the contraction is poor.  Border rows that change between
solves (tangent row, phase condition) are handled by a rank-k Sherman--Morrison--
Woodbury update of one factorisation (:class:`BorderedFactor`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .problem import ContinuationProblem, Linearization

__all__ = [
    "BorderedFactor",
    "Corrected",
    "NewtonSettings",
    "correct",
    "illinois",
    "next_step",
    "predict_correct",
    "rounding_floor",
    "tangent",
]


class BorderedFactor:
    """Solve ``[A; R] z = b`` for many border blocks ``R`` with one factorisation.

    ``factor(R0)`` must return a solver for the square matrix ``[A; R0]``.  For
    other ``R`` the last ``k`` rows change by ``dR = R - R0`` and
    ``[A; R] = M0 + E dR`` is solved by Sherman--Morrison--Woodbury with
    ``Y = M0^{-1} E`` (``k`` extra solves, done once).  If the ``k x k`` capacitance
    matrix is ill-conditioned the matrix is re-factorised with ``R``.
    """

    def __init__(self, factor: Callable[[np.ndarray], Callable[[np.ndarray], np.ndarray]]):
        self._factor = factor
        self._R0: np.ndarray | None = None
        self._solve0: Callable[[np.ndarray], np.ndarray] | None = None
        self._Y: np.ndarray | None = None
        self._last_R: np.ndarray | None = None
        self._last_K: np.ndarray | None = None
        self.n_factor = 0

    def _refactor(self, R: np.ndarray) -> None:
        self._R0 = R.copy()
        self._solve0 = self._factor(self._R0)
        self.n_factor += 1
        k, ntot = R.shape
        E = np.zeros((ntot, k))
        E[ntot - k :, :] = np.eye(k)
        self._Y = np.column_stack([self._solve0(E[:, i]) for i in range(k)])
        self._last_R = None

    def solve(self, rhs: np.ndarray, R: np.ndarray) -> np.ndarray:
        """Solve with border rows ``R`` (shape ``(k, N_total)``)."""
        R = np.atleast_2d(R)
        scale = 1.0 / np.maximum(np.linalg.norm(R, axis=1), np.finfo(float).tiny)
        R = R * scale[:, None]
        rhs = rhs.copy()
        rhs[rhs.size - R.shape[0] :] *= scale
        if self._R0 is None:
            self._refactor(R)
        assert self._solve0 is not None and self._Y is not None and self._R0 is not None
        if np.array_equal(R, self._R0):
            return self._solve0(rhs)
        dR = R - self._R0
        if self._last_R is None or not np.array_equal(R, self._last_R):
            K = np.eye(R.shape[0]) + dR @ self._Y
            if not np.all(np.isfinite(K)) or np.linalg.cond(K) > 1e8:
                self._refactor(R)
                return self._solve0(rhs)
            self._last_R, self._last_K = R.copy(), K
        z0 = self._solve0(rhs)
        assert self._last_K is not None
        return z0 - self._Y @ np.linalg.solve(self._last_K, dR @ z0)


@dataclass(frozen=True)
class NewtonSettings:
    """Corrector settings (validated by the option classes that build them)."""

    max_iter: int = 10
    mode: str = "chord"  # "chord" or "full"
    max_contraction: float = 0.3
    damped: bool = False  # backtrack on the residual norm (for rough initial guesses)


@dataclass
class Corrected:
    """A converged corrector solve."""

    u: np.ndarray
    n_iter: int
    n_linearizations: int
    first_correction: float = 0.0


def correct(
    problem: ContinuationProblem,
    u0: np.ndarray,
    row: np.ndarray,
    c: float,
    lin: Linearization | None,
    settings: NewtonSettings,
) -> Corrected | None:
    """Newton(-chord) on ``F(u) = 0, row . u = c`` from ``u0``; ``None`` on failure."""
    u = u0.copy()
    n_lin = 0
    prev = np.inf
    first = 0.0
    W = problem.metric()
    floored = None
    floor = 0.0  # corrections below this are rounding noise (from the problem's row_scale)
    for it in range(1, settings.max_iter + 1):
        F = problem.residual(u)
        if not np.all(np.isfinite(F)):
            return None
        if lin is None or (settings.mode == "full" and it > 1):
            lin = problem.linearize(u)
            n_lin += 1
        scale = problem.row_scale
        if scale is not None and lin is not floored:
            floor = rounding_floor(lin, scale, row, u)
            floored = lin
        du = lin.solve(-F, row, float(c - row @ u))
        if not np.all(np.isfinite(du)):
            return None
        lam = 1.0
        # a correction already inside the tolerance is taken whole: near the solution the residual is
        # rounding noise, and backtracking on it would damp the step and skip the convergence test
        if settings.damped and not problem.converged(u + du, du, floor):
            lam = _backtrack(problem, u, du, float(np.linalg.norm(F)))
            du = lam * du
        u = u + du
        nrm = float(np.sqrt(np.sum(W * du * du)))
        if it == 1:
            first = nrm
        if lam == 1.0 and problem.converged(u, du, floor):
            return Corrected(u, it, n_lin, first)
        if it > 1 and nrm > settings.max_contraction * prev:
            if nrm > 2.0 * prev and settings.mode == "full":
                return None
            if settings.mode == "chord":
                lin = None  # re-linearise at the current iterate
        prev = nrm
    return None


def _backtrack(problem: ContinuationProblem, u: np.ndarray, du: np.ndarray,
               f_norm: float) -> float:
    """Step factor: halve (at most 6 times) until the residual norm decreases.

    Returns 1 if no halving helps (the plain Newton step is then taken).
    """
    lam = 1.0
    for _ in range(7):
        trial = problem.residual(u + lam * du)
        if np.all(np.isfinite(trial)) and np.linalg.norm(trial) < f_norm:
            return lam
        lam *= 0.5
    return 1.0


ROUNDING_FACTOR = 64.0  # residual noise ~ ROUNDING_FACTOR * eps * sum_j |J_ij| max(|u_j|, 1)
FLOOR_CAP = 1e-7  # never accept a correction above this (relative to max(1, |u|_inf)) as noise


def rounding_floor(lin: Linearization, row_scale: np.ndarray, row: np.ndarray, u: np.ndarray) -> float:
    """The size of a Newton correction that is only rounding noise (inf-norm).

    ``row_scale[i]`` ~ sum_j |J_ij| max(|u_j|, 1) bounds the terms summed in residual row i, so rounding
    leaves noise ~ ROUNDING_FACTOR eps row_scale in it; the floor is the correction that noise causes in
    the bordered system actually solved (border ``row``), with alternating signs (a typical, not a
    worst-case, direction), capped at FLOOR_CAP max(1, |u|). Tolerances tighter than this cannot be met
    however many Newton steps are taken.
    """
    noise = ROUNDING_FACTOR * np.finfo(float).eps * np.asarray(row_scale, dtype=float)
    noise = noise * np.where(np.arange(noise.size) % 2 == 0, 1.0, -1.0)
    z = lin.solve(noise, row, 0.0)
    floor = float(np.max(np.abs(z))) if np.all(np.isfinite(z)) else np.inf
    return min(floor, FLOOR_CAP * max(1.0, float(np.max(np.abs(u)))))


def tangent(
    problem: ContinuationProblem, lin: Linearization, t_prev: np.ndarray
) -> np.ndarray:
    """Unit (in ``W``) tangent, oriented along ``t_prev``."""
    W = problem.metric()
    n_eq = t_prev.size - 1
    z = lin.solve(np.zeros(n_eq), W * t_prev, 1.0)
    z = z / np.sqrt(np.sum(W * z * z))
    if np.sum(W * z * t_prev) < 0:
        z = -z
    return z


def predict_correct(
    problem: ContinuationProblem,
    u: np.ndarray,
    t: np.ndarray,
    lin: Linearization | None,
    h: float,
    h_min: float,
    settings: NewtonSettings,
) -> tuple[Corrected, float] | None:
    """One pseudo-arclength step of size ``h`` from ``u``, halving ``h`` on failure.

    Returns the corrected point and the step actually taken, or ``None`` when the
    step fell below ``h_min``.
    """
    W = problem.metric()
    row = W * t
    base = float(row @ u)
    while abs(h) >= h_min:
        pred = u + h * t
        res = correct(problem, pred, row, base + h, lin, settings)
        if res is None and settings.mode == "chord":
            full = NewtonSettings(settings.max_iter, "full", settings.max_contraction)
            res = correct(problem, pred, row, base + h, None, full)
        if res is not None:
            return res, h
        h *= 0.5
    return None


def next_step(h: float, res: Corrected, *, theta: float, max_iter: int, h_min: float,
              h_max: float) -> float:
    """Step-size update (factor in [1/2, 2]).

    The first Newton correction estimates the predictor error ``~ kappa h^2 / 2``;
    the step is scaled so that ``|du_1| / h`` approaches ``theta`` (about the
    turning angle of the branch per step).  Slow correctors cap the factor.
    """
    ratio = max(res.first_correction / abs(h), 1e-12)
    factor = float(np.clip(np.sqrt(theta / ratio), 0.5, 2.0))
    if res.n_iter > 0.6 * max_iter:
        factor = min(factor, 0.7)
    return float(np.sign(h) * np.clip(abs(h) * factor, h_min, h_max))


def illinois(
    g: Callable[[float], tuple[float, Any] | None],
    s_a: float,
    g_a: float,
    s_b: float,
    g_b: float,
    *,
    tol: float,
    max_iter: int,
) -> tuple[float, float, Any] | None:
    """Root of ``g`` bracketed by ``[s_a, s_b]`` by the Illinois (regula falsi) method.

    ``g(s)`` returns ``(value, data)`` or ``None`` if the point cannot be computed.
    Returns ``(s, value, data)`` at the best point, or ``None`` if nothing worked.
    """
    best: tuple[float, float, Any] | None = None
    side = 0
    last = np.inf
    for _ in range(max_iter):
        s = 0.5 * (s_a + s_b) if g_b == g_a else s_b - g_b * (s_b - s_a) / (g_b - g_a)
        if not (min(s_a, s_b) < s < max(s_a, s_b)):
            s = 0.5 * (s_a + s_b)
        out = g(s)
        if out is None:
            return best
        val, data = out
        if best is None or abs(val) < abs(best[1]):
            best = (s, val, data)
        if val == 0.0 or abs(s_b - s_a) < tol or abs(s - last) < tol:
            return (s, val, data)
        last = s
        if np.sign(val) == np.sign(g_b):
            s_b, g_b = s, val
            if side == -1:
                g_a *= 0.5
            side = -1
        else:
            s_a, g_a = s, val
            if side == 1:
                g_b *= 0.5
            side = 1
        if abs(s_b - s_a) < tol:
            return (s, val, data)
    return best
