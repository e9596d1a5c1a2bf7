"""Truncated multivariate Taylor series ("jets") with numpy coefficients.

A :class:`Jet` holds the coefficients of a polynomial in ``nvar`` variables truncated at total
degree ``order``; coefficients may carry trailing batch axes (e.g. one per bearing) and may be
complex. Arithmetic (+, -, *, /, ** real, sqrt) follows power-series rules, so a force law written
with plain operators evaluates on floats, numpy arrays and jets alike. The CMR uses it to get the
higher-order terms of Eq. (9) automatically, at any order, instead of coefficient tables.

Layer 0 (jets): imports nothing of plant.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from itertools import combinations_with_replacement

import numpy as np


@dataclass(frozen=True)
class JetSpace:
    """The monomial basis of ``nvar`` variables up to total degree ``order`` (graded order)."""

    nvar: int
    order: int

    @property
    def exponents(self) -> np.ndarray:
        return _exponents(self.nvar, self.order)

    @property
    def size(self) -> int:
        return len(self.exponents)

    @property
    def degrees(self) -> np.ndarray:
        return self.exponents.sum(axis=1)

    def index(self, exponent: tuple[int, ...]) -> int:
        return _index_map(self.nvar, self.order)[tuple(exponent)]

    def product_table(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return _product_table(self.nvar, self.order)


@lru_cache(maxsize=64)
def _exponents(nvar: int, order: int) -> np.ndarray:
    rows = []
    for deg in range(order + 1):
        for combo in combinations_with_replacement(range(nvar), deg):
            e = [0] * nvar
            for v in combo:
                e[v] += 1
            rows.append(e)
    # graded, and within a degree lexicographically descending in the first variable
    out = np.array(rows, dtype=np.int64).reshape(-1, nvar)
    keys = [(int(r.sum()), tuple(-x for x in r)) for r in out]
    order_idx = sorted(range(len(out)), key=lambda i: keys[i])
    return out[order_idx]


@lru_cache(maxsize=64)
def _index_map(nvar: int, order: int) -> dict[tuple[int, ...], int]:
    return {tuple(int(x) for x in e): i for i, e in enumerate(_exponents(nvar, order))}


@lru_cache(maxsize=64)
def _product_table(nvar: int, order: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs (a, b) of monomials with deg(a)+deg(b) <= order, sorted by the product monomial a*b,
    and ``starts``: where each product monomial's run of pairs begins (for ``np.add.reduceat``)."""
    ex = _exponents(nvar, order)
    imap = _index_map(nvar, order)
    deg = ex.sum(axis=1)
    ia, ib, ic = [], [], []
    for a in range(len(ex)):
        for b in range(len(ex)):
            if deg[a] + deg[b] <= order:
                ia.append(a)
                ib.append(b)
                ic.append(imap[tuple(int(x) for x in ex[a] + ex[b])])
    ic_arr = np.array(ic)
    by_product = np.argsort(ic_arr, kind="stable")
    starts = np.searchsorted(ic_arr[by_product], np.arange(len(ex)))  # every monomial is 1*itself
    return np.array(ia)[by_product], np.array(ib)[by_product], starts


class Jet:
    """A truncated Taylor series; ``coef`` has shape ``(space.size, *batch)``."""

    __array_priority__ = 1000  # make numpy defer to Jet's reflected operators

    def __init__(self, space: JetSpace, coef: np.ndarray):
        self.space = space
        self.coef = coef

    # construction -------------------------------------------------------------------------
    @classmethod
    def constant(cls, space: JetSpace, value, batch_shape: tuple[int, ...] = ()) -> Jet:
        value = np.asarray(value)
        shape = (space.size, *np.broadcast_shapes(value.shape, batch_shape))
        coef = np.zeros(shape, dtype=np.result_type(value, float))
        coef[0] = value
        return cls(space, coef)

    @classmethod
    def variable(cls, space: JetSpace, i: int, value=0.0) -> Jet:
        """The jet of x_i about ``value``: value + dx_i."""
        j = cls.constant(space, value)
        e = [0] * space.nvar
        e[i] = 1
        j.coef[space.index(tuple(e))] = 1.0
        return j

    @property
    def value(self) -> np.ndarray:
        return self.coef[0]

    def degree_part(self, deg: int) -> np.ndarray:
        return self.coef[self.space.degrees == deg]

    def coefficient(self, exponent: tuple[int, ...]) -> np.ndarray:
        return self.coef[self.space.index(exponent)]

    # arithmetic ----------------------------------------------------------------------------
    def _lift(self, other) -> Jet:
        if isinstance(other, Jet):
            if other.space != self.space:
                raise ValueError("jets from different spaces cannot be combined")
            return other
        return Jet.constant(self.space, other)

    def __add__(self, other) -> Jet:
        if isinstance(other, Jet):
            return Jet(self.space, self.coef + self._lift(other).coef)
        other = np.asarray(other)
        batch = np.broadcast_shapes(self.coef.shape[1:], other.shape)
        coef = np.array(
            np.broadcast_to(_pad(self.coef, len(batch)), (self.space.size, *batch)),
            dtype=np.result_type(self.coef, other),
        )
        coef[0] = coef[0] + other
        return Jet(self.space, coef)

    __radd__ = __add__

    def __neg__(self) -> Jet:
        return Jet(self.space, -self.coef)

    def __sub__(self, other) -> Jet:
        return self + (-other)

    def __rsub__(self, other) -> Jet:
        return (-self) + other

    def __mul__(self, other) -> Jet:
        if not isinstance(other, Jet):
            other = np.asarray(other)
            nb = max(self.coef.ndim - 1, other.ndim)
            return Jet(self.space, _pad(self.coef, nb) * other[None])
        other = self._lift(other)
        nb = max(self.coef.ndim, other.coef.ndim) - 1
        ia, ib, starts = self.space.product_table()
        # take() is ~10x faster than fancy indexing here; reduceat sums each product monomial's run
        prod = _pad(self.coef, nb).take(ia, axis=0) * _pad(other.coef, nb).take(ib, axis=0)
        return Jet(self.space, np.add.reduceat(prod, starts, axis=0))

    __rmul__ = __mul__

    def __truediv__(self, other) -> Jet:
        if not isinstance(other, Jet):
            other = np.asarray(other)
            nb = max(self.coef.ndim - 1, other.ndim)
            return Jet(self.space, _pad(self.coef, nb) / other[None])
        return self * other ** -1.0

    def __rtruediv__(self, other) -> Jet:
        return (self ** -1.0) * other

    def __pow__(self, alpha) -> Jet:
        if isinstance(alpha, int) and alpha >= 0:
            out = Jet.constant(self.space, np.ones_like(self.coef[0]))
            for _ in range(alpha):
                out = out * self
            return out
        return self.apply_series(_power_series(float(alpha), self.space.order))

    def sqrt(self) -> Jet:
        return self ** 0.5

    def apply_series(self, series) -> Jet:
        """f(self) for f given as ``series(c0) -> [f(c0), f'(c0)/1!, f''(c0)/2!, ...]``."""
        c0 = self.coef[0]
        taylor = series(c0)
        delta = Jet(self.space, self.coef.copy())
        delta.coef[0] = 0.0
        # Horner on the nilpotent part: f = sum_n a_n delta^n, delta^(order+1) = 0
        out = Jet.constant(self.space, taylor[-1] * np.ones_like(c0))
        for a_n in reversed(taylor[:-1]):
            out = out * delta
            out.coef[0] = out.coef[0] + a_n
        return out


def _pad(coef: np.ndarray, batch_ndim: int) -> np.ndarray:
    """Append singleton batch axes so ``coef`` broadcasts against ``batch_ndim`` batch axes."""
    missing = batch_ndim - (coef.ndim - 1)
    return coef.reshape(coef.shape + (1,) * missing) if missing > 0 else coef


def _power_series(alpha: float, order: int):
    def series(c0):
        c0 = np.asarray(c0)
        if np.any(np.real(c0) <= 0) and not float(alpha).is_integer():
            raise ValueError("non-integer power of a jet needs a positive constant term")
        terms = []
        binom = 1.0
        for n in range(order + 1):
            terms.append(binom * c0 ** (alpha - n))
            binom *= (alpha - n) / (n + 1)
        return terms

    return series


def sqrt(x):
    """sqrt for floats, arrays and jets alike."""
    return x.sqrt() if isinstance(x, Jet) else np.sqrt(x)
