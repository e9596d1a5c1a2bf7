"""Interval blocks of the collocation Jacobian for a mechanical (second-order) system.

A mechanical system in first-order form, ``x = (q, v)`` with ``q' = K v`` (``K`` constant,
e.g. the identity or a scaling), has position rows that are linear and exact.  On one
collocation interval (Gauss points ``k``, nodes ``i = 0..m``, local time ``s``) the Newton
block acting on the nodes ``1..m`` reads

    sum_i D1[k,i] zq_i - hT sum_i L1[k,i] K zv_i                      = rq_k
    sum_i D1[k,i] zv_i - hT sum_i L1[k,i] (Avq_k zq_i + Avv_k zv_i)   = rv_k

(``D1``, ``L1``: the derivative and value matrices of the Lagrange basis on nodes ``1..m``,
``A_k``: the Jacobian ``f_x`` at Gauss point ``k``).  The first equation gives
``zq = D1^{-1} rq + hT (D1^{-1} L1 (x) K) zv`` in closed form (``D1`` is ``m x m``), so only
the velocity Schur complement

    Sv[(k,c),(i,b)] = D1[k,i] delta_cb - hT L1[k,i] Avv_k - (hT)^2 P[k,i] Avq_k K,   P = L1 D1^{-1} L1,

of size ``m n_v`` is factorised by LU, with right-hand side ``rv_k + hT Avq_k (L1 D1^{-1} rq)_k``.
For ``n_v = n/2`` the dense LU work falls 8-fold and each solve 4-fold; the result is the
same linear algebra (Doedel's condensation of parameters, AUTO-07P manual), re-ordered.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

__all__ = ["KinematicIntervals", "kinematic_coupling"]

_getrf = sla.get_lapack_funcs("getrf", dtype=np.float64)
_getrs = sla.get_lapack_funcs("getrs", dtype=np.float64)


def kinematic_coupling(A: np.ndarray, nq: int) -> np.ndarray | None:
    """``K`` if every Jacobian in ``A`` ``(..., n, n)`` has position rows ``[0, K]``, else ``None``."""
    flat = A.reshape(-1, A.shape[-2], A.shape[-1])
    if np.any(flat[:, :nq, :nq]):
        return None
    K = flat[0, :nq, nq:]
    if not np.array_equal(flat[:, :nq, nq:], np.broadcast_to(K, flat[:, :nq, nq:].shape)):
        return None
    return K.copy()


class KinematicIntervals:
    """LU factors of the ``N`` interval blocks (nodes ``1..m``) with the positions eliminated.

    ``D``, ``L``: the collocation's ``(m, m+1)`` derivative and value matrices; ``A``: Jacobians at
    the Gauss points ``(N, m, n, n)``; ``hT``: interval length times period ``(N,)``; ``nq``: number
    of position states (the first ones); ``K``: ``(nq, n - nq)``, ``q' = K v``.
    """

    def __init__(self, D: np.ndarray, L: np.ndarray, A: np.ndarray, hT: np.ndarray, nq: int,
                 K: np.ndarray):
        N, m, n, _ = A.shape
        nv = n - nq
        self.N, self.m, self.n, self.nq = N, m, n, nq
        D1, L1 = D[:, 1:], L[:, 1:]
        Di = np.linalg.inv(D1)
        self.Qm = L1 @ Di  # (m, m): values at the Gauss points of D1^{-1} rq
        self.Di = Di
        self.DiL1 = Di @ L1
        P = L1 @ self.DiL1
        self.K = K
        self.hT = np.asarray(hT, dtype=float)
        self.Avq = np.ascontiguousarray(A[:, :, nq:, :nq])  # (N, m, nv, nq)
        Avv = A[:, :, nq:, nq:]
        AK = self.Avq @ K  # (N, m, nv, nv)
        h1 = self.hT[:, None, None, None, None]
        Sv = -(h1 * L1[None, :, None, :, None]) * Avv[:, :, :, None, :]
        Sv -= (h1 * h1 * P[None, :, None, :, None]) * AK[:, :, :, None, :]
        Sv += np.einsum("ki,cb->kcib", D1, np.eye(nv))[None]
        Sv = Sv.reshape(N, m * nv, m * nv)
        self.lu: list[tuple[np.ndarray, np.ndarray]] = []
        for j in range(N):
            lu, piv, info = _getrf(Sv[j], overwrite_a=True)
            if info < 0:
                raise RuntimeError(f"LAPACK getrf failed on interval {j} (info={info})")
            self.lu.append((lu, piv))

    def solve(self, r: np.ndarray) -> np.ndarray:
        """``z`` with ``Cz_j z_j = r_j`` for every interval; ``r`` ``(N, m n)`` or ``(N, m n, k)``."""
        N, m, n, nq = self.N, self.m, self.n, self.nq
        vec = r.ndim == 2
        R = r.reshape(N, m, n, -1)
        k = R.shape[-1]
        nv = n - nq
        rq, rv = R[:, :, :nq, :], R[:, :, nq:, :]
        hT = self.hT[:, None, None, None]

        def mix(C: np.ndarray, X: np.ndarray) -> np.ndarray:  # sum_l C[k, l] X[j, l] (BLAS, not einsum)
            return np.matmul(C, X.reshape(N, m, -1)).reshape(X.shape)

        rhs = (rv + hT * (self.Avq @ mix(self.Qm, rq))).reshape(N, m * nv, k)
        zv = np.empty_like(rhs)
        for j, (lu, piv) in enumerate(self.lu):
            zv[j] = _getrs(lu, piv, rhs[j])[0]
        zv = zv.reshape(N, m, nv, k)
        z = np.empty((N, m, n, k))
        z[:, :, :nq] = mix(self.Di, rq) + hT * mix(self.DiL1, self.K @ zv)
        z[:, :, nq:] = zv
        z = z.reshape(N, m * n, k)
        return z[:, :, 0] if vec else z
