"""Bifurcations of cycles: period doubling, Neimark--Sacker, and the detection logic."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from test_continuation_systems import FlipSystem, TorusSystem, circle_seed

from plant.continuation import (
    CycleSeed,
    PeriodicOptions,
    Status,
    classify_crossings,
    continue_periodic_orbits,
    crossing_counts,
    split_trivial,
)
from plant.continuation.floquet import critical_pair, crossing_value

ROSSLER_A = ROSSLER_B = 0.2


def _rossler():
    a, b = ROSSLER_A, ROSSLER_B

    def f(x, c):
        return np.array([-x[1] - x[2], x[0] + a * x[1], b + x[2] * (x[0] - c)])

    def jac(x, c):
        return np.array([[0.0, -1.0, -1.0], [1.0, a, 0.0], [x[2], 0.0, x[0] - c]])

    return f, jac


def _monodromy_by_shooting(f, jac, x0, T, p):
    """Monodromy matrix from the variational equation integrated by DOP853 (rtol 1e-12)."""
    n = x0.size

    def rhs(t, y):
        x, Y = y[:n], y[n:].reshape(n, n)
        return np.concatenate([f(x, p), (jac(x, p) @ Y).ravel()])

    y0 = np.concatenate([x0, np.eye(n).ravel()])
    sol = solve_ivp(rhs, (0, T), y0, method="DOP853", rtol=1e-12, atol=1e-12)
    return sol.y[n:, -1].reshape(n, n)


def test_period_doubling_with_closed_form_multipliers():
    """Oracle: FlipSystem multipliers are exactly 1, exp(-2T), -exp(pT), -exp(-T) with
    T = 2 pi / (1 + 0.2 p): a period doubling at p = 0, T = 2 pi."""
    sysm = FlipSystem()
    seed = circle_seed(1.0, 2 * np.pi / sysm.omega(-0.5), -0.5, n_extra=2)
    br = continue_periodic_orbits(sysm.f, sysm.jac, seed, options=PeriodicOptions(
        ntst=20, step=0.2, step_max=0.3, p_max=0.5, max_steps=40))
    assert br.status is Status.UPPER_BOUND
    for q in br.points:
        T = 2 * np.pi / sysm.omega(q.p)
        assert q.period == pytest.approx(T, rel=1e-10)
        exact = np.sort_complex(np.array([1.0, np.exp(-2 * T), -np.exp(q.p * T), -np.exp(-T)]))
        np.testing.assert_allclose(np.sort_complex(q.multipliers), exact, atol=1e-8)
        assert q.stable == (q.p < 0)
    (pd,) = br.of_kind("PD")
    assert pd.located
    assert pd.p == pytest.approx(0.0, abs=1e-9)
    assert pd.period == pytest.approx(2 * np.pi, rel=1e-9)
    assert np.min(np.abs(pd.multipliers + 1)) < 1e-8
    assert not br.of_kind("NS") and not br.of_kind("LP")


def test_neimark_sacker_with_closed_form_multipliers():
    """Oracle: TorusSystem multipliers 1, exp(-2T), exp(pT) e^{+-i 0.7 T} (T = 2 pi):
    a Neimark--Sacker bifurcation at p = 0 with the pair at e^{+-1.4 pi i}."""
    sysm = TorusSystem()
    seed = circle_seed(1.0, 2 * np.pi, -0.33, n_extra=2)
    br = continue_periodic_orbits(sysm.f, sysm.jac, seed, options=PeriodicOptions(
        ntst=16, step=0.1, step_max=0.2, p_max=0.3, max_steps=40))
    (ns,) = br.of_kind("NS")
    assert ns.located
    assert ns.p == pytest.approx(0.0, abs=1e-9)
    pair = ns.multipliers[np.abs(ns.multipliers.imag) > 1e-6]
    np.testing.assert_allclose(np.abs(pair), 1.0, atol=1e-8)
    np.testing.assert_allclose(np.sort(np.angle(pair)),
                               np.sort([np.angle(np.exp(1.4j * np.pi)),
                                        -np.angle(np.exp(1.4j * np.pi))]), atol=1e-8)
    assert not br.of_kind("PD")
    assert [q.stable for q in br.points] == [q.p < 0 for q in br.points]


def test_rossler_period_doubling_and_chaosbook_cycle():
    """Oracles: (1) ChaosBook's period-1 Rossler cycle at a = b = 0.2, c = 5.7:
    T = 5.88108845586, multipliers 1, -2.403953527, ~0; (2) the first period doubling near
    c = 2.83 (literature), whose multiplier -1 is confirmed by an independent DOP853
    integration of the variational equation along the located orbit."""
    f, jac = _rossler()
    c0 = 2.5
    sol = solve_ivp(lambda t, x: f(x, c0), (0, 300), [1.0, 1.0, 0.0], rtol=1e-10, atol=1e-12)

    def event(t, x):
        return x[0]

    event.direction = 1
    sol2 = solve_ivp(lambda t, x: f(x, c0), (0, 60), sol.y[:, -1], rtol=1e-11, atol=1e-12,
                     events=event, dense_output=True)
    te = sol2.t_events[0]
    t = np.linspace(te[-2], te[-1], 200, endpoint=False)
    seed = CycleSeed(t, sol2.sol(t), te[-1] - te[-2], c0)
    br = continue_periodic_orbits(f, jac, seed, options=PeriodicOptions(
        ntst=60, step=0.1, step_max=1.0, p_max=5.7, max_steps=100))
    assert br.status is Status.UPPER_BOUND
    last = br.points[-1]
    assert last.period == pytest.approx(5.88108845586, abs=1e-8)
    assert last.multipliers[0].real == pytest.approx(-2.403953527, abs=1e-7)
    assert abs(last.trivial - 1) < 1e-6
    (pd,) = br.of_kind("PD")
    assert pd.p == pytest.approx(2.83, abs=0.01)
    M = _monodromy_by_shooting(f, jac, pd.orbit.nodes[0], pd.period, pd.p)
    mu = np.linalg.eigvals(M)
    assert np.min(np.abs(mu + 1)) < 1e-5
    assert np.min(np.abs(mu - 1)) < 1e-6


def test_detection_logic_on_synthetic_multiplier_sequences():
    """Oracle: hand-made multiplier sets with known crossings."""
    inside = np.array([0.5, -0.3, 0.2 + 0.3j, 0.2 - 0.3j])
    pd_after = np.array([0.5, -1.2, 0.2 + 0.3j, 0.2 - 0.3j])
    ns_after = np.array([0.5, -0.3, 0.9 + 0.6j, 0.9 - 0.6j])
    bp_after = np.array([1.3, -0.3, 0.2 + 0.3j, 0.2 - 0.3j])
    assert classify_crossings(inside, inside) == []
    assert classify_crossings(inside, pd_after) == ["PD"]
    assert classify_crossings(pd_after, inside) == ["PD"]
    assert classify_crossings(inside, ns_after) == ["NS"]
    assert classify_crossings(inside, bp_after) == ["BP"]
    # two real multipliers > 1 merging into a complex pair outside: not a bifurcation
    real_out = np.array([1.5, 1.2, 0.1])
    cplx_out = np.array([1.3 + 0.2j, 1.3 - 0.2j, 0.1])
    assert crossing_counts(cplx_out)["complex"] == 2
    assert classify_crossings(real_out, cplx_out) == []
    # tracked test values pick the crossing multiplier, not a closer bystander
    a = np.array([-0.99, -0.5, 0.995 + 0.0j])  # bystander 0.995 is nearer the circle
    b = np.array([-1.01, -0.5, 0.995 + 0.0j])
    assert critical_pair("PD", a, b) == (-0.99 + 0j, -1.01 + 0j)
    assert crossing_value("PD", a, target=-1.0) == pytest.approx(-0.01)
    ns_a = np.array([0.0 + 0.99j, 0.0 - 0.99j, 0.999 * np.exp(0.1j), 0.999 * np.exp(-0.1j)])
    ns_b = np.array([0.0 + 1.02j, 0.0 - 1.02j, 0.999 * np.exp(0.1j), 0.999 * np.exp(-0.1j)])
    ma, mb = critical_pair("NS", ns_a, ns_b)
    assert ma == pytest.approx(0.99j) and mb == pytest.approx(1.02j)
    triv, rest = split_trivial(np.array([0.3, 1.0 + 1e-9, -2.0]))
    assert triv == pytest.approx(1.0) and sorted(rest.real) == [-2.0, 0.3]
