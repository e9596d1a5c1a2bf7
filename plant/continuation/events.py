"""Detectors and events: the one interface through which the driver finds things on a branch.

A :class:`Detector` owns a test function ``g`` (Kuznetsov, *Elements of Applied Bifurcation
Theory*, sec. 10.2: a fold is a zero of the tangent's ``p``-component, a Hopf point a zero of the
real part of the critical eigenvalue, ...).  Between two accepted points ``a`` and ``b`` the driver
asks it for its :class:`Crossing` s (``g(a)`` and ``g(b)`` of opposite signs, or a terminal test
that has become ``<= 0``), locates each zero on the branch -- Illinois regula falsi on the
arclength for a nonlinear ``g``, one anchored Newton solve for an affine one -- and records an
:class:`Event`.  Test functions see :class:`Sample` s: corrected points whose linearisation,
tangent and point record are computed on first use.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic

import numpy as np

from .arclength import tangent
from .problem import ContinuationProblem, Linearization, P
from .status import EventKind, Status

__all__ = ["Crossing", "Detector", "Event", "Sample", "TestFunction"]


class Sample(Generic[P]):
    """A corrected point ``u`` of the branch; ``lin``, ``tangent`` and ``point`` are computed once, on use.

    ``t_ref`` orients the tangent (the previous point's tangent).  Values passed to the
    constructor are taken as they are.
    """

    __slots__ = ("_lin", "_point", "_problem", "_t", "t_ref", "u")

    def __init__(self, problem: ContinuationProblem[P], u: np.ndarray, t_ref: np.ndarray, *,
                 lin: Linearization | None = None, tangent: np.ndarray | None = None,
                 point: P | None = None):
        self._problem, self.u, self.t_ref = problem, u, t_ref
        self._lin, self._t, self._point = lin, tangent, point

    @property
    def p(self) -> float:
        """The parameter ``u[-1]``."""
        return float(self.u[-1])

    @property
    def lin(self) -> Linearization:
        """The problem's linearisation at ``u``."""
        if self._lin is None:
            self._lin = self._problem.linearize(self.u)
        return self._lin

    @property
    def tangent(self) -> np.ndarray:
        """The unit tangent at ``u``, oriented along ``t_ref``."""
        if self._t is None:
            self._t = tangent(self._problem, self.lin, self.t_ref)
        return self._t

    @property
    def point(self) -> P:
        """The problem's point record at ``u``."""
        if self._point is None:
            self._point = self._problem.point(self.u, self.lin)
        return self._point


TestFunction = Callable[[Sample[Any], float], "tuple[float, complex] | None"]
"""``g(sample, fraction) -> (value, critical)``: the test function at a corrected sample that lies a
``fraction`` (in [0, 1]) of the way from ``a`` to ``b``, and the critical quantity there (the
eigenvalue or multiplier tracked, the tangent component, ...); ``None`` if it cannot be evaluated."""


@dataclass(frozen=True)
class Crossing:
    """A zero of a detector's test function between two accepted points ``a`` and ``b``.

    ``g_a``, ``g_b``: the test function at the two points; ``critical_b``: the critical quantity at
    ``b`` (reported if the zero cannot be located).  Exactly one of ``test`` (a nonlinear test
    function, located by regula falsi) and ``form`` (``(row, c)``: the affine test function
    ``g(u) = c - row . u``, located exactly by one Newton solve with ``row`` as the border) is set.
    """

    kind: EventKind
    g_a: float
    g_b: float
    test: TestFunction | None = None
    form: tuple[np.ndarray, float] | None = None
    critical_b: complex = complex(np.nan)
    label: str = ""

    def __post_init__(self) -> None:
        if (self.test is None) == (self.form is None):
            raise ValueError("a Crossing needs exactly one of test and form")


@dataclass(frozen=True)
class Event(Generic[P]):
    """A located event: ``kind``, where (``sample``, ``s`` along the step after branch point
    ``index``), the test function's ``value`` there, the ``critical`` quantity, whether the locator
    converged (``located``; otherwise ``sample`` is the point after the zero), and for terminal
    events the :class:`.status.Status` the branch ended with."""

    kind: EventKind
    label: str
    index: int
    s: float
    sample: Sample[P]
    value: float
    critical: complex
    located: bool
    status: Status | None = None

    @property
    def p(self) -> float:
        """The parameter at the event."""
        return self.sample.p

    @property
    def point(self) -> P:
        """The problem's point record at the event."""
        return self.sample.point

    @property
    def terminal(self) -> bool:
        """Whether the branch ended at this event."""
        return self.status is not None


class Detector(ABC):
    """One test function and the events it finds.

    ``terminal``: the branch ends at the first event (its test function is positive inside the
    admissible region and the event is the first point where it is ``<= 0``); ``status`` is then
    the :class:`.status.Status` the branch ends with.  ``linear``: the test function is affine in
    ``u`` and reads nothing but ``Sample.u``; a terminal linear detector is evaluated on the
    corrector's point before anything else and its located point *replaces* that point (the
    branch lands exactly on a parameter bound).  Non-terminal detectors report a crossing when
    the test function changes sign strictly between the two points.
    """

    terminal: bool = False
    linear: bool = False
    status: Status | None = None

    @abstractmethod
    def crossings(self, a: Sample[Any], b: Sample[Any]) -> list[Crossing]:
        """The zeros of the test function(s) between the accepted point ``a`` and the new point ``b``."""
