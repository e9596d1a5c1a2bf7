"""Records of periodic orbits: seeds, collocated orbits, branch points, special points, branches."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .collocation import Collocation
from .events import Event
from .status import EventKind, Status

__all__ = ["CycleSeed", "PeriodicBranch", "PeriodicOrbit", "PeriodicPoint", "PeriodicSpecialPoint"]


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
    """A located bifurcation of cycles: ``kind`` in ``'LP'``, ``'PD'``, ``'NS'``, ``'BP'`` (an
    :class:`.status.EventKind`, equal to those strings).

    ``index``: the branch point after which it lies; ``located``: whether the
    locator converged (otherwise the nearest evaluated point is reported).
    """

    kind: EventKind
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
    ``status``: why the continuation stopped, ``message``: that in words, ``end``: the
    terminal event (a bound landed on, a limit located) or ``None``; ``n_linearizations``:
    Jacobian evaluations + factorisations used (the dominant cost).
    """

    points: list[PeriodicPoint]
    special: list[PeriodicSpecialPoint] = field(default_factory=list)
    status: Status = Status.MAX_STEPS
    n_linearizations: int = 0
    message: str = ""
    end: Event[PeriodicPoint] | None = None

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

