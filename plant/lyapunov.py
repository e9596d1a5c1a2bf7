"""First Lyapunov coefficient by Kuznetsov's projection formula: an oracle independent of the CMR.

For x' = J x + G(x) at a Hopf point, J q = i w q, p^H q = 1 (Kuznetsov 2004, Eq. 3.20; MatCont):

    c1 = 1/2 <p, C(q,q,qb) - 2 B(q, J^-1 B(q,qb)) + B(qb, (2iw - J)^-1 B(q,q))>,  l1 = Re(c1)/w,

with B and C the second and third derivatives of G. For the pencil B_m z' = A z + F(z) used here,
J = B_m^-1 A and G = B_m^-1 F, so <p, B_m^-1 v> = psi^H v with psi^H B_m q = 1,
J^-1 B_m^-1 = A^-1 and (2iw - J)^-1 B_m^-1 = (2iw B_m - A)^-1. The multilinear forms are exact
directional derivatives of F, taken with jets in 2 and 3 directions (not the CMR's composition).

Layer 1 (reduction core): may import layers 0-1 (jets, reduction core).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse.linalg as spla

from plant.cmr import Nonlinearity
from plant.jets import JetSpace


def multilinear(F: Nonlinearity, n: int, vectors: list[np.ndarray]) -> np.ndarray:
    """d^k F / (ds_1 ... ds_k) of F(s_1 v_1 + ... + s_k v_k) at 0: the k-linear form F^(k)(v_1, ..., v_k)."""
    k = len(vectors)
    space = JetSpace(k, k)
    w = np.zeros((n, space.size), dtype=complex)
    for i, v in enumerate(vectors):
        e = [0] * k
        e[i] = 1
        w[:, space.index(tuple(e))] = v
    out = F(space, w)
    return out[:, space.index(tuple([1] * k))]  # the coefficient of s_1...s_k is the mixed derivative


def first_lyapunov(A, B, F: Nonlinearity, omega: float, q: np.ndarray, psi: np.ndarray) -> tuple[complex, float]:
    """(c1, l1) by Kuznetsov's formula; q, psi normalized with psi^H B q = 1."""
    n = A.shape[0]
    qb = np.conj(q)
    B2 = lambda u, v: multilinear(F, n, [u, v])  # noqa: E731
    C3 = multilinear(F, n, [q, q, qb])
    h11 = spla.spsolve(A.tocsc().astype(complex), B2(q, qb))  # J^-1 G2(q, qb)
    h20 = spla.spsolve((2j * omega * B - A).tocsc().astype(complex), B2(q, q))
    ps = np.conj(psi)
    c1 = 0.5 * (ps @ C3 - 2.0 * (ps @ B2(q, h11)) + ps @ B2(qb, h20))
    return complex(c1), float(c1.real / omega)
