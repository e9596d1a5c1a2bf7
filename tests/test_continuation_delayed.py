"""Periodic orbits of delay-differential equations by collocation (plant.continuation.delayed).

Oracles: closed forms of the Hopf normal form with delayed linear feedback, z' = (p + i w) z - |z|^2 z +
k z(t - tau): the cycle z = r exp(i W t) has W = w - k sin(W tau) and r^2 = p + k cos(W tau); its amplitude
multiplier is exp(lambda T) with lambda the real root of the characteristic equation of the co-rotating
linearization, det(lambda I - A0 - A1 exp(-lambda tau)) = 0 (Hale & Verduyn Lunel, ch. 7), found by bisection
here. With tau = 0 the DDE is the ODE z' = (p + k + i w) z - |z|^2 z, whose collocation by the ODE solver
(plant.continuation.periodic) is the second oracle; the ParameterValue detector is held to the ODE's closed
form r = sqrt(p).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq
from test_continuation_systems import NormalForm

from plant.continuation import (
    CycleSeed,
    DelaySystem,
    PeriodicOptions,
    continue_delayed_orbits,
    continue_equilibria,
    continue_periodic_orbits,
    refine_delayed_orbit,
    refine_periodic_orbit,
    split_trivial,
)
from plant.continuation.detectors import ParameterValue

OMEGA, K = 2.0, 0.3


def delayed_normal_form(tau: float) -> DelaySystem:
    """z' = (p + i w) z - |z|^2 z + k z(t - tau), z = x + i y, both components delayed."""

    def f(X: np.ndarray, Z: np.ndarray, p: float) -> np.ndarray:
        g = p - X[0] ** 2 - X[1] ** 2
        return np.array([g * X[0] - OMEGA * X[1] + K * Z[0], OMEGA * X[0] + g * X[1] + K * Z[1]])

    def jac(X: np.ndarray, Z: np.ndarray, p: float) -> tuple[np.ndarray, np.ndarray]:
        x, y = X[0], X[1]
        g = p - x * x - y * y
        A = np.empty((X.shape[1], 2, 2))
        A[:, 0, 0], A[:, 0, 1] = g - 2 * x * x, -OMEGA - 2 * x * y
        A[:, 1, 0], A[:, 1, 1] = OMEGA - 2 * x * y, g - 2 * y * y
        B = np.zeros((X.shape[1], 2, 2))
        B[:, 0, 0] = B[:, 1, 1] = K
        return A, B

    return DelaySystem(f, jac, (0, 1), tau)


def closed_form(p: float, tau: float) -> tuple[float, float, float]:
    """(radius, period, amplitude multiplier) of the delayed normal form's cycle."""
    W = brentq(lambda w: w - OMEGA + K * np.sin(w * tau), 0.5, 4.0)
    r = np.sqrt(p + K * np.cos(W * tau))
    kk = K * np.exp(-1j * W * tau)

    def real(c: complex) -> np.ndarray:
        return np.array([[c.real, -c.imag], [c.imag, c.real]])

    a0 = p + 1j * (OMEGA - W) - 2 * r * r  # d/d delta of (p + i w - i W) w - |w|^2 w at w = r (with conj part)
    A0 = real(a0) - r * r * np.diag([1.0, -1.0])
    A1 = real(kk)

    def det(lam: float) -> float:
        return float(np.linalg.det(lam * np.eye(2) - A0 - A1 * np.exp(-lam * tau)))

    grid = np.linspace(-4.0, -1e-3, 400)
    vals = [det(x) for x in grid]
    (lam,) = [brentq(det, a, b) for a, b, va, vb in zip(grid, grid[1:], vals, vals[1:], strict=False) if va * vb < 0]
    T = 2 * np.pi / W
    return float(r), float(T), float(np.exp(lam * T))


def _seed(p: float, r: float, T: float) -> CycleSeed:
    """A rough seed: 10 % too large, 5 % too slow."""
    t = np.linspace(0.0, 1.05 * T, 40, endpoint=False)
    return CycleSeed(t, 1.1 * r * np.array([np.cos(2 * np.pi * t / (1.05 * T)), np.sin(2 * np.pi * t / (1.05 * T))]),
                     1.05 * T, p)


@pytest.mark.parametrize("tau", [0.05, 0.4, 1.2])
def test_delayed_normal_form_cycle_and_multiplier(tau):
    """Oracle: the closed form (module docstring): radius and period to 1e-8, the amplitude multiplier to 1e-6,
    the trivial multiplier 1; the delay spans 1.6 %, 13 % and 39 % of the period."""
    p = 0.5
    r, T, mu = closed_form(p, tau)
    pt = refine_delayed_orbit(delayed_normal_form(tau), _seed(p, r, T), options=PeriodicOptions(ntst=24))
    assert pt.period == pytest.approx(T, rel=1e-8)
    assert pt.amplitude == pytest.approx(r, rel=1e-8)
    triv, rest = split_trivial(pt.multipliers)
    assert abs(triv - 1.0) < 1e-8
    assert np.max(np.abs(rest)) == pytest.approx(mu, rel=1e-6, abs=1e-9)
    assert pt.stable


def test_without_delay_it_is_the_ode_collocation():
    """Oracle: the ODE solver (plant.continuation.periodic) on z' = (p + k + i w) z - |z|^2 z: the same cycle,
    period and multipliers (and the closed form r^2 = p + k)."""
    p = 0.5
    nf = NormalForm(omega=OMEGA, c=-1.0)
    seed = _seed(p + K, np.sqrt(p + K), 2 * np.pi / OMEGA)
    ode = refine_periodic_orbit(nf.f, nf.jac, seed, f_batch=nf.f_batch, jac_batch=nf.jac_batch,
                                options=PeriodicOptions(ntst=24))
    dde = refine_delayed_orbit(delayed_normal_form(0.0), CycleSeed(seed.t, seed.x, seed.period, p),
                               options=PeriodicOptions(ntst=24))
    assert dde.amplitude == pytest.approx(np.sqrt(p + K), rel=1e-9)
    assert dde.period == pytest.approx(ode.period, rel=1e-10)
    np.testing.assert_allclose(np.sort(np.abs(dde.multipliers)), np.sort(np.abs(ode.multipliers)), rtol=1e-7)


def test_delayed_branch_follows_the_closed_form_and_locates_a_parameter_value():
    """Oracle: the closed form along a continued branch of the DDE (tau = 0.4), and the ParameterValue detector's
    located cycle at p = 0.7 (its radius the closed form's at 0.7, to 1e-8)."""
    tau = 0.4
    r, T, _ = closed_form(0.5, tau)
    br = continue_delayed_orbits(delayed_normal_form(tau), _seed(0.5, r, T), detectors=[ParameterValue(0.7)],
                                 options=PeriodicOptions(ntst=20, step=0.05, step_max=0.2, p_max=1.0, max_steps=60))
    assert br.p[-1] == pytest.approx(1.0, abs=1e-12)
    for q in br.points[:: max(1, len(br.points) // 6)]:
        assert q.amplitude == pytest.approx(closed_form(q.p, tau)[0], rel=1e-7)
    (uz,) = br.of_kind("UZ")
    assert uz.located and uz.p == pytest.approx(0.7, abs=1e-12)
    assert uz.orbit.amplitude == pytest.approx(closed_form(0.7, tau)[0], rel=1e-8)


def test_parameter_value_is_located_on_an_ode_branch_both_ways():
    """Oracle: r' = r (p + r^2 - r^4) has cycles p = r^4 - r^2 folding at p = -1/4: the value p = -0.2 is
    passed twice (r^2 = (1 -+ sqrt(0.2)) / 2), both located exactly."""
    nf = NormalForm(omega=1.0, c=1.0, e=-1.0)
    (H,) = continue_equilibria(nf.f, nf.jac, np.zeros(2), -0.5, 0.5).hopf_points
    br = continue_periodic_orbits(nf.f, nf.jac, H, detectors=[ParameterValue(-0.2)], options=PeriodicOptions(
        ntst=20, step=0.02, step_max=0.2, p_max=0.5, max_steps=100))
    found = sorted(sp.orbit.amplitude ** 2 for sp in br.of_kind("UZ"))
    assert found == pytest.approx([(1 - np.sqrt(0.2)) / 2, (1 + np.sqrt(0.2)) / 2], abs=1e-7)
    assert all(sp.located and sp.p == pytest.approx(-0.2, abs=1e-12) for sp in br.of_kind("UZ"))


def test_a_delay_of_half_the_period_or_more_is_refused():
    """The history spans at most half the orbit (the problem says so instead of producing a wrong orbit)."""
    r, T, _ = closed_form(0.5, 0.4)
    with pytest.raises(ValueError, match="of the period"):
        refine_delayed_orbit(delayed_normal_form(0.6 * T), _seed(0.5, r, T), options=PeriodicOptions(ntst=12))
