"""The collocation Jacobian of periodic orbits in its two structures, assembled and factorised.

Rows: Gauss--Legendre collocation of ``x' = T f(x, p)`` (``N m n``), periodicity (``n``); columns:
the node values, ``T``, ``p``; the border rows (phase condition, arclength) are added at solve
time.  :class:`CondensedLinearization` is Doedel's condensation of parameters (one dense LU per
interval, then :class:`.cyclic.CyclicReduction` in the mesh values; AUTO-07P manual), which
also gives the interval transfer matrices of the Floquet multipliers; :class:`SparseLinearization`
is one SuperLU factorisation of the whole matrix (sparse ``f_x``, large ``n``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import floquet as fl
from .arclength import BorderedFactor
from .collocation import Collocation
from .cyclic import CyclicReduction
from .kinematic import KinematicIntervals, kinematic_coupling

__all__ = [
    "CondensedLinearization",
    "SparseLinearization",
    "as_blockdiag",
    "blocks_from_blockdiag",
    "build_condensed",
    "build_sparse",
]

_getrf = sla.get_lapack_funcs("getrf", dtype=np.float64)
_getrs = sla.get_lapack_funcs("getrs", dtype=np.float64)


class _Kinematic(Protocol):
    n_kinematic: int


class Layout(Protocol):
    """What the linearisations read from the problem: the discretisation and the current phase row
    (read at solve time: it moves with every accepted point)."""

    coll: Collocation
    n: int  # state dimension
    G: int  # number of nodes
    mesh_nodes: np.ndarray  # node index of each mesh point
    phase_row: np.ndarray  # the phase condition's border row
    opts: _Kinematic


def as_blockdiag(A: Any, M: int, n: int) -> sp.coo_matrix:
    """Normalise a batch of ``M`` Jacobians ``(n x n)`` to one block-diagonal COO matrix."""
    if sp.issparse(A):
        if A.shape != (M * n, M * n):
            raise ValueError(f"sparse jac_batch must be block diagonal of shape {(M * n,) * 2}")
        return A.tocoo()
    return sp.block_diag([sp.csr_matrix(a) for a in A], format="coo")


def blocks_from_blockdiag(A: Any, M: int, n: int) -> np.ndarray:
    """The ``M`` diagonal blocks of a block-diagonal (sparse) Jacobian as a dense ``(M, n, n)`` array."""
    C = as_blockdiag(A, M, n)
    out = np.zeros((M, n, n))
    out[C.row // n, C.row % n, C.col % n] = C.data
    return out


class CondensedLinearization:
    """Collocation Jacobian with the interior nodes eliminated per interval.

    ``local_solve(rc)``: ``Cz_j^{-1} rc_j`` for every interval ``j`` (``Cz``: the interval block
    acting on nodes ``1..m``); ``S = Cz^{-1} C0`` and ``e = Cz^{-1} E`` (Doedel's condensation).
    The remaining system in the mesh values is solved by :class:`CyclicReduction`.
    """

    def __init__(self, prob: Layout, local_solve: Callable[[np.ndarray], np.ndarray],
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


class SparseLinearization:
    """Collocation Jacobian factorised as one sparse matrix (scipy ``splu``)."""

    def __init__(self, prob: Layout, J: sp.csr_matrix):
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



def build_condensed(prob: Layout, A: np.ndarray, hT: np.ndarray, Eb: np.ndarray
                    ) -> CondensedLinearization:
    """Doedel's condensation of the interval blocks (with the positions eliminated when
    ``n_kinematic`` is set, :mod:`.kinematic`)."""
    coll, n = prob.coll, prob.n
    N, m = coll.ntst, coll.ncol
    nq = prob.opts.n_kinematic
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
        return CondensedLinearization(prob, ki.solve, sol[:, :, :n], sol[:, :, n:])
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

    return CondensedLinearization(prob, local_solve, S, e)


def build_sparse(prob: Layout, A: Any, hT: np.ndarray, Eb: np.ndarray, dense: bool
                 ) -> SparseLinearization:
    """The whole collocation Jacobian as one sparse matrix (mesh values, ``T``, ``p``)."""
    coll, n = prob.coll, prob.n
    N, m = coll.ntst, coll.ncol
    M = N * m
    ncore = prob.G * n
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
        C = as_blockdiag(A, M, n)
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
    cols_l += [ar, (prob.G - 1) * n + ar]
    data_l += [np.ones(n), -np.ones(n)]
    J = sp.csr_matrix((np.concatenate(data_l), (np.concatenate(rows_l),
                                                 np.concatenate(cols_l))),
                      shape=(ncore, ncore + 2))
    return SparseLinearization(prob, J)
