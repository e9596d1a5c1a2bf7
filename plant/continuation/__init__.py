"""Numerical continuation of equilibria and periodic orbits of ``dx/dt = f(x, p)``.

What this package owns: pure numerics for one-parameter families of solutions, the way
AUTO / MATCONT compute them (Doedel; Kuznetsov, *Elements of Applied Bifurcation Theory*,
ch. 10).  It imports numpy and scipy only -- nothing of ``plant`` above it (no model, no
rotor, no CMR): the rotor's use of it lives in :mod:`plant.rotor_continuation`.

Layers, bottom up:

* :mod:`.problem` -- the problem protocol (:class:`ContinuationProblem`, the implementer's
  contract: residual, Jacobian as bordered solves, start, metric, point record, refinement);
* :mod:`.arclength` -- Keller's pseudo-arclength predictor, Newton(-chord) corrector with its
  rounding floor, tangent, step control, Illinois root finding;
* :mod:`.events`, :mod:`.detectors`, :mod:`.status` -- test functions and the events they
  locate (LP, H, PD, NS, BP, parameter bounds, limits), the typed end reasons;
* :mod:`.driver` -- :func:`follow`, the one continuation loop;
* the two problems: :mod:`.equilibria` (:func:`continue_equilibria`, with :mod:`.hopf`) and
  periodic orbits by orthogonal collocation with Gauss--Legendre points and mesh adaptation
  (:mod:`.periodic_problem`, :mod:`.periodic_linear`, :mod:`.collocation`, :mod:`.cyclic`,
  :mod:`.kinematic`, :mod:`.floquet`; entry points :func:`continue_periodic_orbits` and
  :func:`refine_periodic_orbit` in :mod:`.periodic`).
"""

from .collocation import Collocation, adapt_mesh, uniform_mesh
from .detectors import FloquetDetector, FoldDetector, HopfDetector, Limit, ParameterBound
from .driver import Branch, DriverSettings, StartError, follow
from .equilibria import (
    EquilibriumBranch,
    EquilibriumOptions,
    EquilibriumPoint,
    EquilibriumProblem,
    FoldPoint,
    HopfPoint,
    continue_equilibria,
)
from .events import Crossing, Detector, Event, Sample
from .floquet import classify_crossings, crossing_counts, split_trivial
from .orbits import CycleSeed, PeriodicBranch, PeriodicOrbit, PeriodicPoint, PeriodicSpecialPoint
from .periodic import continue_periodic_orbits, refine_periodic_orbit
from .periodic_options import PeriodicOptions
from .periodic_problem import PeriodicProblem
from .problem import ContinuationProblem, Linearization, Start
from .status import EventKind, Status

__all__ = [
    "Branch",
    "Collocation",
    "ContinuationProblem",
    "Crossing",
    "CycleSeed",
    "Detector",
    "DriverSettings",
    "EquilibriumBranch",
    "EquilibriumOptions",
    "EquilibriumPoint",
    "EquilibriumProblem",
    "Event",
    "EventKind",
    "FloquetDetector",
    "FoldDetector",
    "FoldPoint",
    "HopfDetector",
    "HopfPoint",
    "Limit",
    "Linearization",
    "ParameterBound",
    "PeriodicBranch",
    "PeriodicOptions",
    "PeriodicOrbit",
    "PeriodicPoint",
    "PeriodicProblem",
    "PeriodicSpecialPoint",
    "Sample",
    "Start",
    "StartError",
    "Status",
    "adapt_mesh",
    "classify_crossings",
    "continue_equilibria",
    "continue_periodic_orbits",
    "crossing_counts",
    "follow",
    "refine_periodic_orbit",
    "split_trivial",
    "uniform_mesh",
]
