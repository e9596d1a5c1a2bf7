"""The continuation driver: one pseudo-arclength loop for every :class:`.problem.ContinuationProblem`.

Each step (Keller; Kuznetsov, *Elements of Applied Bifurcation Theory*, sec. 10.2):

1. predict along the tangent and correct (:func:`.arclength.predict_correct`, halving the step on
   failure; below ``step_min`` the branch ends with :attr:`Status.STEP_MIN`);
2. terminal linear detectors (parameter bounds) are evaluated on the corrected point; if one fires
   the point is replaced by the one landed on exactly;
3. the new point's linearisation, tangent and point record are computed, and every non-terminal
   detector's crossings are located on the step (Illinois on the arclength ``s``, each trial
   point corrected from the previous point with the arclength border ``<t, u - u_k>_W = s``);
4. terminal nonlinear detectors (limits) are located the same way;
5. the point is stored and :meth:`accept` -ed; a terminal event, then ``max_steps`` and the
   callback, end the branch; otherwise the problem may :meth:`refine` and the step size is
   adapted (:func:`.arclength.next_step`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Generic

import numpy as np

from .arclength import NewtonSettings, correct, illinois, next_step, predict_correct, tangent
from .events import Crossing, Detector, Event, Sample
from .options import check_int, check_positive
from .problem import ContinuationProblem, P
from .status import Status

__all__ = ["Branch", "DriverSettings", "StartError", "follow"]

Callback = Callable[[Any], "bool | None"]


class StartError(RuntimeError):
    """Newton did not converge on the first point (the message is the problem's ``Start.failure``)."""


@dataclass(frozen=True)
class DriverSettings:
    """Numerics of the driver (the option classes of the two problems build it).

    Steps are pseudo-arclengths in the problem's metric.  ``newton``: the corrector of every
    step and of the event locators; ``anchored``: the corrector of the first point and of a
    landing on an affine event.  ``locate_tol``: the locators' tolerance on ``s`` (times
    ``max(1, |s_step|)`` when ``locate_relative``).
    """

    step: float
    step_min: float
    step_max: float
    max_steps: int
    step_theta: float
    newton: NewtonSettings
    anchored: NewtonSettings
    locate_tol: float
    max_locate_iter: int
    locate_relative: bool = False

    def __post_init__(self) -> None:
        for name in ("step", "step_min", "step_max", "step_theta", "locate_tol"):
            check_positive(name, getattr(self, name))
        if not self.step_min <= self.step <= self.step_max:
            raise ValueError(f"step must lie in [step_min, step_max] = [{self.step_min}, "
                             f"{self.step_max}], got {self.step}")
        check_int("max_steps", self.max_steps, 0)
        check_int("max_locate_iter", self.max_locate_iter, 1)


@dataclass
class Branch(Generic[P]):
    """What :func:`follow` returns.

    ``points``: the point records in branch order (compacted by the problem except the first and
    the last); ``p``: their parameter values; ``events``: the non-terminal events in branch
    order; ``status``: why the branch ended; ``end``: the terminal event, if the branch ended at
    one.
    """

    points: list[P]
    p: list[float]
    events: list[Event[P]] = field(default_factory=list)
    status: Status = Status.MAX_STEPS
    end: Event[P] | None = None

    @property
    def message(self) -> str:
        """The end reason in words, with the parameter where it happened."""
        return describe(self.status, self.end.p if self.end is not None else self.p[-1],
                        self.end.label if self.end is not None else "")


def describe(status: Status, p: float, label: str = "") -> str:
    """``status.message`` with the parameter value (and the limit's label)."""
    if status in (Status.UPPER_BOUND, Status.LOWER_BOUND):
        return f"{status.message} p = {p:.6g}"
    if status is Status.LIMIT:
        return f"{label or 'a monitored quantity'} reached its limit at p = {p:.6g}"
    return f"{status.message} (at p = {p:.6g})"


def follow(problem: ContinuationProblem[P], settings: DriverSettings, *,
           detectors: Sequence[Detector] = (), callback: Callback | None = None) -> Branch[P]:
    """Continue the branch of ``problem`` from ``problem.start()``.

    ``detectors`` are evaluated in order on every step; the first terminal one that fires ends
    the branch (list bounds before limits).  ``callback(point)`` is called with every accepted
    point record, the first included; returning ``True`` ends the branch.  Raises
    :class:`StartError` if the first point cannot be corrected.
    """
    return _Run(problem, settings, detectors, callback).run()


class _Run(Generic[P]):
    """The state of one continuation: the last accepted sample, the chord factorisation, the step."""

    def __init__(self, problem: ContinuationProblem[P], settings: DriverSettings,
                 detectors: Sequence[Detector], callback: Callback | None):
        self.prob, self.cfg, self.callback = problem, settings, callback
        self.landing = [d for d in detectors if d.terminal and d.linear]
        self.located = [d for d in detectors if not d.terminal]
        self.limits = [d for d in detectors if d.terminal and not d.linear]
        self.points: list[P] = []
        self.p: list[float] = []
        self.events: list[Event[P]] = []

    # -- bookkeeping
    def _store(self, sample: Sample[P]) -> None:
        self.points.append(sample.point)
        self.p.append(sample.p)
        if len(self.points) > 2:
            self.points[-2] = self.prob.compact(self.points[-2])
        self.prob.accept(sample.u)

    def _branch(self, status: Status, end: Event[P] | None = None) -> Branch[P]:
        return Branch(self.points, self.p, self.events, status, end)

    # -- the loop
    def run(self) -> Branch[P]:
        prob, cfg = self.prob, self.cfg
        start = prob.start()
        res = correct(prob, start.u, start.row, start.value, None, cfg.anchored)
        if res is None:
            raise StartError(start.failure)
        lin = prob.linearize(res.u)
        a = Sample(prob, res.u, start.direction, lin=lin, tangent=tangent(prob, lin, start.direction))
        a.point  # noqa: B018 (the first point record is computed here, before anything else)
        self._store(a)
        if self.callback is not None and self.callback(a.point):
            return self._branch(Status.CALLBACK)
        chord = a.lin
        h = cfg.step
        for step_no in range(1, cfg.max_steps + 1):
            out = predict_correct(prob, a.u, a.tangent, chord, h, cfg.step_min, cfg.newton)
            if out is None:
                return self._branch(Status.STEP_MIN)
            res, h_used = out
            b: Sample[P] = Sample(prob, res.u, a.tangent)
            step = _Step(self, a, chord, b)
            end = step.land(self.landing)
            b = step.b
            # linearisation, tangent, then record, in this order: the tangent is the first bordered
            # solve on b's factorisation, the base of its Woodbury updates in the next step
            b.tangent  # noqa: B018
            b.point  # noqa: B018
            found = [step.locate(cr, det) for det in self.located for cr in det.crossings(a, b)]
            self.events.extend(sorted(found, key=lambda ev: ev.s))
            if end is None:
                end = step.first_limit(self.limits)
            self._store(b)
            if end is not None:
                assert end.status is not None
                return self._branch(end.status, end)
            if self.callback is not None and self.callback(b.point):
                return self._branch(Status.CALLBACK)
            a, chord = b, b.lin
            refined = prob.refine(b.u, b.tangent, step_no)
            if refined is not None:
                a = Sample(prob, refined[0], b.t_ref, tangent=refined[1], point=b.point)
                chord = None
            h = next_step(h_used, res, theta=cfg.step_theta, max_iter=cfg.newton.max_iter,
                          h_min=cfg.step_min, h_max=cfg.step_max)
        return self._branch(Status.MAX_STEPS)


def _found(kind: Any, label: str, index: int, s: float, sample: Sample[P], value: float,
           critical: complex, located: bool, status: Status | None) -> Event[P]:
    """An event, with its point record taken now (a later :meth:`refine` changes what ``u`` means)."""
    sample.point  # noqa: B018
    return Event(kind, label, index, s, sample, value, critical, located, status)


class _Step(Generic[P]):
    """Locating events on one step from the accepted sample ``a`` to the new sample ``b``."""

    def __init__(self, run: _Run[P], a: Sample[P], chord: Any, b: Sample[P]):
        self.run, self.a, self.chord, self.b = run, a, chord, b
        self.index = len(run.points) - 1
        prob = run.prob
        W = prob.metric()
        t = a.tangent
        self.row = W * t
        self.base = float(np.sum(W * t * a.u))
        self.s_b = float(np.sum(W * t * (b.u - a.u)))

    def sample_at(self, s: float) -> Sample[P] | None:
        """The corrected point at arclength ``s`` from ``a`` (``None`` if Newton fails)."""
        run, a = self.run, self.a
        r = correct(run.prob, a.u + s * a.tangent, self.row, self.base + s, self.chord, run.cfg.newton)
        return None if r is None else Sample(run.prob, r.u, a.tangent)

    def land(self, detectors: Sequence[Detector]) -> Event[P] | None:
        """The first terminal affine event on the step: ``b`` becomes the point landed on."""
        for det in detectors:
            for cr in det.crossings(self.a, self.b):
                ev = self._land(cr, det.status)
                if ev.located:
                    self.b = ev.sample
                    self.s_b = float(np.sum(self.row * (self.b.u - self.a.u)))
                return ev
        return None

    def _land(self, cr: Crossing, status: Status | None) -> Event[P]:
        assert cr.form is not None
        row, c = cr.form
        a, b, prob = self.a, self.b, self.run.prob
        pa, pb = float(row @ a.u), float(row @ b.u)
        theta = (c - pa) / (pb - pa)
        land = correct(prob, a.u + theta * (b.u - a.u), row, c, None, self.run.cfg.anchored)
        if land is None:
            return _found(cr.kind, cr.label, self.index, self.s_b, b, cr.g_b, cr.critical_b, False, status)
        sample = Sample(prob, land.u, a.tangent)
        s = float(np.sum(self.row * (land.u - a.u)))
        return _found(cr.kind, cr.label, self.index, s, sample, 0.0, complex(float(row @ land.u)),
                     True, status)

    def first_limit(self, detectors: Sequence[Detector]) -> Event[P] | None:
        """The first terminal nonlinear event on the step, located."""
        for det in detectors:
            for cr in det.crossings(self.a, self.b):
                return self.locate(cr, det)
        return None

    def locate(self, cr: Crossing, det: Detector) -> Event[P]:
        """The event of crossing ``cr``: its zero on the step, or ``b`` if that cannot be found."""
        status = det.status if det.terminal else None
        if cr.form is not None:
            return self._land(cr, status)
        test = cr.test
        assert test is not None
        cfg, s_b = self.run.cfg, self.s_b
        if cr.g_a * cr.g_b <= 0 and (cr.g_a, cr.g_b) != (0.0, 0.0):  # a zero at an end counts
            def g(s: float) -> tuple[float, Any] | None:
                sample = self.sample_at(s)
                if sample is None:
                    return None
                out = test(sample, s / s_b)
                return None if out is None else (out[0], (sample, out[1]))

            tol = cfg.locate_tol * (max(1.0, abs(s_b)) if cfg.locate_relative else 1.0)
            loc = illinois(g, 0.0, cr.g_a, s_b, cr.g_b, tol=tol, max_iter=cfg.max_locate_iter)
            if loc is not None:
                s, val, (sample, crit) = loc
                return _found(cr.kind, cr.label, self.index, s, sample, val, complex(crit), True, status)
        located = cr.g_b == 0.0
        return _found(cr.kind, cr.label, self.index, s_b, self.b, cr.g_b, cr.critical_b, located, status)
