"""Eigenvalue test functions for Hopf points of equilibria.

A Hopf point (Kuznetsov, *Elements of Applied Bifurcation Theory*, sec. 3.4 and 10.2) is
reported when the number of *complex* eigenvalues of ``f_x`` in the open right half plane changes
together with the total number there, so a neutral saddle or a real pair turning complex is not
one.  It is located on the real part of the crossing eigenvalue, tracked between the two points.
"""

from __future__ import annotations

import numpy as np

__all__ = ["hopf_counts", "hopf_pair", "is_complex", "sorted_eigenvalues", "tracked_eigenvalue"]


def is_complex(lam: np.ndarray) -> np.ndarray:
    """Which eigenvalues are complex (imaginary part above rounding)."""
    return np.abs(lam.imag) > 1e-9 * np.maximum(1.0, np.abs(lam))


def sorted_eigenvalues(A: np.ndarray) -> np.ndarray:
    """Eigenvalues of ``A`` by decreasing real part (then decreasing imaginary part)."""
    lam = np.linalg.eigvals(A)
    return lam[np.lexsort((-lam.imag, -lam.real))]


def hopf_counts(lam: np.ndarray) -> tuple[int, int]:
    """Numbers of eigenvalues in the open right half plane: all, and complex ones."""
    return int(np.sum(lam.real > 0)), int(np.sum((lam.real > 0) & is_complex(lam)))


def hopf_pair(lam_a: np.ndarray, lam_b: np.ndarray) -> tuple[complex, complex] | None:
    """The complex eigenvalue (``Im > 0``) crossing the imaginary axis between a and b."""
    ca = lam_a[is_complex(lam_a) & (lam_a.imag > 0)]
    cb = lam_b[is_complex(lam_b) & (lam_b.imag > 0)]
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


def tracked_eigenvalue(lam: np.ndarray, target: complex) -> complex | None:
    """The complex eigenvalue (``Im > 0``) nearest ``target``; ``None`` if there is none."""
    c = lam[is_complex(lam) & (lam.imag > 0)]
    if c.size == 0:
        return None
    return complex(c[np.argmin(np.abs(c - target))])
