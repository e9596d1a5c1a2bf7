"""The problem protocol of the continuation driver: what a problem provides, what the driver promises.

This is the implementer's contract, in the manner of :class:`scipy.integrate.OdeSolver`: subclass
:class:`ContinuationProblem`, implement the abstract methods, and :func:`.driver.follow` continues
the branch.  Equilibria (:class:`.equilibria.EquilibriumProblem`) and periodic orbits
(:class:`.periodic_problem.PeriodicProblem`) are the two problems of this package.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar

import numpy as np

__all__ = ["ContinuationProblem", "Linearization", "P", "Start"]

P = TypeVar("P")  # the problem's point record (what is monitored at a point)


class Linearization(Protocol):
    """``J(u) = dF/du`` (``N x (N+1)``) at one point, factorised in the problem's own structure."""

    def solve(self, rhs: np.ndarray, row: np.ndarray, rhs_row: float) -> np.ndarray:
        """Solve the bordered system ``[J; row^T] z = [rhs; rhs_row]`` (``z`` has ``N+1`` entries)."""
        ...


@dataclass(frozen=True)
class Start:
    """The first point: a guess ``u``, the border ``row . u = value`` that closes the first Newton
    solve (e.g. ``p = p0``), the vector ``direction`` the first tangent is oriented along, and the
    message of the error raised if that solve fails."""

    u: np.ndarray
    row: np.ndarray
    value: float
    direction: np.ndarray
    failure: str


class ContinuationProblem(ABC, Generic[P]):
    """Base class of continuation problems ``F(u) = 0``, ``F: R^(N+1) -> R^N``.

    The unknowns are ``u = (y, p)`` with the continuation parameter **last** (``u[-1] = p``);
    the solution set is followed as a curve by pseudo-arclength continuation (Keller;
    Kuznetsov, *Elements of Applied Bifurcation Theory*, sec. 10.2).

    **What a problem must implement**

    ``residual(u)``
        ``F(u)``, shape ``(N,)``. Non-finite values mark a point that cannot be computed (the
        corrector then fails and the step is halved).
    ``_linearize(u)``
        The Jacobian ``J = dF/du`` at ``u`` as a :class:`Linearization`. Its structure is the
        problem's choice (a dense LU of ``[f_x f_p]``, one sparse LU, Doedel's condensation of the
        collocation blocks, ...): the driver never sees ``J``, only bordered solves
        ``[J; r^T] z = [b; beta]``. :class:`.arclength.BorderedFactor` turns one factorisation
        into solves for any border. Call it through :meth:`linearize`, which counts.
    ``metric()``
        The positive diagonal ``W`` (``N+1``) of the inner product that measures a step:
        pseudo-arclength ``s = <t, u - u_k>_W``, the tangent is a unit vector in ``W``, step
        sizes and ``step_min``/``step_max`` are in this norm (the L2 norm of the orbit plus the
        period and ``p`` for cycles, as in AUTO).
    ``converged(u, du, floor)``
        Whether the Newton correction ``du`` that gave ``u`` is small enough. ``floor`` is the
        size of a correction that is only rounding noise (:func:`.arclength.rounding_floor`,
        from :attr:`row_scale`; 0 without it): a tolerance tighter than it must be relaxed by it.
    ``start()``
        The first point (:class:`Start`). The driver corrects it once with its anchored Newton
        settings and orients the first tangent along ``Start.direction``.
    ``point(u, lin)``
        The point record ``P`` of a corrected point: what is monitored there (eigenvalues,
        Floquet multipliers, the orbit, ...). Detectors read it; the branch stores it.

    **What a problem may override**

    ``row_scale``
        ``None``, or per residual row a bound on the magnitude of the terms summed in it at the
        *latest* linearisation (``sum_j |J_ij| max(|u_j|, 1)``); set it in ``_linearize``. The
        corrector derives its rounding floor from it.
    ``accept(u)``
        Called once per accepted point, in branch order, before any trial point of the next
        step (the periodic problem moves its phase condition's reference orbit there).
    ``refine(u, t, step)``
        Called after accepted step number ``step`` (1, 2, ...) unless the branch ends there.
        Return ``None``, or ``(u, t)`` re-discretised (mesh adaptation); the problem's state
        (metric, reference) must then describe the new discretisation. The driver drops its
        chord factorisation and re-reads :meth:`metric`.
    ``compact(point)``
        The record to keep for a point once it is neither the first nor the latest one (default:
        the point itself; the periodic problem drops the orbit when ``store_orbits=False``).

    **What the driver guarantees** (:func:`.driver.follow`)

    * ``residual``/``linearize`` are called at the trial points of the predictor, the corrector
      and the event locators; none of these calls changes what ``residual`` means, only
      :meth:`accept` and :meth:`refine` do.
    * Every stored point satisfies ``converged``; consecutive points are one pseudo-arclength
      step ``h`` apart (``step_min <= |h| <= step_max``, adapted from the first Newton
      correction, halved on failure); tangents are unit in ``W`` and oriented continuously
      (``<t_k, t_(k+1)>_W > 0``).
    * ``point`` is evaluated for every accepted point and for every sample an event locator or
      a detector looks at; events are reported in branch order with the index of the point
      before them, and the branch ends with exactly one :class:`.status.Status`.
    """

    row_scale: np.ndarray | None = None

    def __init__(self) -> None:
        self.n_linearizations = 0

    # -- must implement
    @abstractmethod
    def residual(self, u: np.ndarray) -> np.ndarray:
        """``F(u)``, shape ``(N,)``."""

    @abstractmethod
    def _linearize(self, u: np.ndarray) -> Linearization:
        """``dF/du`` at ``u``, factorised."""

    @abstractmethod
    def metric(self) -> np.ndarray:
        """Diagonal of ``W``: ``<a, b>_W = sum(W a b)``."""

    @abstractmethod
    def converged(self, u: np.ndarray, du: np.ndarray, floor: float) -> bool:
        """Whether the correction ``du`` (which gave ``u``) is within the tolerance (+ ``floor``)."""

    @abstractmethod
    def start(self) -> Start:
        """The first point's guess, its closing border row and the initial direction."""

    @abstractmethod
    def point(self, u: np.ndarray, lin: Linearization) -> P:
        """The monitored record of the corrected point ``u`` (``lin``: its linearisation)."""

    # -- provided
    def linearize(self, u: np.ndarray) -> Linearization:
        """:meth:`_linearize`, counted in ``n_linearizations`` (the dominant cost)."""
        self.n_linearizations += 1
        return self._linearize(u)

    def accept(self, u: np.ndarray) -> None:  # noqa: B027 (an optional hook, empty by default)
        """``u`` is the branch's newest point."""

    def refine(self, u: np.ndarray, t: np.ndarray, step: int) -> tuple[np.ndarray, np.ndarray] | None:
        """Re-discretise after step ``step``: the new ``(u, t)``, or ``None`` (the default)."""
        return None

    def compact(self, point: P) -> P:
        """The record stored for a point that is neither the first nor the latest."""
        return point
