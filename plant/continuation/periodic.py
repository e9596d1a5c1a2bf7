"""Continuation of periodic orbits by orthogonal collocation (AUTO / MATCONT method).

:func:`continue_periodic_orbits` follows the branch of :class:`.periodic_problem.PeriodicProblem`
with the driver of :mod:`.driver` in the L2 metric of the orbit plus ``T`` and ``p``; folds of
cycles (LP) are detected on ``dp/ds``, PD / NS / BP on the Floquet multipliers (:mod:`.floquet`),
and the branch ends at ``p_min`` / ``p_max`` (landed on exactly), past ``max_amplitude``, at a
terminal detector of the caller's, by the callback or after ``max_steps``.
:func:`refine_periodic_orbit` corrects one cycle at fixed ``p``.

References: E. Doedel, AUTO-07P manual; Doedel, Keller & Kernevez, Int. J. Bif. Chaos 1
(1991) 493 & 745; Yu. A. Kuznetsov, *Elements of Applied Bifurcation Theory*, 3rd ed.,
sec. 10.3; A. Dhooge, W. Govaerts, Yu. A. Kuznetsov, MATCONT, ACM TOMS 29 (2003) 141.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ._blas import limit_blas_threads
from .arclength import NewtonSettings, correct
from .detectors import FloquetDetector, FoldDetector, Limit, ParameterBound
from .driver import follow
from .equilibria import HopfPoint
from .events import Detector, Event
from .options import check_int
from .orbits import CycleSeed, PeriodicBranch, PeriodicOrbit, PeriodicPoint, PeriodicSpecialPoint
from .periodic_options import PeriodicOptions
from .periodic_problem import RHS, BatchJacobian, BatchRHS, Jacobian, setup_problem

__all__ = ["continue_periodic_orbits", "periodic_detectors", "refine_periodic_orbit"]

Callback = Callable[[PeriodicPoint], bool | None]


def refine_periodic_orbit(
    f: RHS,
    jac: Jacobian | None,
    seed: CycleSeed | PeriodicOrbit,
    *,
    f_batch: BatchRHS | None = None,
    jac_batch: BatchJacobian | None = None,
    options: PeriodicOptions | None = None,
    adapt: int = 2,
) -> PeriodicPoint:
    """Correct a cycle at fixed ``p`` by Newton on the collocation equations.

    ``seed`` gives the initial guess (orbit samples, period, ``p``); the period is
    an unknown.  After the first correction the mesh is adapted ``adapt`` times
    (re-correcting each time).  Returns the cycle with its Floquet multipliers.
    """
    opts = options or PeriodicOptions()
    with limit_blas_threads(opts.blas_threads):
        return _refine(f, jac, seed, f_batch, jac_batch, opts, adapt)


def _refine(f: RHS, jac: Jacobian | None, seed: Any, f_batch: BatchRHS | None,
            jac_batch: BatchJacobian | None, opts: PeriodicOptions, adapt: int
            ) -> PeriodicPoint:
    check_int("adapt", adapt, 0)
    if not isinstance(seed, CycleSeed | PeriodicOrbit):
        raise TypeError("refine_periodic_orbit needs a CycleSeed or a PeriodicOrbit, "
                        f"got {type(seed).__name__} (use continue_periodic_orbits for a Hopf "
                        "switch)")
    prob = setup_problem(f, jac, seed, f_batch, jac_batch, opts)
    assert prob.u0 is not None
    u = prob.u0
    full = NewtonSettings(max(opts.max_newton, 20), "full", damped=True)
    ep = np.zeros(u.size)
    ep[-1] = 1.0
    for it in range(adapt + 1):
        res = correct(prob, u, ep, float(u[-1]), None, full)
        if res is None:
            raise RuntimeError("Newton did not converge to a periodic orbit from the seed")
        u = res.u
        if it < adapt:
            u, _ = prob.remesh(u)
            prob.set_reference(u)
    return prob.point(u, prob.linearize(u))


def periodic_detectors(opts: PeriodicOptions, extra: Sequence[Detector] = ()) -> list[Detector]:
    """The detectors ``opts`` asks for, in the driver's order: the bounds ``p_max`` and ``p_min``
    (terminal, landed on), LP, PD/NS/BP (unless ``floquet='none'``), ``max_amplitude`` (terminal),
    then the ``extra`` ones."""
    dets: list[Detector] = []
    if np.isfinite(opts.p_max):
        dets.append(ParameterBound(opts.p_max, +1))
    if np.isfinite(opts.p_min):
        dets.append(ParameterBound(opts.p_min, -1))
    if "LP" in opts.detect:
        dets.append(FoldDetector())
    kinds = [k for k in opts.detect if k != "LP"]
    if opts.floquet != "none" and kinds:
        dets.append(FloquetDetector(kinds))
    if np.isfinite(opts.max_amplitude):
        dets.append(Limit("max_amplitude", lambda pt, a=opts.max_amplitude: a - pt.amplitude))
    dets.extend(extra)
    return dets


def _special(ev: Event[PeriodicPoint]) -> PeriodicSpecialPoint:
    pt = ev.point
    assert pt.orbit is not None
    return PeriodicSpecialPoint(ev.kind, pt.p, pt.period, pt.orbit, pt.multipliers, ev.index,
                                ev.located)


def continue_periodic_orbits(
    f: RHS,
    jac: Jacobian | None,
    seed: HopfPoint | CycleSeed | PeriodicOrbit,
    *,
    f_batch: BatchRHS | None = None,
    jac_batch: BatchJacobian | None = None,
    callback: Callback | None = None,
    detectors: Sequence[Detector] = (),
    options: PeriodicOptions | None = None,
) -> PeriodicBranch:
    """Continue periodic orbits of ``dx/dt = f(x, p)`` in ``(orbit, T, p)``.

    ``seed``: a :class:`HopfPoint` (Hopf switch: first cycle
    ``x_H + eps Re(q e^{2 pi i t/T})``, ``T = 2 pi/omega``, tangent along the
    eigen-oscillation), a :class:`CycleSeed` (explicit samples, corrected at fixed
    ``p`` first; ``options.direction`` sets the sign of ``dp/ds``) or a
    :class:`PeriodicOrbit` (e.g. a point of an earlier branch).
    ``jac(x, p)``: ``f_x`` dense or sparse (``None``: finite differences).
    ``f_batch(X, p)``, ``X (n, M)`` -> ``(n, M)`` and ``jac_batch(X, p)`` ->
    ``(M, n, n)`` array, list of ``M`` sparse matrices or a block-diagonal sparse
    matrix evaluate all collocation points at once (fallback: loops).
    ``detectors``: more :class:`.events.Detector` s on the :class:`PeriodicPoint` records (a
    terminal one ends the branch with its status, e.g. a :class:`.detectors.Limit`).
    ``callback(point)`` is called at every new point; returning ``True`` stops.
    """
    opts = options or PeriodicOptions()
    with limit_blas_threads(opts.blas_threads):
        prob = setup_problem(f, jac, seed, f_batch, jac_batch, opts)
        assert prob.u0 is not None
        if not opts.p_min <= prob.u0[-1] <= opts.p_max:
            raise ValueError(f"seed p={prob.u0[-1]} lies outside [p_min, p_max] = "
                             f"[{opts.p_min}, {opts.p_max}]")
        br = follow(prob, opts.driver_settings(), detectors=periodic_detectors(opts, detectors),
                    callback=callback)
    return PeriodicBranch(br.points, [_special(ev) for ev in br.events], br.status,
                          prob.n_linearizations, br.message, br.end)

