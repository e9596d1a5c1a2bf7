"""Continuation of periodic orbits by orthogonal collocation (AUTO / MATCONT method).

Unknowns ``u = (x(t_g) at all nodes, T, p)``.  Equations: Gauss--Legendre
collocation of ``x' = T f(x, p)`` on the mesh (:mod:`.collocation`), periodicity
``x(0) = x(1)`` and the integral phase condition ``int_0^1 <x - x_ref, x_ref'> = 0``
(``x_ref``: the previous point).  The branch is followed by pseudo-arclength in the
L2 metric of the orbit plus ``T`` and ``p`` (:mod:`.arclength`).  Newton systems
are solved either by *condensation of parameters* (local dense LU per interval,
then a sparse block-bidiagonal system in the mesh values; Doedel's method, fast for
dense ``f_x``) or by one sparse LU (scipy ``splu``) of the whole collocation
Jacobian (for sparse ``f_x`` and large ``n``).  Floquet multipliers come from the
same interval elimination (:mod:`.floquet`).

References: E. Doedel, AUTO-07P manual; Doedel, Keller & Kernevez, Int. J. Bif.
Chaos 1 (1991) 493 & 745; Yu. A. Kuznetsov, *Elements of Applied Bifurcation
Theory*, 3rd ed., sec. 10.3 (Hopf switch, phase condition, test functions);
A. Dhooge, W. Govaerts, Yu. A. Kuznetsov, MATCONT, ACM TOMS 29 (2003) 141.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.interpolate import CubicSpline

from . import floquet as fl
from ._blas import limit_blas_threads
from .arclength import (
    BorderedFactor,
    NewtonSettings,
    correct,
    illinois,
    next_step,
    predict_correct,
    tangent,
)
from .collocation import MAX_NCOL, Collocation, adapt_mesh, uniform_mesh
from .cyclic import CyclicReduction
from .equilibria import HopfPoint
from .kinematic import KinematicIntervals, kinematic_coupling
from .options import check_choice, check_int, check_nonneg, check_positive

__all__ = [
    "CycleSeed",
    "PeriodicBranch",
    "PeriodicOptions",
    "PeriodicOrbit",
    "PeriodicPoint",
    "PeriodicSpecialPoint",
    "continue_periodic_orbits",
    "refine_periodic_orbit",
]

RHS = Callable[[np.ndarray, float], np.ndarray]
Jacobian = Callable[[np.ndarray, float], Any]
BatchRHS = Callable[[np.ndarray, float], np.ndarray]
BatchJacobian = Callable[[np.ndarray, float], Any]
Callback = Callable[["PeriodicPoint"], bool | None]

_DETECTABLE = ("LP", "PD", "NS", "BP")
_getrf = sla.get_lapack_funcs("getrf", dtype=np.float64)
_getrs = sla.get_lapack_funcs("getrs", dtype=np.float64)


# ----------------------------------------------------------------------------- data
@dataclass(frozen=True)
class CycleSeed:
    """An explicit initial cycle (e.g. a predicted limit cycle).

    ``t``: increasing sample times covering one period (``t[-1] - t[0] <= period``;
    a last sample at ``t[0] + period`` is dropped as the repeat of the first);
    ``x``: states, shape ``(n, len(t))`` (the layout of ``solve_ivp``'s ``sol.y``);
    ``period``: the period ``T``; ``p``: the parameter value.  The samples are
    interpolated by a periodic cubic spline onto the collocation mesh and then
    corrected by Newton at fixed ``p``, so they need not be exact or uniform.
    """

    t: np.ndarray
    x: np.ndarray
    period: float
    p: float


@dataclass
class PeriodicOrbit:
    """A collocated periodic orbit: the piecewise polynomial on ``mesh`` (in [0, 1]).

    ``nodes[g]`` is ``x`` at normalised time ``node_times[g]`` (``ntst*ncol + 1``
    nodes, the last one repeats the first).  Call it with physical times.
    """

    mesh: np.ndarray
    ncol: int
    nodes: np.ndarray
    period: float
    p: float

    @property
    def n(self) -> int:
        """State dimension."""
        return int(self.nodes.shape[1])

    @property
    def ntst(self) -> int:
        """Number of mesh intervals."""
        return int(self.mesh.size - 1)

    def _coll(self) -> Collocation:
        return Collocation(self.ntst, self.ncol)

    @property
    def node_times(self) -> np.ndarray:
        """Physical times of the nodes, ``(ntst*ncol + 1,)``."""
        return self._coll().node_times(self.mesh) * self.period

    def __call__(self, t: np.ndarray | float) -> np.ndarray:
        """``x(t)`` at physical times ``t`` (mod the period), shape ``(n, len(t))``."""
        tau = np.atleast_1d(np.asarray(t, dtype=float)) / self.period
        return self._coll().evaluate(self.mesh, self.nodes, tau).T

    def sample(self, num: int = 200) -> tuple[np.ndarray, np.ndarray]:
        """``num`` uniform times in ``[0, T)`` and the states there, ``(n, num)``."""
        t = np.arange(num) * (self.period / num)
        return t, self(t)

    @property
    def mean(self) -> np.ndarray:
        """Time average of ``x``."""
        w = self._coll().node_weights(self.mesh)
        return w @ self.nodes

    @property
    def amplitude(self) -> float:
        """``max_t |x(t) - mean|_2`` over the nodes (the radius for a circle)."""
        return float(np.max(np.linalg.norm(self.nodes - self.mean, axis=1)))

    def to_seed(self) -> CycleSeed:
        """This orbit as a :class:`CycleSeed` (node samples)."""
        return CycleSeed(self.node_times[:-1], self.nodes[:-1].T, self.period, self.p)


@dataclass
class PeriodicPoint:
    """A point of a periodic branch.

    ``multipliers``: Floquet multipliers by decreasing modulus (all ``n``, or the
    ``k`` largest when ``options.floquet = k``, empty for ``'none'``);
    ``trivial``: the one closest to 1; ``max_multiplier``: the largest modulus of
    the others (``nan`` if not computed); ``stable``: ``max_multiplier < 1``.
    ``orbit`` is ``None`` for intermediate points when ``store_orbits=False``.
    """

    p: float
    period: float
    amplitude: float
    multipliers: np.ndarray
    trivial: complex
    max_multiplier: float
    stable: bool
    orbit: PeriodicOrbit | None


@dataclass
class PeriodicSpecialPoint:
    """A located bifurcation of cycles: ``kind`` in ``'LP'``, ``'PD'``, ``'NS'``, ``'BP'``.

    ``index``: the branch point after which it lies; ``located``: whether the
    locator converged (otherwise the nearest evaluated point is reported).
    """

    kind: str
    p: float
    period: float
    orbit: PeriodicOrbit
    multipliers: np.ndarray
    index: int
    located: bool = True


@dataclass
class PeriodicBranch:
    """Result of :func:`continue_periodic_orbits`.

    ``points``: the cycles in branch order; ``special``: located bifurcations;
    ``status``: why the continuation stopped; ``n_linearizations``: Jacobian
    evaluations + factorisations used (the dominant cost).
    """

    points: list[PeriodicPoint]
    special: list[PeriodicSpecialPoint] = field(default_factory=list)
    status: str = ""
    n_linearizations: int = 0

    @property
    def p(self) -> np.ndarray:
        """Parameter values."""
        return np.array([q.p for q in self.points])

    @property
    def period(self) -> np.ndarray:
        """Periods."""
        return np.array([q.period for q in self.points])

    @property
    def amplitude(self) -> np.ndarray:
        """Amplitudes (:attr:`PeriodicOrbit.amplitude`)."""
        return np.array([q.amplitude for q in self.points])

    @property
    def max_multiplier(self) -> np.ndarray:
        """Largest nontrivial multiplier modulus per point."""
        return np.array([q.max_multiplier for q in self.points])

    @property
    def stable(self) -> np.ndarray:
        """Stability per point."""
        return np.array([q.stable for q in self.points])

    def orbit(self, k: int) -> PeriodicOrbit:
        """The orbit of point ``k`` (raises if it was not stored)."""
        o = self.points[k].orbit
        if o is None:
            raise ValueError(f"orbit {k} was not stored (store_orbits=False)")
        return o

    def evaluate(self, k: int, num: int = 200) -> tuple[np.ndarray, np.ndarray]:
        """Orbit ``k`` at ``num`` uniform times in ``[0, T)``: ``(t, x)`` with ``x (n, num)``."""
        return self.orbit(k).sample(num)

    def of_kind(self, kind: str) -> list[PeriodicSpecialPoint]:
        """Special points of one kind."""
        return [s for s in self.special if s.kind == kind]


@dataclass(frozen=True)
class PeriodicOptions:
    """Options of :func:`continue_periodic_orbits` and :func:`refine_periodic_orbit`.

    Steps are pseudo-arclengths in the norm ``sqrt(|x|_L2^2 + wT T^2 + wp p^2)``.
    ``hopf_amplitude``: size of the first cycle of a Hopf switch (default
    ``1e-3 * max(1, |x_H|_inf)``; set it to the scale of the states).
    ``floquet``: ``'all'``, ``'none'`` or ``k`` (ARPACK, ``k`` largest).
    ``linear_solver``: ``'condensed'`` (dense ``f_x``), ``'sparse'`` (one ``splu``)
    or ``'auto'`` (condensed for dense Jacobians, sparse for sparse ones).
    ``blas_threads``: OpenBLAS threads for the calling thread during the call
    (thread-local, restored afterwards; ``None`` leaves BLAS alone).  The default 1
    is much faster for the small collocation blocks.
    ``n_kinematic``: for a mechanical system ``x = (q, v)`` whose first ``n_kinematic`` equations
    are ``q' = K v`` with ``K`` constant, the condensed solver eliminates the position unknowns of
    every interval in closed form before the dense LUs (:mod:`.kinematic`; the same solution, about
    8x less LU work for ``n_kinematic = n/2``).  The structure is checked on every Jacobian.
    ``0``: a general system.
    """

    ntst: int = 40
    ncol: int = 4
    step: float = 0.05
    step_min: float = 1e-7
    step_max: float = 0.5
    max_steps: int = 100
    p_min: float = -np.inf
    p_max: float = np.inf
    max_amplitude: float = np.inf
    direction: int = 1
    hopf_amplitude: float | None = None
    rtol: float = 1e-9
    atol: float = 1e-12
    max_newton: int = 12
    newton: str = "chord"
    step_theta: float = 0.05
    adapt_every: int = 3
    floquet: str | int = "all"
    detect: tuple[str, ...] = ("LP", "PD", "NS")
    locate_tol: float = 1e-9
    max_locate_iter: int = 30
    weight_period: float = 1.0
    weight_parameter: float = 1.0
    linear_solver: str = "auto"
    store_orbits: bool = True
    fd_step: float = 1e-7
    blas_threads: int | None = 1
    n_kinematic: int = 0

    def __post_init__(self) -> None:
        check_int("ntst", self.ntst, 2)
        check_int("ncol", self.ncol, 1, MAX_NCOL)
        for name in ("step", "step_min", "step_max", "rtol", "atol", "locate_tol", "step_theta",
                     "weight_period", "weight_parameter", "fd_step"):
            check_positive(name, getattr(self, name))
        if not self.step_min <= self.step <= self.step_max:
            raise ValueError(
                f"step must lie in [step_min, step_max] = [{self.step_min}, {self.step_max}], "
                f"got {self.step}"
            )
        check_int("max_steps", self.max_steps, 0)
        if not self.p_min < self.p_max:
            raise ValueError(f"p_min must be < p_max, got [{self.p_min}, {self.p_max}]")
        check_choice("direction", self.direction, (1, -1))
        if self.hopf_amplitude is not None:
            check_positive("hopf_amplitude", self.hopf_amplitude)
        check_int("max_newton", self.max_newton, 1)
        check_choice("newton", self.newton, ("chord", "full"))
        check_int("adapt_every", self.adapt_every, 0)
        if not (self.floquet in ("all", "none") or (
                isinstance(self.floquet, int) and not isinstance(self.floquet, bool)
                and self.floquet >= 1)):
            raise ValueError(
                f"floquet must be 'all', 'none' or an integer >= 1, got {self.floquet!r}")
        for d in self.detect:
            check_choice("detect entries", d, _DETECTABLE)
        check_int("max_locate_iter", self.max_locate_iter, 1)
        check_choice("linear_solver", self.linear_solver, ("auto", "condensed", "sparse"))
        if self.blas_threads is not None:
            check_int("blas_threads", self.blas_threads, 1)
        check_int("n_kinematic", self.n_kinematic, 0)
        check_nonneg("max_amplitude", self.max_amplitude)
        if self.max_amplitude == 0:
            raise ValueError("max_amplitude must be > 0 (inf: no bound)")


# ------------------------------------------------------------- model evaluation
def _batch_f(f: RHS, f_batch: BatchRHS | None) -> BatchRHS:
    if f_batch is not None:
        return f_batch

    def fb(X: np.ndarray, p: float) -> np.ndarray:
        return np.column_stack([np.asarray(f(X[:, i], p), dtype=float)
                                for i in range(X.shape[1])])

    return fb


def _batch_jac(jac: Jacobian | None, jac_batch: BatchJacobian | None, fb: BatchRHS,
               fd_step: float) -> BatchJacobian:
    if jac_batch is not None:
        return jac_batch
    if jac is not None:

        def jb(X: np.ndarray, p: float) -> Any:
            mats = [jac(X[:, i], p) for i in range(X.shape[1])]
            if any(sp.issparse(a) for a in mats):
                return [sp.csr_matrix(a) for a in mats]
            return np.array(mats, dtype=float)

        return jb

    def jb_fd(X: np.ndarray, p: float) -> np.ndarray:
        n, M = X.shape
        F0 = fb(X, p)
        A = np.empty((M, n, n))
        for c in range(n):
            d = fd_step * np.maximum(1.0, np.abs(X[c]))
            Xp = X.copy()
            Xp[c] += d
            A[:, :, c] = ((fb(Xp, p) - F0) / d).T
        return A

    return jb_fd


def _as_blockdiag(A: Any, M: int, n: int) -> sp.coo_matrix:
    """Normalise a batch of sparse Jacobians to one block-diagonal COO matrix."""
    if sp.issparse(A):
        if A.shape != (M * n, M * n):
            raise ValueError(f"sparse jac_batch must be block diagonal of shape {(M * n,) * 2}")
        return A.tocoo()
    return sp.block_diag([sp.csr_matrix(a) for a in A], format="coo")


# ------------------------------------------------------------- linearizations
class _CondensedLin:
    """Collocation Jacobian with the interior nodes eliminated per interval.

    ``local_solve(rc)``: ``Cz_j^{-1} rc_j`` for every interval ``j`` (``Cz``: the interval block
    acting on nodes ``1..m``); ``S = Cz^{-1} C0`` and ``e = Cz^{-1} E`` (Doedel's condensation).
    The remaining system in the mesh values is solved by :class:`CyclicReduction`.
    """

    def __init__(self, prob: _PeriodicProblem, local_solve: Callable[[np.ndarray], np.ndarray],
                 S: np.ndarray, e: np.ndarray):
        self.prob, self._local_solve, self.S, self.e = prob, local_solve, S, e
        self._bf = BorderedFactor(self._factor)

    def _factor(self, R: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
        pr = self.prob
        N, m, n = pr.coll.ntst, pr.coll.ncol, pr.n
        G = pr.coll.n_nodes
        nr = R.shape[0]
        S, e = self.S, self.e
        mi = (m - 1) * n
        Rn = R[:, : G * n].reshape(nr, G, n)
        Rb = R[:, G * n :]
        Rint = Rn[:, : N * m].reshape(nr, N, m, n)[:, :, 1:, :].reshape(nr, N, mi)
        Rint = Rint.transpose(1, 0, 2)  # (N, nr, mi)
        cy = Rn[:, pr.mesh_nodes, :].copy()  # (nr, N+1, n)
        cy[:, :N, :] -= np.einsum("jrz,jzn->rjn", Rint, S[:, :mi, :])
        cb = Rb - np.einsum("jrz,jzb->rb", Rint, e[:, :mi, :])
        eye = np.broadcast_to(np.eye(n), (N, n, n))
        cr = CyclicReduction(S[:, mi:, :], eye, e[:, mi:, :], cy, cb)

        def solve(b: np.ndarray) -> np.ndarray:
            rc = b[: N * m * n].reshape(N, m * n)
            q = self._local_solve(rc)
            rr = b[N * m * n + n :] - np.einsum("jrz,jz->r", Rint, q[:, :mi])
            y, bb = cr.solve(q[:, mi:], b[N * m * n : N * m * n + n], rr)
            z = q - np.einsum("jzn,jn->jz", S, y[:N]) - e @ bb
            X = np.empty((G, n))
            X[pr.mesh_nodes] = y
            X[: N * m].reshape(N, m, n)[:, 1:, :] = z[:, :mi].reshape(N, m - 1, n)
            return np.concatenate([X.ravel(), bb])

        return solve

    def solve(self, rhs: np.ndarray, row: np.ndarray, rhs_row: float) -> np.ndarray:
        R = np.vstack([self.prob.phase_row, row])
        return self._bf.solve(np.append(rhs, rhs_row), R)

    def transfer_matrices(self) -> np.ndarray:
        n, m = self.prob.n, self.prob.coll.ncol
        return -self.S[:, (m - 1) * n :, :]

    def multipliers(self, mode: str | int) -> np.ndarray:
        G = self.transfer_matrices()
        if mode == "all":
            return fl.multipliers_dense(G)

        def apply(v: np.ndarray) -> np.ndarray:
            for Gj in G:
                v = Gj @ v
            return v

        return fl.multipliers_arpack(apply, self.prob.n, int(mode))


class _SparseLin:
    """Collocation Jacobian factorised as one sparse matrix (scipy ``splu``)."""

    def __init__(self, prob: _PeriodicProblem, J: sp.csr_matrix):
        self.prob, self.J = prob, J
        self._bf = BorderedFactor(self._factor)

    def _factor(self, R: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
        K = sp.vstack([self.J, sp.csr_matrix(R)], format="csc")
        # minimum degree on A^T + A: ~100x less fill than COLAMD on this bordered structure
        return spla.splu(K, permc_spec="MMD_AT_PLUS_A").solve

    def solve(self, rhs: np.ndarray, row: np.ndarray, rhs_row: float) -> np.ndarray:
        R = np.vstack([self.prob.phase_row, row])
        return self._bf.solve(np.append(rhs, rhs_row), R)

    def _local(self) -> list[tuple[Any, sp.csc_matrix]]:
        pr = self.prob
        m, n = pr.coll.ncol, pr.n
        out = []
        for j in range(pr.coll.ntst):
            blk = self.J[j * m * n : (j + 1) * m * n].tocsc()
            c0 = blk[:, j * m * n : (j * m + 1) * n]
            cz = blk[:, (j * m + 1) * n : (j * m + m + 1) * n]
            out.append((spla.splu(cz, permc_spec="MMD_AT_PLUS_A"), c0))
        return out

    def multipliers(self, mode: str | int) -> np.ndarray:
        n, m = self.prob.n, self.prob.coll.ncol
        loc = self._local()
        if mode == "all":
            G = np.array([-lu.solve(c0.toarray())[(m - 1) * n :] for lu, c0 in loc])
            return fl.multipliers_dense(G)

        def apply(v: np.ndarray) -> np.ndarray:
            for lu, c0 in loc:
                v = -lu.solve(c0 @ v)[(m - 1) * n :]
            return v

        return fl.multipliers_arpack(apply, n, int(mode))


# ------------------------------------------------------------------- problem
class _PeriodicProblem:
    """The collocation boundary-value problem ``F(u) = 0`` for a continuation step."""

    def __init__(self, fb: BatchRHS, jb: BatchJacobian, n: int, coll: Collocation,
                 mesh: np.ndarray, opts: PeriodicOptions):
        self.fb, self.jb, self.n, self.coll, self.opts = fb, jb, n, coll, opts
        self.G = coll.n_nodes
        self.mesh_nodes = np.arange(coll.ntst + 1) * coll.ncol
        self._reduced: dict[int, tuple[np.ndarray, np.ndarray, int]] = {}
        self._sparse_pattern: tuple[np.ndarray, np.ndarray] | None = None
        self.n_linearizations = 0
        self.floor = 0.0  # Newton corrections below this are rounding noise (set by arclength.correct)
        self.row_scale: np.ndarray | None = None  # bound on the terms of each residual row
        self.set_mesh(mesh)
        self.phase_row = np.zeros(self.G * n + 2)
        self.X_ref = np.zeros((self.G, n))

    # -- layout
    def unpack(self, u: np.ndarray) -> tuple[np.ndarray, float, float]:
        return u[:-2].reshape(self.G, self.n), float(u[-2]), float(u[-1])

    @staticmethod
    def pack(X: np.ndarray, T: float, p: float) -> np.ndarray:
        return np.concatenate([X.ravel(), [T, p]])

    def set_mesh(self, mesh: np.ndarray) -> None:
        self.mesh = np.asarray(mesh, dtype=float)
        self.h = np.diff(self.mesh)
        self.node_w = self.coll.node_weights(self.mesh)
        o = self.opts
        self._W = np.concatenate([np.repeat(self.node_w, self.n),
                                  [o.weight_period, o.weight_parameter]])

    def set_reference(self, u: np.ndarray) -> None:
        """Phase condition relative to the orbit of ``u``."""
        X, _, _ = self.unpack(u)
        self.X_ref = X.copy()
        _, eta = self.coll.at_gauss(X)  # d/ds at Gauss points, (N, m, n)
        contrib = np.einsum("k,ki,jkn->jin", self.coll.gauss_w, self.coll.L, eta)
        c = np.zeros((self.G, self.n))
        np.add.at(c, self.coll.idx, contrib)
        self.phase_row = np.concatenate([c.ravel(), [0.0, 0.0]])

    def metric(self) -> np.ndarray:
        return self._W

    def converged(self, u: np.ndarray, du: np.ndarray) -> bool:
        o = self.opts
        w = self.node_w
        X, dX = u[:-2].reshape(self.G, self.n), du[:-2].reshape(self.G, self.n)
        nx = np.sqrt(w @ np.sum(X * X, axis=1))
        ndx = np.sqrt(w @ np.sum(dX * dX, axis=1))
        fl_ = self.floor
        return bool(ndx <= o.atol + o.rtol * nx + fl_
                    and abs(du[-2]) <= o.atol + o.rtol * abs(u[-2]) + fl_
                    and abs(du[-1]) <= o.atol + o.rtol * abs(u[-1]) + fl_)

    # -- residual
    def _eval_f(self, xi: np.ndarray, p: float) -> np.ndarray:
        N, m, n = xi.shape
        F = np.asarray(self.fb(xi.reshape(N * m, n).T, p), dtype=float)
        return F.T.reshape(N, m, n)

    def residual(self, u: np.ndarray) -> np.ndarray:
        X, T, p = self.unpack(u)
        xi, dxi = self.coll.at_gauss(X)
        F = self._eval_f(xi, p)
        R = dxi - (self.h * T)[:, None, None] * F
        phase = self.phase_row[:-2] @ (X - self.X_ref).ravel()
        return np.concatenate([R.ravel(), X[0] - X[-1], [phase]])

    # -- Jacobian
    def linearize(self, u: np.ndarray) -> _CondensedLin | _SparseLin:
        self.n_linearizations += 1
        X, T, p = self.unpack(u)
        coll, n = self.coll, self.n
        N, m = coll.ntst, coll.ncol
        M = N * m
        xi, _ = coll.at_gauss(X)
        F = self._eval_f(xi, p)
        d = self.opts.fd_step * max(1.0, abs(p))
        Fp = (self._eval_f(xi, p + d) - self._eval_f(xi, p - d)) / (2 * d)
        hT = self.h * T
        Eb = np.stack([-self.h[:, None, None] * F, -hT[:, None, None] * Fp], axis=-1)
        Eb = Eb.reshape(N, m * n, 2)
        A = self.jb(xi.reshape(M, n).T, p)
        kind = self.opts.linear_solver
        dense = not (sp.issparse(A) or isinstance(A, list | tuple))
        if kind == "condensed" or (kind == "auto" and dense):
            if not dense:
                A = np.array([a.toarray() if sp.issparse(a) else a for a in A]) \
                    if isinstance(A, list | tuple) else _blocks_from_blockdiag(A, M, n)
            A = np.asarray(A, dtype=float).reshape(N, m, n, n)
            lin = self._condensed(A, hT, Eb)
            scale = np.einsum("jkab,jkb->jka", np.abs(A), np.maximum(np.abs(xi), 1.0))
        else:
            lin = self._sparse(A, hT, Eb, dense)
            C = _as_blockdiag(A, M, n)
            scale = (abs(C) @ np.maximum(np.abs(xi.reshape(M * n)), 1.0)).reshape(N, m, n)
        # rows of x' - hT f: the derivative part sums |D| |X|, the f part hT |f_x| |x|
        xmax = np.maximum(np.abs(X[coll.idx]).max(axis=1), 1.0)  # (N, n)
        dsum = np.abs(coll.D).sum(axis=1)  # (m,)
        rows = hT[:, None, None] * scale + dsum[None, :, None] * xmax[:, None, :]
        per = np.abs(X[0]) + np.abs(X[-1])
        self.row_scale = np.concatenate([rows.ravel(), per, [1.0]])
        return lin

    def _condensed(self, A: np.ndarray, hT: np.ndarray, Eb: np.ndarray) -> _CondensedLin:
        coll, n = self.coll, self.n
        N, m = coll.ntst, coll.ncol
        nq = self.opts.n_kinematic
        if nq:
            K = kinematic_coupling(A, nq)
            if K is None:
                raise ValueError(f"n_kinematic={nq}: the Jacobian's first {nq} rows are not [0, K] "
                                 "with K constant (q' = K v)")
            # node-0 columns C0 (k, a; b) = D[k,0] delta_ab - hT L[k,0] A_k[a,b]
            C0 = -(hT[:, None, None, None] * coll.L[None, :, 0, None, None]) * A
            C0 += coll.D[:, 0, None, None] * np.eye(n)[None]
            ki = KinematicIntervals(coll.D, coll.L, A, hT, nq, K)
            sol = ki.solve(np.concatenate([C0.reshape(N, m * n, n), Eb], axis=2))
            return _CondensedLin(self, ki.solve, sol[:, :, :n], sol[:, :, n:])
        # block (k, a; i, b) of interval j: D[k,i] delta_ab - h_j T L[k,i] A_jk[a,b]
        Bl = np.multiply(A[:, :, :, None, :],
                         -(hT[:, None, None, None, None] * coll.L[None, :, None, :, None]))
        Bl += np.einsum("ki,ab->kaib", coll.D, np.eye(n))[None]
        Bl = Bl.reshape(N, m * n, (m + 1) * n)
        lus, S, e = [], np.empty((N, m * n, n)), np.empty((N, m * n, 2))
        for j in range(N):
            lu, piv, info = _getrf(Bl[j, :, n:])
            if info < 0:
                raise RuntimeError(f"LAPACK getrf failed on interval {j} (info={info})")
            lus.append((lu, piv))
            sol = _getrs(lu, piv, np.concatenate([Bl[j, :, :n], Eb[j]], axis=1))[0]
            S[j], e[j] = sol[:, :n], sol[:, n:]

        def local_solve(rc: np.ndarray) -> np.ndarray:
            out = np.empty_like(rc)
            for j, (lu, piv) in enumerate(lus):
                out[j] = _getrs(lu, piv, rc[j])[0]
            return out

        return _CondensedLin(self, local_solve, S, e)

    def _sparse(self, A: Any, hT: np.ndarray, Eb: np.ndarray, dense: bool) -> _SparseLin:
        coll, n = self.coll, self.n
        N, m = coll.ntst, coll.ncol
        M = N * m
        ncore = self.G * n
        P = np.arange(M)
        j, k = P // m, P % m
        rows_l, cols_l, data_l = [], [], []
        if dense:
            A = np.asarray(A, dtype=float)
            a, b = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
            for i in range(m + 1):
                rows_l.append((P[:, None, None] * n + a[None]).ravel())
                cols_l.append(((j * m + i)[:, None, None] * n + b[None]).ravel())
                data_l.append((-(hT[j] * coll.L[k, i])[:, None, None] * A).ravel())
        else:
            C = _as_blockdiag(A, M, n)
            Pe = C.row // n
            for i in range(m + 1):
                rows_l.append(C.row)
                cols_l.append((j[Pe] * m + i) * n + C.col % n)
                data_l.append(-hT[j[Pe]] * coll.L[k[Pe], i] * C.data)
        ar = np.arange(n)
        for i in range(m + 1):  # identity parts D[k, i] I
            rows_l.append((P[:, None] * n + ar[None]).ravel())
            cols_l.append(((j * m + i)[:, None] * n + ar[None]).ravel())
            data_l.append(np.repeat(coll.D[k, i], n))
        rr = np.arange(M * n)
        rows_l += [rr, rr]
        cols_l += [np.full(M * n, ncore), np.full(M * n, ncore + 1)]
        Ebf = Eb.reshape(M * n, 2)
        data_l += [Ebf[:, 0], Ebf[:, 1]]
        rows_l += [M * n + ar, M * n + ar]  # periodicity x(0) - x(1)
        cols_l += [ar, (self.G - 1) * n + ar]
        data_l += [np.ones(n), -np.ones(n)]
        J = sp.csr_matrix((np.concatenate(data_l), (np.concatenate(rows_l),
                                                     np.concatenate(cols_l))),
                          shape=(ncore, ncore + 2))
        return _SparseLin(self, J)

    def reduced_pattern(self, nr: int) -> tuple[np.ndarray, np.ndarray, int]:
        """COO pattern of the condensed system (mesh values + T, p; ``nr`` border rows)."""
        if nr in self._reduced:
            return self._reduced[nr]
        N, n = self.coll.ntst, self.n
        ntot = (N + 1) * n + 2
        ar = np.arange(n)
        jj = np.arange(N)
        r_id = (jj[:, None] * n + ar).ravel()
        c_id = ((jj[:, None] + 1) * n + ar).ravel()
        r_S = np.repeat(jj[:, None] * n + ar, n, axis=1).ravel()
        c_S = (jj[:, None, None] * n + np.zeros((1, n, 1), int) + ar[None, None, :]).ravel()
        r_e = np.repeat(jj[:, None] * n + ar, 2, axis=1).ravel()
        c_e = np.tile([(N + 1) * n, (N + 1) * n + 1], N * n)
        r_p = N * n + ar
        r_b = np.repeat((N + 1) * n + np.arange(nr), ntot)
        c_b = np.tile(np.arange(ntot), nr)
        rows = np.concatenate([r_id, r_S, r_e, r_p, r_p, r_b])
        cols = np.concatenate([c_id, c_S, c_e, ar, N * n + ar, c_b])
        self._reduced[nr] = (rows, cols, ntot)
        return self._reduced[nr]

    # -- helpers
    def orbit(self, u: np.ndarray) -> PeriodicOrbit:
        X, T, p = self.unpack(u)
        return PeriodicOrbit(self.mesh.copy(), self.coll.ncol, X.copy(), T, p)

    def remesh(self, u: np.ndarray, t: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray | None]:
        """Adapt the mesh to the orbit of ``u``; returns ``u``, ``t`` interpolated."""
        X, T, p = self.unpack(u)
        new = adapt_mesh(self.coll, self.mesh, X)
        tau = self.coll.node_times(new)
        Xn = self.coll.evaluate(self.mesh, X, tau)
        Xn[-1] = Xn[0]
        tn = None
        if t is not None:
            tXn = self.coll.evaluate(self.mesh, self.unpack(t)[0], tau)
            tXn[-1] = tXn[0]
        self.set_mesh(new)
        if t is not None:
            tn = self.pack(tXn, float(t[-2]), float(t[-1]))
            tn = tn / np.sqrt(np.sum(self._W * tn * tn))
        return self.pack(Xn, T, p), tn


def _blocks_from_blockdiag(A: Any, M: int, n: int) -> np.ndarray:
    C = _as_blockdiag(A, M, n)
    out = np.zeros((M, n, n))
    out[C.row // n, C.row % n, C.col % n] = C.data
    return out


# --------------------------------------------------------------------- seeds
def _seed_nodes(seed: CycleSeed | PeriodicOrbit, coll: Collocation, mesh: np.ndarray
                ) -> tuple[np.ndarray, float, float]:
    if isinstance(seed, PeriodicOrbit):
        Xn = Collocation(seed.ntst, seed.ncol).evaluate(
            seed.mesh, seed.nodes, coll.node_times(mesh))
        Xn[-1] = Xn[0]
        return Xn, float(seed.period), float(seed.p)
    t = np.asarray(seed.t, dtype=float).ravel()
    x = np.asarray(seed.x, dtype=float)
    T = float(seed.period)
    if x.ndim != 2 or x.shape[1] != t.size:
        raise ValueError(f"CycleSeed.x must have shape (n, len(t)) = (n, {t.size}), "
                         f"got {x.shape}")
    if not T > 0:
        raise ValueError(f"CycleSeed.period must be > 0, got {T}")
    tau = (t - t[0]) / T
    if np.any(np.diff(tau) <= 0) or tau[-1] > 1 + 1e-12:
        raise ValueError("CycleSeed.t must be increasing and span at most one period")
    if abs(tau[-1] - 1.0) < 1e-9:
        tau, x = tau[:-1], x[:, :-1]
    if tau.size < 4:
        raise ValueError("CycleSeed needs at least 4 distinct samples per period")
    spl = CubicSpline(np.append(tau, 1.0), np.column_stack([x, x[:, :1]]).T,
                      bc_type="periodic", axis=0)
    Xn = spl(coll.node_times(mesh))
    Xn[-1] = Xn[0]
    return Xn, T, float(seed.p)


def _point(prob: _PeriodicProblem, u: np.ndarray, lin: Any, opts: PeriodicOptions,
           keep_orbit: bool) -> PeriodicPoint:
    orb = prob.orbit(u)
    if opts.floquet == "none":
        mu = np.zeros(0, dtype=complex)
        triv, mmax = complex(np.nan), float("nan")
    else:
        mu = lin.multipliers(opts.floquet)
        triv, rest = fl.split_trivial(mu)
        mmax = float(np.max(np.abs(rest))) if rest.size else float("nan")
    return PeriodicPoint(p=orb.p, period=orb.period, amplitude=orb.amplitude,
                         multipliers=mu, trivial=triv, max_multiplier=mmax,
                         stable=bool(mmax < 1.0), orbit=orb if keep_orbit else None)


def _setup(f: RHS, jac: Jacobian | None, seed: Any, f_batch: BatchRHS | None,
           jac_batch: BatchJacobian | None, opts: PeriodicOptions
           ) -> tuple[_PeriodicProblem, np.ndarray]:
    coll = Collocation(opts.ntst, opts.ncol)
    mesh = uniform_mesh(opts.ntst)
    if isinstance(seed, HopfPoint):
        xh = np.asarray(seed.x, dtype=float)
        n = xh.size
        if not seed.omega > 0:
            raise ValueError(f"HopfPoint.omega must be > 0, got {seed.omega}")
        eps = opts.hopf_amplitude or 1e-3 * max(1.0, float(np.max(np.abs(xh))))
        q = np.asarray(seed.q, dtype=complex) / np.linalg.norm(seed.q)
        tau = coll.node_times(mesh)
        V = np.real(q[None, :] * np.exp(2j * np.pi * tau)[:, None])
        X0 = xh[None, :] + eps * V
        X0[-1] = X0[0]
        T0, p0 = 2.0 * np.pi / seed.omega, float(seed.p)
    elif isinstance(seed, CycleSeed | PeriodicOrbit):
        X0, T0, p0 = _seed_nodes(seed, coll, mesh)
        n = X0.shape[1]
    else:
        raise TypeError("seed must be a HopfPoint, a CycleSeed or a PeriodicOrbit, "
                        f"got {type(seed).__name__}")
    fb = _batch_f(f, f_batch)
    jb = _batch_jac(jac, jac_batch, fb, opts.fd_step)
    if opts.n_kinematic >= n:
        raise ValueError(f"n_kinematic must be < the state dimension {n}, got {opts.n_kinematic}")
    prob = _PeriodicProblem(fb, jb, n, coll, mesh, opts)
    u0 = prob.pack(X0, T0, p0)
    prob.set_reference(u0)
    return prob, u0


def _e_p(size: int) -> np.ndarray:
    e = np.zeros(size)
    e[-1] = 1.0
    return e


def refine_periodic_orbit(
    f: RHS,
    jac: Jacobian | None,
    seed: CycleSeed | PeriodicOrbit,
    *,
    f_batch: BatchRHS | None = None,
    jac_batch: BatchJacobian | None = None,
    options: PeriodicOptions | None = None,
    adapt: int = 2,
) -> PeriodicPoint:
    """Correct a cycle at fixed ``p`` by Newton on the collocation equations.

    ``seed`` gives the initial guess (orbit samples, period, ``p``); the period is
    an unknown.  After the first correction the mesh is adapted ``adapt`` times
    (re-correcting each time).  Returns the cycle with its Floquet multipliers.
    """
    opts = options or PeriodicOptions()
    with limit_blas_threads(opts.blas_threads):
        return _refine(f, jac, seed, f_batch, jac_batch, opts, adapt)


def _refine(f: RHS, jac: Jacobian | None, seed: Any, f_batch: BatchRHS | None,
            jac_batch: BatchJacobian | None, opts: PeriodicOptions, adapt: int
            ) -> PeriodicPoint:
    check_int("adapt", adapt, 0)
    if not isinstance(seed, CycleSeed | PeriodicOrbit):
        raise TypeError("refine_periodic_orbit needs a CycleSeed or a PeriodicOrbit, "
                        f"got {type(seed).__name__} (use continue_periodic_orbits for a Hopf "
                        "switch)")
    prob, u = _setup(f, jac, seed, f_batch, jac_batch, opts)
    full = NewtonSettings(max(opts.max_newton, 20), "full", damped=True)
    ep = _e_p(u.size)
    for it in range(adapt + 1):
        res = correct(prob, u, ep, float(u[-1]), None, full)
        if res is None:
            raise RuntimeError("Newton did not converge to a periodic orbit from the seed")
        u = res.u
        if it < adapt:
            u, _ = prob.remesh(u)
            prob.set_reference(u)
    return _point(prob, u, prob.linearize(u), opts, True)


def continue_periodic_orbits(
    f: RHS,
    jac: Jacobian | None,
    seed: HopfPoint | CycleSeed | PeriodicOrbit,
    *,
    f_batch: BatchRHS | None = None,
    jac_batch: BatchJacobian | None = None,
    callback: Callback | None = None,
    options: PeriodicOptions | None = None,
) -> PeriodicBranch:
    """Continue periodic orbits of ``dx/dt = f(x, p)`` in ``(orbit, T, p)``.

    ``seed``: a :class:`HopfPoint` (Hopf switch: first cycle
    ``x_H + eps Re(q e^{2 pi i t/T})``, ``T = 2 pi/omega``, tangent along the
    eigen-oscillation), a :class:`CycleSeed` (explicit samples, corrected at fixed
    ``p`` first; ``options.direction`` sets the sign of ``dp/ds``) or a
    :class:`PeriodicOrbit` (e.g. a point of an earlier branch).
    ``jac(x, p)``: ``f_x`` dense or sparse (``None``: finite differences).
    ``f_batch(X, p)``, ``X (n, M)`` -> ``(n, M)`` and ``jac_batch(X, p)`` ->
    ``(M, n, n)`` array, list of ``M`` sparse matrices or a block-diagonal sparse
    matrix evaluate all collocation points at once (fallback: loops).
    ``callback(point)`` is called at every new point; returning ``True`` stops.
    """
    opts = options or PeriodicOptions()
    with limit_blas_threads(opts.blas_threads):
        return _continue(f, jac, seed, f_batch, jac_batch, callback, opts)


def _continue(f: RHS, jac: Jacobian | None, seed: Any, f_batch: BatchRHS | None,
              jac_batch: BatchJacobian | None, callback: Callback | None,
              opts: PeriodicOptions) -> PeriodicBranch:
    prob, u0 = _setup(f, jac, seed, f_batch, jac_batch, opts)
    if not opts.p_min <= u0[-1] <= opts.p_max:
        raise ValueError(f"seed p={u0[-1]} lies outside [p_min, p_max] = "
                         f"[{opts.p_min}, {opts.p_max}]")
    newton = NewtonSettings(opts.max_newton, opts.newton)
    full = NewtonSettings(max(opts.max_newton, 20), "full", damped=True)
    W = prob.metric()
    if isinstance(seed, HopfPoint):
        t_dir = prob.pack((prob.unpack(u0)[0] - np.asarray(seed.x)[None, :]), 0.0, 0.0)
        t_dir /= np.sqrt(np.sum(W * t_dir * t_dir))
        res = correct(prob, u0, W * t_dir, float(np.sum(W * t_dir * u0)), None, full)
        if res is None:
            raise RuntimeError("Newton failed on the first cycle of the Hopf switch; "
                               "try a smaller hopf_amplitude")
    else:
        t_dir = opts.direction * _e_p(u0.size)
        res = correct(prob, u0, _e_p(u0.size), float(u0[-1]), None, full)
        if res is None:
            raise RuntimeError("Newton did not converge to a periodic orbit from the seed")
    u = res.u
    lin: Any = prob.linearize(u)
    t = tangent(prob, lin, t_dir)
    pts = [_point(prob, u, lin, opts, True)]
    special: list[PeriodicSpecialPoint] = []
    status = "max_steps reached"
    if callback is not None and callback(pts[0]):
        return PeriodicBranch(pts, special, "stopped by callback", prob.n_linearizations)
    prob.set_reference(u)
    h = opts.step
    detect_mu = opts.floquet != "none"

    for step_no in range(1, opts.max_steps + 1):
        out = predict_correct(prob, u, t, lin, h, opts.step_min, newton)
        if out is None:
            status = "step size fell below step_min"
            break
        res, h_used = out
        u_new = res.u
        bound = None
        if u_new[-1] > opts.p_max:
            bound = opts.p_max
        elif u_new[-1] < opts.p_min:
            bound = opts.p_min
        if bound is not None:
            theta = (bound - u[-1]) / (u_new[-1] - u[-1])
            land = correct(prob, u + theta * (u_new - u), _e_p(u.size), bound, None, full)
            if land is not None:
                u_new = land.u
        lin_new = prob.linearize(u_new)
        t_new = tangent(prob, lin_new, t)
        pt = _point(prob, u_new, lin_new, opts, True)
        k = len(pts) - 1
        s_new = float(np.sum(W * t * (u_new - u)))
        row, base = W * t, float(np.sum(W * t * u))

        def point_at(s: float, u=u, t=t, row=row, base=base, lin=lin) -> np.ndarray | None:
            r = correct(prob, u + s * t, row, base + s, lin, newton)
            return None if r is None else r.u

        found: list[tuple[float, PeriodicSpecialPoint]] = []

        def locate(kind: str, g: Callable[[float], tuple[float, Any] | None],
                   ga: float, gb: float, k=k, u_new=u_new, lin_new=lin_new,
                   s_new=s_new, found=found) -> None:
            loc = illinois(g, 0.0, ga, s_new, gb, tol=opts.locate_tol * max(1.0, abs(s_new)),
                           max_iter=opts.max_locate_iter)
            if loc is not None:
                s_loc, us, lin_s = loc[0], loc[2][0], loc[2][1]
                ok = True
            else:
                s_loc, us, lin_s, ok = s_new, u_new, lin_new, False
            orb = prob.orbit(us)
            mu = lin_s.multipliers(opts.floquet) if detect_mu else np.zeros(0, complex)
            found.append((s_loc, PeriodicSpecialPoint(kind, orb.p, orb.period, orb, mu, k, ok)))

        if "LP" in opts.detect and t[-1] * t_new[-1] < 0:

            def g_lp(s: float, t=t) -> tuple[float, Any] | None:
                us = point_at(s)
                if us is None:
                    return None
                ls = prob.linearize(us)
                return float(tangent(prob, ls, t)[-1]), (us, ls)

            locate("LP", g_lp, float(t[-1]), float(t_new[-1]))
        if detect_mu:
            _, nt_a = fl.split_trivial(pts[-1].multipliers)
            _, nt_b = fl.split_trivial(pt.multipliers)
            for kind in fl.classify_crossings(nt_a, nt_b):
                if kind not in opts.detect:
                    continue
                pair = fl.critical_pair(kind, nt_a, nt_b)
                if pair is None:
                    continue
                ma, mb = pair

                def g_mu(s: float, kind=kind, ma=ma, mb=mb, s_new=s_new
                         ) -> tuple[float, Any] | None:
                    us = point_at(s)
                    if us is None:
                        return None
                    ls = prob.linearize(us)
                    target = ma + (mb - ma) * (s / s_new)
                    nt = fl.split_trivial(ls.multipliers(opts.floquet))[1]
                    val = fl.crossing_value(kind, nt, target)
                    return None if val is None else (val, (us, ls))

                locate(kind, g_mu, abs(ma) - 1.0, abs(mb) - 1.0)
        special.extend(s_ for _, s_ in sorted(found, key=lambda item: item[0]))

        pts.append(pt)
        if not opts.store_orbits and len(pts) > 2:
            pts[-2].orbit = None  # keep the first and the latest orbit only
        u, t, lin = u_new, t_new, lin_new
        prob.set_reference(u)
        if bound is not None:
            status = f"reached p={'p_max' if bound == opts.p_max else 'p_min'}"
            break
        if pt.amplitude > opts.max_amplitude:
            status = "max_amplitude exceeded"
            break
        if callback is not None and callback(pt):
            status = "stopped by callback"
            break
        if opts.adapt_every and step_no % opts.adapt_every == 0:
            u, t = prob.remesh(u, t)
            prob.set_reference(u)
            W = prob.metric()
            lin = None
        h = next_step(h_used, res, theta=opts.step_theta, max_iter=opts.max_newton,
                      h_min=opts.step_min, h_max=opts.step_max)

    return PeriodicBranch(pts, special, status, prob.n_linearizations)

