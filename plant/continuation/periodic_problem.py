"""Periodic orbits as a continuation problem: orthogonal collocation (AUTO / MATCONT method).

Unknowns ``u = (x(t_g) at all nodes, T, p)``; equations, Jacobian structures, metric, point
record and mesh refinement are those of :class:`PeriodicProblem` (Doedel, AUTO-07P manual;
Doedel, Keller & Kernevez, Int. J. Bif. Chaos 1 (1991) 493 & 745; Kuznetsov, *Elements of
Applied Bifurcation Theory*, 3rd ed., sec. 10.3).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.interpolate import CubicSpline

from . import floquet as fl
from .collocation import Collocation, adapt_mesh, uniform_mesh
from .equilibria import HopfPoint
from .orbits import CycleSeed, PeriodicOrbit, PeriodicPoint
from .periodic_linear import (
    CondensedLinearization,
    SparseLinearization,
    as_blockdiag,
    blocks_from_blockdiag,
    build_condensed,
    build_sparse,
)
from .periodic_options import PeriodicOptions
from .problem import ContinuationProblem, Start

__all__ = ["PeriodicProblem", "batch_f", "batch_jac", "setup_problem"]

RHS = Callable[[np.ndarray, float], np.ndarray]
Jacobian = Callable[[np.ndarray, float], Any]
BatchRHS = Callable[[np.ndarray, float], np.ndarray]
BatchJacobian = Callable[[np.ndarray, float], Any]


# ------------------------------------------------------------- model evaluation
def batch_f(f: RHS, f_batch: BatchRHS | None) -> BatchRHS:
    if f_batch is not None:
        return f_batch

    def fb(X: np.ndarray, p: float) -> np.ndarray:
        return np.column_stack([np.asarray(f(X[:, i], p), dtype=float)
                                for i in range(X.shape[1])])

    return fb


def batch_jac(jac: Jacobian | None, jac_batch: BatchJacobian | None, fb: BatchRHS,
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


# ------------------------------------------------------------------- problem
class PeriodicProblem(ContinuationProblem[PeriodicPoint]):
    """The collocation boundary-value problem of periodic orbits, ``u = (x(t_g) at all nodes, T, p)``.

    Residual: Gauss--Legendre collocation of ``x' = T f(x, p)`` on the mesh, periodicity
    ``x(0) = x(1)`` and the integral phase condition ``int_0^1 <x - x_ref, x_ref'> = 0`` with
    ``x_ref`` the last accepted orbit (:meth:`accept`).  Jacobian: condensed or sparse
    (:mod:`.periodic_linear`).  Metric: the L2 norm of the orbit (node quadrature weights) plus
    ``weight_period`` and ``weight_parameter``.  Point record: :class:`.orbits.PeriodicPoint`
    (orbit, amplitude, Floquet multipliers).  Refinement: the mesh is adapted every
    ``adapt_every`` steps.  Start: a Hopf switch (tangent along the eigen-oscillation, the first
    cycle corrected on the arclength row) or a cycle corrected at fixed ``p``.
    """

    def __init__(self, fb: BatchRHS, jb: BatchJacobian, n: int, coll: Collocation,
                 mesh: np.ndarray, opts: PeriodicOptions):
        super().__init__()
        self.fb, self.jb, self.n, self.coll, self.opts = fb, jb, n, coll, opts
        self.G = coll.n_nodes
        self.mesh_nodes = np.arange(coll.ntst + 1) * coll.ncol
        self.set_mesh(mesh)
        self.phase_row = np.zeros(self.G * n + 2)
        self.X_ref = np.zeros((self.G, n))
        self.u0: np.ndarray | None = None  # the first guess (setup_problem)
        self.hopf_x: np.ndarray | None = None  # the equilibrium of a Hopf switch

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

    def converged(self, u: np.ndarray, du: np.ndarray, floor: float) -> bool:
        o = self.opts
        w = self.node_w
        X, dX = u[:-2].reshape(self.G, self.n), du[:-2].reshape(self.G, self.n)
        nx = np.sqrt(w @ np.sum(X * X, axis=1))
        ndx = np.sqrt(w @ np.sum(dX * dX, axis=1))
        return bool(ndx <= o.atol + o.rtol * nx + floor
                    and abs(du[-2]) <= o.atol + o.rtol * abs(u[-2]) + floor
                    and abs(du[-1]) <= o.atol + o.rtol * abs(u[-1]) + floor)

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
    def _linearize(self, u: np.ndarray) -> CondensedLinearization | SparseLinearization:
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
                    if isinstance(A, list | tuple) else blocks_from_blockdiag(A, M, n)
            A = np.asarray(A, dtype=float).reshape(N, m, n, n)
            lin = build_condensed(self, A, hT, Eb)
            scale = np.einsum("jkab,jkb->jka", np.abs(A), np.maximum(np.abs(xi), 1.0))
        else:
            lin = build_sparse(self, A, hT, Eb, dense)
            C = as_blockdiag(A, M, n)
            scale = (abs(C) @ np.maximum(np.abs(xi.reshape(M * n)), 1.0)).reshape(N, m, n)
        # rows of x' - hT f: the derivative part sums |D| |X|, the f part hT |f_x| |x|
        xmax = np.maximum(np.abs(X[coll.idx]).max(axis=1), 1.0)  # (N, n)
        dsum = np.abs(coll.D).sum(axis=1)  # (m,)
        rows = hT[:, None, None] * scale + dsum[None, :, None] * xmax[:, None, :]
        per = np.abs(X[0]) + np.abs(X[-1])
        self.row_scale = np.concatenate([rows.ravel(), per, [1.0]])
        return lin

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

    # -- the driver's hooks
    def start(self) -> Start:
        assert self.u0 is not None, "the first guess is set by setup_problem"
        u0, W = self.u0, self._W
        e_p = np.zeros(u0.size)
        e_p[-1] = 1.0
        if self.hopf_x is not None:
            t_dir = self.pack(self.unpack(u0)[0] - self.hopf_x[None, :], 0.0, 0.0)
            t_dir /= np.sqrt(np.sum(W * t_dir * t_dir))
            return Start(u0, W * t_dir, float(np.sum(W * t_dir * u0)), t_dir,
                         "Newton failed on the first cycle of the Hopf switch; try a smaller hopf_amplitude")
        return Start(u0, e_p, float(u0[-1]), self.opts.direction * e_p,
                     "Newton did not converge to a periodic orbit from the seed")

    def point(self, u: np.ndarray, lin: CondensedLinearization | SparseLinearization) -> PeriodicPoint:
        orb = self.orbit(u)
        if self.opts.floquet == "none":
            mu = np.zeros(0, dtype=complex)
            triv, mmax = complex(np.nan), float("nan")
        else:
            mu = lin.multipliers(self.opts.floquet)
            triv, rest = fl.split_trivial(mu)
            mmax = float(np.max(np.abs(rest))) if rest.size else float("nan")
        return PeriodicPoint(p=orb.p, period=orb.period, amplitude=orb.amplitude,
                             multipliers=mu, trivial=triv, max_multiplier=mmax,
                             stable=bool(mmax < 1.0), orbit=orb)

    def accept(self, u: np.ndarray) -> None:
        """The phase condition now refers to the orbit of ``u``."""
        self.set_reference(u)

    def refine(self, u: np.ndarray, t: np.ndarray, step: int) -> tuple[np.ndarray, np.ndarray] | None:
        """Every ``adapt_every`` steps: a new mesh (:func:`.collocation.adapt_mesh`)."""
        if not (self.opts.adapt_every and step % self.opts.adapt_every == 0):
            return None
        u, tn = self.remesh(u, t)
        assert tn is not None
        self.set_reference(u)
        return u, tn

    def compact(self, point: PeriodicPoint) -> PeriodicPoint:
        """Without the orbit when ``store_orbits=False``."""
        return point if self.opts.store_orbits else replace(point, orbit=None)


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


def setup_problem(f: RHS, jac: Jacobian | None, seed: Any, f_batch: BatchRHS | None,
                  jac_batch: BatchJacobian | None, opts: PeriodicOptions) -> PeriodicProblem:
    """The problem on a uniform mesh with its first guess from ``seed`` (a :class:`HopfPoint`:
    ``x_H + eps Re(q e^{2 pi i t})``, ``T = 2 pi/omega``; a :class:`CycleSeed` or a
    :class:`PeriodicOrbit`: interpolated onto the mesh) and the phase reference on it."""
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
    fb = batch_f(f, f_batch)
    jb = batch_jac(jac, jac_batch, fb, opts.fd_step)
    if opts.n_kinematic >= n:
        raise ValueError(f"n_kinematic must be < the state dimension {n}, got {opts.n_kinematic}")
    prob = PeriodicProblem(fb, jb, n, coll, mesh, opts)
    prob.u0 = prob.pack(X0, T0, p0)
    if isinstance(seed, HopfPoint):
        prob.hopf_x = np.asarray(seed.x, dtype=float)
    prob.set_reference(prob.u0)
    return prob
