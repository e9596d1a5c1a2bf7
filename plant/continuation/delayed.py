"""Periodic orbits of delay-differential equations by orthogonal collocation (the method of DDE-BIFTOOL).

The system is

    x'(t) = f(x(t), z(t), p),    z(t) = x_C(t - tau),

with ``C`` the delayed components of the state and one constant delay ``0 <= tau < T/2``. It is collocated as
the ODE of :mod:`.periodic_problem` is -- the same mesh, Gauss points and Lagrange nodes, unknowns
``u = (X, T, p)``, periodicity and integral phase condition -- with the delayed argument taken on the periodic
piecewise polynomial at the normalised time ``s - tau/T`` (mod 1) (K. Engelborghs, T. Luzyanina, K. J. in 't
Hout, D. Roose, SIAM J. Sci. Comput. 22 (2000) 1593; the DDE-BIFTOOL manual, periodic solutions). The Jacobian
then couples each Gauss point to the nodes of the interval where its delayed time falls, and to the period
through ``d(s - tau/T)/dT = tau/T^2``: Doedel's condensation does not apply.

:class:`DelayedLinearization` solves the Newton systems by marching: every delayed time lies behind its Gauss
point, so interval by interval the nodes are affine in the state at ``s = 0``, in the *history* (the delayed
components on the last intervals, where ``s - tau/T`` wraps below 0) and in ``T``, ``p``. Periodicity, the
history's consistency with the orbit's last intervals and the border rows close a small dense system. The same
march without right-hand side, ``T`` and ``p`` is the discretised monodromy operator on the DDE's state space
(``x(0)`` and ``x_C`` on ``[-tau, 0]``), whose eigenvalues are the Floquet multipliers (the construction of
Engelborghs et al.; D. Breda, S. Maset, R. Vermiglio, *Stability of Linear Delay Differential Equations*,
Springer 2015, ch. 4). With ``tau = 0`` everything reduces to the ODE collocation of :mod:`.periodic_problem`.

Imports numpy and scipy only (nothing of ``plant`` above this package).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from .collocation import Collocation, _lagrange, uniform_mesh
from .events import Detector
from .orbits import CycleSeed, PeriodicBranch, PeriodicOrbit, PeriodicPoint
from .periodic_options import PeriodicOptions
from .periodic_problem import PeriodicProblem, _seed_nodes

__all__ = ["DelayedLinearization", "DelayedPeriodicProblem", "DelaySystem", "setup_delayed_problem"]

_getrf = sla.get_lapack_funcs("getrf", dtype=np.float64)
_getrs = sla.get_lapack_funcs("getrs", dtype=np.float64)

#: f(X, Z, p): X (n, M) states, Z (d, M) delayed components -> (n, M)
DelayedRHS = Callable[[np.ndarray, np.ndarray, float], np.ndarray]
#: jac(X, Z, p) -> (f_x (M, n, n), f_z (M, n, d))
DelayedJacobian = Callable[[np.ndarray, np.ndarray, float], tuple[np.ndarray, np.ndarray]]

MAX_DELAY_FRACTION = 0.5  # tau / T: the history spans at most half the orbit


@dataclass(frozen=True)
class DelaySystem:
    """``x'(t) = f(x(t), x_C(t - tau), p)``: the vector field, its two Jacobians, ``C`` and ``tau``.

    ``delayed``: the indices ``C`` of the delayed components; ``tau``: the delay, in the time unit of the period.
    """

    f: DelayedRHS
    jac: DelayedJacobian
    delayed: tuple[int, ...]
    tau: float
    fd_step: float = 1e-7  # f_p by central differences, relative to max(1, |p|)

    def __post_init__(self) -> None:
        if not self.delayed:
            raise ValueError("a delay system needs at least one delayed component")
        if not (np.isfinite(self.tau) and self.tau >= 0.0):
            raise ValueError(f"tau = {self.tau!r} must be a finite number >= 0")


class _Geometry:
    """Where the delayed time ``s - tau/T`` of every Gauss point falls on one mesh, for one period."""

    def __init__(self, coll: Collocation, mesh: np.ndarray, T: float, tau: float):
        N, m = coll.ntst, coll.ncol
        frac = tau / T
        if not frac < MAX_DELAY_FRACTION:
            raise ValueError(f"the delay {tau:g} is {frac:.3g} of the period; at most {MAX_DELAY_FRACTION} is "
                             "supported")
        s = coll.colloc_times(mesh).ravel()
        sig = s - frac
        self.wrapped = sig < 0.0
        sig = np.where(self.wrapped, sig + 1.0, sig)
        j = np.clip(np.searchsorted(mesh, sig, side="right") - 1, 0, N - 1)
        h = mesh[j + 1] - mesh[j]
        L, D = _lagrange(coll.nodes, (sig - mesh[j]) / h)
        self.interval = j  # (M,) the interval of the delayed time
        self.weights = L  # (M, m+1) value weights on that interval's nodes
        self.dweights = D / h[:, None]  # (M, m+1) d/ds weights
        self.nodes = coll.idx[j]  # (M, m+1) node indices
        self.frac = frac
        first = int(j[self.wrapped].min()) if self.wrapped.any() else N
        self.hist_first = first * m  # the history: nodes hist_first .. G-1 (C components)
        self.hist_nodes = np.arange(self.hist_first, coll.n_nodes) if first < N else np.zeros(0, dtype=int)


class DelayedPeriodicProblem(PeriodicProblem):
    """The collocation boundary-value problem of a DDE's periodic orbits (module docstring).

    Everything but the residual, the Jacobian and the multipliers is :class:`.periodic_problem.PeriodicProblem`'s:
    the layout of ``u``, the metric, the convergence test, the phase condition, mesh adaptation and the start.
    """

    def __init__(self, system: DelaySystem, n: int, coll: Collocation, mesh: np.ndarray, opts: PeriodicOptions):
        if opts.n_kinematic:
            raise ValueError("the delayed problem does not eliminate positions (n_kinematic must be 0)")
        super().__init__(_through_system, _through_system, n, coll, mesh, opts)
        self.system = system
        self.C = np.asarray(system.delayed, dtype=int)
        if self.C.min() < 0 or self.C.max() >= n:
            raise ValueError(f"delayed components {system.delayed} must index a state of dimension {n}")

    # -- evaluation
    def geometry(self, T: float) -> _Geometry:
        return _Geometry(self.coll, self.mesh, T, self.system.tau)

    def _delayed(self, X: np.ndarray, geo: _Geometry) -> np.ndarray:
        """z at every Gauss point, (M, d)."""
        return np.einsum("Pi,Pic->Pc", geo.weights, X[geo.nodes][:, :, self.C])

    def _f(self, xi: np.ndarray, Z: np.ndarray, p: float) -> np.ndarray:
        return np.asarray(self.system.f(xi.T, Z.T, p), dtype=float).T  # (M, n)

    def residual(self, u: np.ndarray) -> np.ndarray:
        X, T, p = self.unpack(u)
        N, m, n = self.coll.ntst, self.coll.ncol, self.n
        xi, dxi = self.coll.at_gauss(X)
        geo = self.geometry(T)
        F = self._f(xi.reshape(N * m, n), self._delayed(X, geo), p).reshape(N, m, n)
        R = dxi - (self.h * T)[:, None, None] * F
        phase = self.phase_row[:-2] @ (X - self.X_ref).ravel()
        return np.concatenate([R.ravel(), X[0] - X[-1], [phase]])

    def _linearize(self, u: np.ndarray) -> DelayedLinearization:
        X, T, p = self.unpack(u)
        N, m, n = self.coll.ntst, self.coll.ncol, self.n
        M = N * m
        xi, _ = self.coll.at_gauss(X)
        xi = xi.reshape(M, n)
        geo = self.geometry(T)
        Z = self._delayed(X, geo)
        F = self._f(xi, Z, p)
        d = self.system.fd_step * max(1.0, abs(p))
        Fp = (self._f(xi, Z, p + d) - self._f(xi, Z, p - d)) / (2 * d)
        A, B = self.system.jac(xi.T, Z.T, p)
        A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
        hT = np.repeat(self.h * T, m)  # (M,)
        h = np.repeat(self.h, m)
        dz = np.einsum("Pi,Pic->Pc", geo.dweights, X[geo.nodes][:, :, self.C])  # dz/ds at the delayed time
        ET = -h[:, None] * F - hT[:, None] * np.einsum("Pac,Pc->Pa", B, dz) * (self.system.tau / T**2)
        Ep = -hT[:, None] * Fp
        # rounding floor: the terms summed in each row (as PeriodicProblem)
        scale = np.einsum("Pab,Pb->Pa", np.abs(A), np.maximum(np.abs(xi), 1.0)) \
            + np.einsum("Pac,Pc->Pa", np.abs(B), np.maximum(np.abs(Z), 1.0))
        xmax = np.maximum(np.abs(X[self.coll.idx]).max(axis=1), 1.0)
        dsum = np.abs(self.coll.D).sum(axis=1)
        rows = hT.reshape(N, m, 1) * scale.reshape(N, m, n) + dsum[None, :, None] * xmax[:, None, :]
        self.row_scale = np.concatenate([rows.ravel(), np.abs(X[0]) + np.abs(X[-1]), [1.0]])
        return DelayedLinearization(self, geo, A, B, hT, ET, Ep)


def _through_system(*_args: object) -> np.ndarray:
    raise TypeError("a delayed problem evaluates its vector field through its DelaySystem")


class DelayedLinearization:
    """The collocation Jacobian of :class:`DelayedPeriodicProblem` at one point, solved by marching.

    Per interval ``j``: the LU of the block acting on its nodes ``1..m`` (the delayed couplings that fall in the
    same interval included), the coupling to its node 0 and to earlier nodes and the history. The homogeneous
    march gives every node as an affine function of ``pi = (x(0), history, T, p)``; each solve marches its
    right-hand side and closes the small system of periodicity, history consistency and border rows.
    """

    def __init__(self, prob: DelayedPeriodicProblem, geo: _Geometry, A: np.ndarray, B: np.ndarray,
                 hT: np.ndarray, ET: np.ndarray, Ep: np.ndarray):
        self.prob, self.geo = prob, geo
        coll, n = prob.coll, prob.n
        N, m = coll.ntst, coll.ncol
        C = prob.C
        d = C.size
        self.n, self.m, self.N, self.d = n, m, N, d
        H = geo.hist_nodes.size
        self.H = H
        self.n_par = n + H * d + 2
        hist_pos = np.full(coll.n_nodes, -1)
        hist_pos[geo.hist_nodes] = np.arange(H)
        # per Gauss point: the delayed coupling -hT w_i B acting on x_C at the stencil nodes
        Wd = -hT[:, None] * geo.weights  # (M, m+1)
        M = N * m
        # every interval's block at once: rows (Gauss point P, a), columns (node i = 0..m of P's interval, b)
        Bl = -(hT[:, None, None, None] * coll.L[np.arange(M) % m][:, None, :, None]) * A[:, :, None, :]
        Bl += np.einsum("ki,ab->kaib", coll.D, np.eye(n))[np.arange(M) % m]
        own = np.repeat(np.arange(N), m)
        same = np.flatnonzero((geo.interval == own) & ~geo.wrapped)
        if same.size:  # delayed times in the point's own interval: couplings inside the block
            Bl[same[:, None], :, :, C[None, :]] += np.einsum("Pi,Pac->Pcai", Wd[same], B[same])
        Bl = Bl.reshape(N, m * n, (m + 1) * n)
        prev_all = (geo.interval < own) & ~geo.wrapped
        self._blocks = []
        for j in range(N):
            P = np.arange(j * m, (j + 1) * m)
            lu, piv, info = _getrf(Bl[j, :, n:])
            if info != 0:
                raise np.linalg.LinAlgError(f"the collocation block of interval {j} is singular (info={info})")
            # earlier nodes and the history, per Gauss point k of the interval: (k, nodes, weights)
            prev_terms = [(k, geo.nodes[P[k]], Wd[P[k]]) for k in np.flatnonzero(prev_all[P])]
            wrap_terms = [(k, hist_pos[geo.nodes[P[k]]], Wd[P[k]]) for k in np.flatnonzero(geo.wrapped[P])]
            if any((pos < 0).any() for _, pos, _ in wrap_terms):
                raise AssertionError("a wrapped delayed time outside the history")
            self._blocks.append((lu, piv, Bl[j, :, :n], B[P], prev_terms, wrap_terms, ET[P], Ep[P]))
        self._march_homogeneous()

    # -- the march
    def _rhs_known(self, j: int, Zk: np.ndarray) -> np.ndarray:
        """The coupling of interval j to already known nodes, applied to their values ``Zk`` (G, n, cols):
        (m n, cols)."""
        m, n, C = self.m, self.n, self.prob.C
        _, _, C0, Bj, prev_terms, _, _, _ = self._blocks[j]
        out = C0 @ Zk[j * m]
        out = out.reshape(m, n, -1)
        for k, nodes, w in prev_terms:
            zc = np.einsum("i,icq->cq", w, Zk[nodes][:, C, :])  # (d, cols)
            out[k] += Bj[k] @ zc
        return out.reshape(m * n, -1)

    def _march_homogeneous(self) -> None:
        n, m, N, d, H = self.n, self.m, self.N, self.d, self.H
        G = N * m + 1
        npar = self.n_par
        Z = np.zeros((G, n, npar))
        Z[0, :, :n] = np.eye(n)
        iT, ip = npar - 2, npar - 1
        for j in range(N):
            lu, piv, _, Bj, _, wrap_terms, ETj, Epj = self._blocks[j]
            rhs = -self._rhs_known(j, Z).reshape(m, n, npar)
            for k, pos, w in wrap_terms:
                for i, q in enumerate(pos):
                    rhs[k, :, n + q * d : n + (q + 1) * d] -= w[i] * Bj[k]
            rhs[:, :, iT] -= ETj
            rhs[:, :, ip] -= Epj
            U = _getrs(lu, piv, rhs.reshape(m * n, npar))[0]
            Z[j * m + 1 : j * m + m + 1] = U.reshape(m, n, npar)
        self.Z = Z
        C = self.prob.C
        hist = self.geo.hist_nodes
        # the fixed rows of the closing system: periodicity, then history consistency
        per = -Z[G - 1].copy()
        per[:, :n] += np.eye(n)
        cons = -Z[hist][:, C, :].reshape(H * d, npar)
        cons[:, n : n + H * d] += np.eye(H * d)
        self._fixed = np.vstack([per, cons])

    def _march(self, b: np.ndarray) -> np.ndarray:
        """The nodes (G, n) of the march of right-hand side ``b`` (collocation rows) with ``pi = 0``."""
        n, m, N = self.n, self.m, self.N
        z0 = np.zeros((N * m + 1, n, 1))
        bc = b.reshape(N, m * n)
        for j in range(N):
            lu, piv = self._blocks[j][:2]
            rhs = bc[j][:, None] - self._rhs_known(j, z0)
            z0[j * m + 1 : j * m + m + 1] = _getrs(lu, piv, rhs)[0].reshape(m, n, 1)
        return z0[:, :, 0]

    def solve(self, rhs: np.ndarray, row: np.ndarray, rhs_row: float) -> np.ndarray:
        """``[J; phase; row] z = [rhs; rhs_row]``: ``rhs`` holds the collocation, periodicity and phase rows."""
        n, m, N = self.n, self.m, self.N
        G = N * m + 1
        C = self.prob.C
        b_col, b_per, b_ph = rhs[: N * m * n], rhs[N * m * n : N * m * n + n], rhs[-1]
        z0 = self._march(b_col)
        Zf = self.Z.reshape(G * n, self.n_par)
        borders, values = [], []
        for r, v in ((self.prob.phase_row, b_ph), (row, rhs_row)):
            rX = r[: G * n]
            coef = rX @ Zf
            coef[-2] += r[-2]
            coef[-1] += r[-1]
            borders.append(coef)
            values.append(v - rX @ z0.ravel())
        K = np.vstack([self._fixed, np.array(borders)])
        rr = np.concatenate([b_per + z0[G - 1], z0[self.geo.hist_nodes][:, C].ravel(), values])
        pi = np.linalg.solve(K, rr)
        X = z0 + self.Z @ pi
        return np.concatenate([X.ravel(), pi[-2:]])

    # -- Floquet
    def monodromy(self) -> np.ndarray:
        """The discretised monodromy operator on ``(x(0), x_C at the history nodes)``, square of size
        ``n + H d``; it maps onto states whose history ends at ``x_C(0)``, so it has ``d`` zero eigenvalues
        beside the DDE's multipliers (none when ``tau = 0``)."""
        n, d, H = self.n, self.d, self.H
        G = self.N * self.m + 1
        k = n + H * d
        top = self.Z[G - 1, :, :k]
        bottom = self.Z[self.geo.hist_nodes][:, self.prob.C, :k].reshape(H * d, k)
        return np.vstack([top, bottom])

    def multipliers(self, mode: str | int) -> np.ndarray:
        """The Floquet multipliers by decreasing modulus (all of them; the ``k`` largest for ``mode = k``)."""
        mu = np.linalg.eigvals(self.monodromy())
        mu = mu[np.argsort(-np.abs(mu), kind="stable")]
        if self.H:  # the d structural zeros of the history's end point
            mu = mu[: mu.size - self.d]
        return mu if mode == "all" else mu[: int(mode)]


def setup_delayed_problem(system: DelaySystem, seed: CycleSeed | PeriodicOrbit,
                          opts: PeriodicOptions) -> DelayedPeriodicProblem:
    """The problem on a uniform mesh with its first guess interpolated from ``seed`` and the phase reference on it."""
    if not isinstance(seed, CycleSeed | PeriodicOrbit):
        raise TypeError(f"a delayed orbit starts from a CycleSeed or a PeriodicOrbit, got {type(seed).__name__}")
    coll = Collocation(opts.ntst, opts.ncol)
    mesh = uniform_mesh(opts.ntst)
    X0, T0, p0 = _seed_nodes(seed, coll, mesh)
    prob = DelayedPeriodicProblem(system, X0.shape[1], coll, mesh, opts)
    prob.u0 = prob.pack(X0, T0, p0)
    prob.set_reference(prob.u0)
    return prob


def refine_delayed_orbit(system: DelaySystem, seed: CycleSeed | PeriodicOrbit, *,
                         options: PeriodicOptions | None = None, adapt: int = 2) -> PeriodicPoint:
    """A periodic orbit of the DDE at fixed ``p``, by Newton on the collocation equations from ``seed`` (as
    :func:`.periodic.refine_periodic_orbit`)."""
    from .periodic import refine_problem

    opts = options or PeriodicOptions()
    return refine_problem(setup_delayed_problem(system, seed, opts), opts, adapt)


def continue_delayed_orbits(system: DelaySystem, seed: CycleSeed | PeriodicOrbit, *,
                            detectors: Sequence[Detector] = (), options: PeriodicOptions | None = None,
                            callback: Callable[[PeriodicPoint], bool | None] | None = None) -> PeriodicBranch:
    """Continue the DDE's periodic orbits in ``(orbit, T, p)`` from ``seed`` (as
    :func:`.periodic.continue_periodic_orbits`: the same driver, detectors and end reasons)."""
    from .periodic import follow_problem

    opts = options or PeriodicOptions()
    return follow_problem(setup_delayed_problem(system, seed, opts), opts, detectors, callback)
