"""The detectors of this package: folds, Hopf points, bifurcations of cycles, bounds and limits.

Test functions (Kuznetsov, *Elements of Applied Bifurcation Theory*, sec. 10.2 and 10.3):

* LP: the ``p``-component of the tangent, ``dp/ds`` (:class:`FoldDetector`);
* H: the real part of the complex eigenvalue that crosses the imaginary axis (:class:`HopfDetector`,
  point records with ``eigenvalues``);
* PD, NS, BP: ``|mu| - 1`` of the real negative / complex / real positive Floquet multiplier that
  crosses the unit circle (:class:`FloquetDetector`, point records with ``multipliers``);
* a bound on ``p``: the affine ``side (bound - p)`` (:class:`ParameterBound`, terminal);
* a limit on a monitored quantity: ``margin(point)``, positive inside (:class:`Limit`, terminal:
  the amplitude bound of cycles, a journal touching the bearing wall, ...).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any, Protocol

import numpy as np

from . import floquet as fl
from .events import Crossing, Detector, Sample
from .hopf import hopf_counts, hopf_pair, tracked_eigenvalue
from .status import EventKind, Status

__all__ = ["FloquetDetector", "FoldDetector", "HopfDetector", "Limit", "ParameterBound"]


class _HasEigenvalues(Protocol):
    eigenvalues: np.ndarray


class _HasMultipliers(Protocol):
    multipliers: np.ndarray


def _dp_ds(sample: Sample[Any], fraction: float) -> tuple[float, complex]:
    v = float(sample.tangent[-1])
    return v, v


class FoldDetector(Detector):
    """LP: ``dp/ds`` (the tangent's last component) changes sign."""

    def crossings(self, a: Sample[Any], b: Sample[Any]) -> list[Crossing]:
        ga, gb = float(a.tangent[-1]), float(b.tangent[-1])
        if ga * gb < 0:
            return [Crossing(EventKind.LP, ga, gb, test=_dp_ds, critical_b=gb, label="LP")]
        return []


class HopfDetector(Detector):
    """H: a complex pair of ``f_x`` crosses the imaginary axis (counts in :mod:`.hopf`); the test
    function is the real part of that eigenvalue, tracked from ``a``'s value to ``b``'s."""

    def crossings(self, a: Sample[_HasEigenvalues], b: Sample[_HasEigenvalues]) -> list[Crossing]:
        lam_a, lam_b = a.point.eigenvalues, b.point.eigenvalues
        ca, cb = hopf_counts(lam_a), hopf_counts(lam_b)
        pair = hopf_pair(lam_a, lam_b)
        if ca[0] == cb[0] or ca[1] == cb[1] or pair is None:
            return []
        la, lb = pair

        def g(sample: Sample[_HasEigenvalues], fraction: float) -> tuple[float, complex] | None:
            val = tracked_eigenvalue(sample.point.eigenvalues, la + (lb - la) * fraction)
            return None if val is None else (val.real, val)

        return [Crossing(EventKind.H, la.real, lb.real, test=g, critical_b=lb, label="H")]


class FloquetDetector(Detector):
    """PD / NS / BP of cycles (:func:`.floquet.classify_crossings`); the test function is
    ``|mu| - 1`` of the crossing multiplier, tracked from ``a``'s value to ``b``'s."""

    def __init__(self, kinds: Iterable[str] = ("PD", "NS")):
        self.kinds = tuple(kinds)
        for k in self.kinds:
            if k not in ("PD", "NS", "BP"):
                raise ValueError(f"FloquetDetector kinds must be among ('PD', 'NS', 'BP'), got {k!r}")

    def crossings(self, a: Sample[_HasMultipliers], b: Sample[_HasMultipliers]) -> list[Crossing]:
        _, nt_a = fl.split_trivial(a.point.multipliers)
        _, nt_b = fl.split_trivial(b.point.multipliers)
        out = []
        for kind in fl.classify_crossings(nt_a, nt_b):
            if kind not in self.kinds:
                continue
            pair = fl.critical_pair(kind, nt_a, nt_b)
            if pair is None:
                continue
            ma, mb = pair

            def g(sample: Sample[_HasMultipliers], fraction: float, kind: str = kind,
                  ma: complex = ma, mb: complex = mb) -> tuple[float, complex] | None:
                nt = fl.split_trivial(sample.point.multipliers)[1]
                mu = fl.tracked_multiplier(kind, nt, ma + (mb - ma) * fraction)
                return None if mu is None else (float(abs(mu) - 1.0), complex(mu))

            out.append(Crossing(EventKind(kind), abs(ma) - 1.0, abs(mb) - 1.0, test=g,
                                critical_b=mb, label=kind))
        return out


class ParameterBound(Detector):
    """Terminal: ``p`` reaches ``bound`` from below (``side = +1``, an upper bound) or from above
    (``side = -1``).  The test function ``side (bound - p)`` is affine, so the branch lands on
    ``p = bound`` exactly."""

    terminal = True
    linear = True

    def __init__(self, bound: float, side: int, label: str = ""):
        if side not in (1, -1):
            raise ValueError(f"side must be +1 or -1, got {side!r}")
        if not np.isfinite(bound):
            raise ValueError(f"bound must be finite, got {bound!r}")
        self.bound, self.side = float(bound), side
        self.status = Status.UPPER_BOUND if side > 0 else Status.LOWER_BOUND
        self.label = label or ("p_max" if side > 0 else "p_min")

    def crossings(self, a: Sample[Any], b: Sample[Any]) -> list[Crossing]:
        g_b = self.side * (self.bound - b.p)
        if g_b > 0:
            return []
        row = np.zeros(b.u.size)
        row[-1] = 1.0
        return [Crossing(EventKind.BOUND, self.side * (self.bound - a.p), g_b, form=(row, self.bound),
                         critical_b=b.p, label=self.label)]


class Limit(Detector):
    """Terminal: ``margin(point)`` (positive inside the admissible region) reaches 0.

    The branch ends at the first point where ``margin <= 0``; the zero itself is located on the
    branch and reported as the end event.
    """

    terminal = True
    status = Status.LIMIT

    def __init__(self, label: str, margin: Callable[[Any], float]):
        self.label, self.margin = label, margin

    def _test(self, sample: Sample[Any], fraction: float) -> tuple[float, complex]:
        v = float(self.margin(sample.point))
        return v, v

    def crossings(self, a: Sample[Any], b: Sample[Any]) -> list[Crossing]:
        g_b = float(self.margin(b.point))
        if g_b > 0:
            return []
        return [Crossing(EventKind.LIMIT, float(self.margin(a.point)), g_b, test=self._test,
                         critical_b=g_b, label=self.label)]
