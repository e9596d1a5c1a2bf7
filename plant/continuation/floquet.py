"""Floquet multipliers of collocated cycles and the bifurcation test functions.

The multipliers are the eigenvalues of the monodromy matrix of the *collocation*
discretisation of the variational equation ``y' = T f_x(x(t), p) y``: eliminating
the interior nodes of interval ``j`` of the collocation Jacobian gives the
interval transfer matrix ``G_j`` (``y(t_{j+1}) = G_j y(t_j)``), and the monodromy
is ``M = G_{ntst-1} ... G_0`` (Doedel's condensation of parameters, the method of
AUTO; see Fairgrieve & Jepson, SIAM J. Numer. Anal. 28 (1991) 1446 for its
accuracy).  For large ``n`` only the ``k`` largest multipliers are computed by
ARPACK on the operator ``v -> M v``.

Bifurcations of cycles (Kuznetsov, *Elements of Applied Bifurcation Theory*,
ch. 5 & 10): fold (LP, a real multiplier through +1; located on the tangent),
period doubling (PD, a real multiplier through -1) and Neimark--Sacker (NS, a
complex pair through the unit circle).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.sparse.linalg as spla

__all__ = [
    "classify_crossings",
    "critical_pair",
    "crossing_counts",
    "monodromy",
    "multipliers_arpack",
    "multipliers_dense",
    "split_trivial",
    "crossing_value",
    "tracked_multiplier",
]

IMAG_TOL = 1e-9


def monodromy(G: np.ndarray) -> np.ndarray:
    """``M = G[-1] @ ... @ G[0]`` for interval transfer matrices ``G`` ``(ntst, n, n)``."""
    M = G[0].copy()
    for Gj in G[1:]:
        M = Gj @ M
    return M


def _sort(mu: np.ndarray) -> np.ndarray:
    mu = np.asarray(mu, dtype=complex)
    return mu[np.argsort(-np.abs(mu), kind="stable")]


def multipliers_dense(G: np.ndarray) -> np.ndarray:
    """All ``n`` multipliers, sorted by decreasing modulus."""
    return _sort(np.linalg.eigvals(monodromy(G)))


def multipliers_arpack(
    apply_m: Callable[[np.ndarray], np.ndarray], n: int, k: int
) -> np.ndarray:
    """The ``k`` largest-modulus multipliers of ``v -> M v`` (ARPACK), sorted.

    If ARPACK does not converge (tight clusters), ``M`` is formed column by column
    and all its eigenvalues computed densely.
    """
    if k >= n - 1:
        M = np.column_stack([apply_m(e) for e in np.eye(n)])
        return _sort(np.linalg.eigvals(M))
    op = spla.LinearOperator((n, n), matvec=apply_m, dtype=float)
    try:
        vals = spla.eigs(op, k=k, which="LM", tol=1e-12, return_eigenvectors=False,
                         ncv=min(n, max(3 * k, 40)), maxiter=30)
    except spla.ArpackNoConvergence:
        # clustered multipliers (slow modes near 1): fall back to the full monodromy
        M = np.column_stack([apply_m(e) for e in np.eye(n)])
        vals = _sort(np.linalg.eigvals(M))[:k]
    return _sort(vals)


def split_trivial(mu: np.ndarray) -> tuple[complex, np.ndarray]:
    """The multiplier closest to 1 (the trivial one) and the remaining ones."""
    mu = np.asarray(mu, dtype=complex)
    if mu.size == 0:
        return complex(np.nan), mu
    i = int(np.argmin(np.abs(mu - 1.0)))
    return complex(mu[i]), np.delete(mu, i)


def _is_real(mu: np.ndarray) -> np.ndarray:
    return np.abs(mu.imag) <= IMAG_TOL * np.maximum(1.0, np.abs(mu))


def crossing_counts(nontrivial: np.ndarray) -> dict[str, int]:
    """Numbers of nontrivial multipliers outside the unit circle, by kind."""
    mu = np.asarray(nontrivial, dtype=complex)
    out = np.abs(mu) > 1.0
    real = _is_real(mu)
    return {
        "unstable": int(np.sum(out)),
        "real_neg": int(np.sum(out & real & (mu.real < 0))),
        "real_pos": int(np.sum(out & real & (mu.real > 0))),
        "complex": int(np.sum(out & ~real)),
    }


def classify_crossings(nontrivial_a: np.ndarray, nontrivial_b: np.ndarray) -> list[str]:
    """Bifurcations of cycles between two points from their nontrivial multipliers.

    ``'PD'``: a real multiplier crossed -1; ``'NS'``: a complex pair crossed the
    unit circle; ``'BP'``: a real multiplier crossed +1 (a fold of cycles also
    shows up here; folds are detected and located on the tangent instead).
    A change of kind outside the circle (two real multipliers > 1 becoming a
    complex pair) is not a bifurcation and is ignored.
    """
    a, b = crossing_counts(nontrivial_a), crossing_counts(nontrivial_b)
    if a["unstable"] == b["unstable"]:
        return []
    found = []
    if a["real_neg"] != b["real_neg"]:
        found.append("PD")
    if a["complex"] != b["complex"]:
        found.append("NS")
    if a["real_pos"] != b["real_pos"]:
        found.append("BP")
    return found


def _select(kind: str, mu: np.ndarray) -> np.ndarray:
    real = _is_real(mu)
    if kind == "PD":
        return mu[real & (mu.real < 0)]
    if kind == "NS":
        return mu[~real & (mu.imag > 0)]
    if kind == "BP":
        return mu[real & (mu.real > 0)]
    raise ValueError(f"kind must be 'PD', 'NS' or 'BP', got {kind!r}")


def critical_pair(kind: str, nontrivial_a: np.ndarray, nontrivial_b: np.ndarray
                  ) -> tuple[complex, complex] | None:
    """The multiplier of type ``kind`` that crosses the circle between a and b.

    On the side where it is outside, it is the one of that type nearest the
    circle; on the other side, the one of that type nearest to it.  ``None`` if
    no such pair exists.
    """
    sa, sb = _select(kind, np.asarray(nontrivial_a, complex)), _select(
        kind, np.asarray(nontrivial_b, complex))
    if sa.size == 0 or sb.size == 0:
        return None
    out_a, out_b = sa[np.abs(sa) > 1], sb[np.abs(sb) > 1]
    if out_b.size > out_a.size:
        mb = out_b[np.argmin(np.abs(out_b))]
        ma = sa[np.argmin(np.abs(sa - mb))]
    elif out_a.size > out_b.size:
        ma = out_a[np.argmin(np.abs(out_a))]
        mb = sb[np.argmin(np.abs(sb - ma))]
    else:
        return None
    if (abs(ma) - 1.0) * (abs(mb) - 1.0) > 0:
        return None
    return complex(ma), complex(mb)


def tracked_multiplier(kind: str, nontrivial: np.ndarray, target: complex | None = None
                       ) -> np.complexfloating | None:
    """The multiplier of type ``kind`` closest to ``target`` (default: nearest the unit circle).

    ``kind`` is ``'PD'`` (real negative multipliers), ``'NS'`` (complex pairs, ``Im > 0``) or
    ``'BP'`` (real positive); ``None`` if there is no multiplier of that type.
    """
    sel = _select(kind, np.asarray(nontrivial, dtype=complex))
    if sel.size == 0:
        return None
    if target is None:
        return sel[np.argmin(np.abs(np.abs(sel) - 1.0))]
    return sel[np.argmin(np.abs(sel - target))]


def crossing_value(kind: str, nontrivial: np.ndarray, target: complex | None = None
                   ) -> float | None:
    """Signed ``|mu| - 1`` of the multiplier of type ``kind`` tracked near ``target``
    (:func:`tracked_multiplier`); ``None`` if there is no multiplier of that type."""
    mu = tracked_multiplier(kind, nontrivial, target)
    return None if mu is None else float(abs(mu) - 1.0)
