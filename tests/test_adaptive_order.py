"""The one adaptive-order loop (plant.cmr_convergence.adapt_order) on made-up series with known errors.

Oracle: the order rule of plant.cmr.OrderControl -- start at first_order, step by order_step while the
estimate does not say how far to go, never past max_order, stop at the first order whose estimated
error meets the tolerance -- and the deadline: none (math.inf) means the CPU clock plays no part.
"""

from __future__ import annotations

import itertools
import math

import pytest

import plant.cmr_convergence as cc
from plant.cmr import OrderControl
from plant.cmr_convergence import ErrorEstimate, adapt_order

CONTROL = OrderControl(first_order=11, order_step=4, max_order=23)


def _search(errors: dict[int, float], *, deadline: float = math.inf, control: OrderControl = CONTROL):
    """adapt_order over results that are their own order; the error of order P is errors[P]."""
    visited: list[tuple[int, int | None]] = []

    def compute(order: int, previous: int | None) -> int:
        visited.append((order, previous))
        return order

    run = adapt_order(compute, lambda p: ErrorEstimate(errors[p]), control, 1e-4, deadline=deadline)
    return run, visited


def test_steps_by_order_step_and_stops_at_the_first_order_within_the_tolerance():
    run, visited = _search({11: 1e-2, 15: 1e-3, 19: 1e-5, 23: 1e-9})
    assert visited == [(11, None), (15, 11), (19, 15)]
    assert (run.result, run.order, run.converged, run.estimate.error) == (19, 19, True, 1e-5)


def test_stops_at_max_order_unconverged():
    run, visited = _search({11: 1.0, 15: 1.0, 19: 1.0, 21: 1.0, 23: 1.0})
    assert [o for o, _ in visited] == [11, 15, 19, 23]  # the last step cut to max_order
    assert (run.order, run.converged) == (23, False)


def test_no_estimate_is_not_converged():
    run, visited = _search({11: None, 15: None, 19: None, 23: 0.0})
    assert (run.order, run.converged) == (23, True)


def test_a_prediction_from_the_history_jumps_ahead():
    """Values at P-4, P-2, P whose changes fall 10x per step of 2 (error ~1e-2): reaching 3e-4 takes
    log(3e-2) / log(0.1) = 1.5, so 2 steps of 2 -- past the order_step of 2 that applies otherwise."""
    control = OrderControl(first_order=11, order_step=2, max_order=23)
    visited = []

    def compute(order, previous):
        visited.append(order)
        return order

    adapt_order(compute, lambda p: ErrorEstimate(1e-2 if p == 11 else 0.0, [[1.0, 1.1, 1.11]]), control, 3e-4)
    assert visited == [11, 15]
    visited.clear()
    adapt_order(compute, lambda p: ErrorEstimate(1e-2 if p == 11 else 0.0), control, 3e-4)
    assert visited == [11, 13]


def test_nothing_at_an_order_stops_with_none():
    def compute(order, previous):
        return None if order == 15 else order

    assert adapt_order(compute, lambda p: ErrorEstimate(1.0), CONTROL, 1e-4) is None


@pytest.mark.parametrize("tick", [0.0, 100.0])
def test_without_a_deadline_the_clock_plays_no_part(monkeypatch, tick):
    """A machine where each CPU-time reading is 100 s after the one before takes the same orders."""
    clock = itertools.count(0.0, tick) if tick else itertools.repeat(0.0)
    monkeypatch.setattr(cc.time, "process_time", lambda: next(clock))
    run, visited = _search({11: 1.0, 15: 1.0, 19: 1e-6, 23: 1.0})
    assert [o for o, _ in visited] == [11, 15, 19] and run.converged


def test_a_spent_budget_stops_after_the_first_order(monkeypatch):
    monkeypatch.setattr(cc.time, "process_time", lambda: 1000.0)
    run, visited = _search({11: 1.0, 15: 1e-6}, deadline=10.0)
    assert [o for o, _ in visited] == [11] and not run.converged
