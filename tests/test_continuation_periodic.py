"""Periodic-orbit continuation against closed-form and independently computed oracles."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from test_continuation_systems import HiddenNormalForm, NormalForm, circle_seed, van_der_pol

from plant.continuation import (
    CycleSeed,
    HopfPoint,
    PeriodicOptions,
    Status,
    continue_equilibria,
    continue_periodic_orbits,
    refine_periodic_orbit,
)

VDP_T1 = 6.6632868593231  # published period of van der Pol at mu = 1


def _hopf(nf_like, n: int) -> HopfPoint:
    (H,) = continue_equilibria(nf_like.f, nf_like.jac, np.zeros(n), -0.5, 0.5).hopf_points
    return H


def _vdp_period_ivp(mu: float) -> float:
    """Period of the van der Pol cycle by DOP853 at rtol = 1e-13 (upward zero crossings)."""
    f, _ = van_der_pol()

    def event(t, x):
        return x[0]

    event.direction = 1
    sol = solve_ivp(lambda t, x: f(x, mu), (0.0, 12 * (3 + 1.6 * mu)), [2.0, 0.0],
                    method="DOP853", rtol=1e-13, atol=1e-13, events=event)
    return float(np.diff(sol.t_events[0])[-1])


def test_supercritical_branch_from_hopf_switch():
    """Oracle: r' = r (p - r^2): radius sqrt(p), period 2 pi/omega, nontrivial multiplier
    exp(-2 p T), trivial multiplier 1; all cycles stable."""
    nf = NormalForm(omega=2.0, c=-1.0)
    H = _hopf(nf, 2)
    br = continue_periodic_orbits(nf.f, nf.jac, H, options=PeriodicOptions(
        ntst=20, step=0.05, step_max=0.2, p_max=1.0, max_steps=80))
    assert br.status is Status.UPPER_BOUND
    assert br.p[-1] == pytest.approx(1.0, abs=1e-12)
    T = np.pi
    np.testing.assert_allclose(br.amplitude, np.sqrt(br.p), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(br.period, T, rtol=1e-9)
    np.testing.assert_allclose(br.max_multiplier, np.exp(-2 * br.p * T), rtol=1e-7, atol=1e-10)
    assert max(abs(q.trivial - 1) for q in br.points) < 1e-6
    assert np.all(br.stable)
    assert not br.special


def test_subcritical_branch_fold_of_cycles():
    """Oracle: r' = r (p + r^2 - r^4): cycles p = r^4 - r^2, fold of cycles at p = -1/4,
    r^2 = 1/2 (both multipliers 1 there); unstable before the fold, stable after;
    multiplier exp(T 2 r^2 (1 - 2 r^2))."""
    nf = NormalForm(omega=1.0, c=1.0, e=-1.0)
    H = _hopf(nf, 2)
    br = continue_periodic_orbits(nf.f, nf.jac, H, options=PeriodicOptions(
        ntst=20, step=0.02, step_max=0.2, p_max=0.5, max_steps=100))
    assert br.status is Status.UPPER_BOUND
    r = br.amplitude
    np.testing.assert_allclose(br.p, nf.p_of_r(r), atol=1e-8)
    np.testing.assert_allclose(br.max_multiplier, nf.multiplier(r), rtol=1e-6, atol=1e-9)
    (lp,) = br.of_kind("LP")
    assert lp.located
    assert lp.p == pytest.approx(-0.25, abs=1e-9)
    assert lp.orbit.amplitude**2 == pytest.approx(0.5, abs=1e-6)
    assert np.sort(np.abs(lp.multipliers)) == pytest.approx([1.0, 1.0], abs=1e-5)
    assert lp.period == pytest.approx(2 * np.pi, rel=1e-9)
    small = r**2 < 0.5 - 1e-3
    assert not np.any(br.stable[small]) and np.all(br.stable[r**2 > 0.5 + 1e-3])


@pytest.mark.parametrize(("n", "solver"), [(10, "condensed"), (50, "condensed"), (50, "sparse")])
def test_normal_form_hidden_in_n_dimensions(n, solver):
    """Oracle: the supercritical normal form in x = Q (u, w) with stable linear modes w:
    radius sqrt(p), period pi, and ALL n multipliers known: 1, exp(-2pT), exp(T lambda_i)."""
    nf = NormalForm(omega=2.0, c=-1.0)
    sysm = HiddenNormalForm(n, nf, seed=5, sparse=solver == "sparse")
    H = _hopf(sysm, n)
    br = continue_periodic_orbits(
        sysm.f, sysm.jac, H, f_batch=sysm.f_batch, jac_batch=sysm.jac_batch,
        options=PeriodicOptions(ntst=24, step=0.1, step_max=0.3, p_max=0.6, max_steps=60,
                                linear_solver=solver))
    assert br.status is Status.UPPER_BOUND
    np.testing.assert_allclose(br.amplitude, np.sqrt(br.p), rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(br.period, np.pi, rtol=1e-9)
    for q in br.points[1::4]:
        exact = sysm.multipliers(np.sqrt(q.p))
        big = np.abs(exact) > 1e-4
        np.testing.assert_allclose(np.sort_complex(q.multipliers[: big.sum()]),
                                   np.sort_complex(exact[big]), atol=1e-7)
        assert abs(q.trivial - 1) < 1e-8
    # the orbit lies on the invariant plane and is a circle of the right radius
    orb = br.orbit(-1)
    t, X = orb.sample(64)
    Z = sysm.Q.T @ X
    np.testing.assert_allclose(np.hypot(Z[0], Z[1]), np.sqrt(br.p[-1]), rtol=1e-7)
    assert np.max(np.abs(Z[2:])) < 1e-8


def test_condensed_and_sparse_solvers_agree():
    """Oracle: the two linear-algebra paths solve the same collocation equations, so the
    branches (p, T, multipliers) coincide to round-off."""
    nf = NormalForm(omega=2.0, c=-1.0)
    sysm = HiddenNormalForm(8, nf, seed=1)
    H = _hopf(sysm, 8)
    res = {}
    for solver in ("condensed", "sparse"):
        res[solver] = continue_periodic_orbits(
            sysm.f, sysm.jac, H, options=PeriodicOptions(
                ntst=16, step=0.1, max_steps=8, linear_solver=solver, newton="full"))
    a, b = res["condensed"], res["sparse"]
    np.testing.assert_allclose(a.p, b.p, atol=1e-10)
    np.testing.assert_allclose(a.period, b.period, rtol=1e-10)
    np.testing.assert_allclose(a.max_multiplier, b.max_multiplier, atol=1e-9)


def test_van_der_pol_mu1_published_period_and_liouville_multiplier():
    """Oracles: published period T(mu=1) = 6.6632868593231; the trivial multiplier is 1 and
    (Liouville) the other is exp(int_0^T mu (1 - x^2) dt) (the divergence along the orbit),
    the latter cross-checked by DOP853."""
    f, jac = van_der_pol()
    seed = circle_seed(2.0, 2 * np.pi, 1.0)
    seed = CycleSeed(seed.t, np.array([seed.x[0], -seed.x[1]]), seed.period, seed.p)
    pt = refine_periodic_orbit(f, jac, seed, options=PeriodicOptions(ntst=40))
    assert pt.period == pytest.approx(VDP_T1, abs=1e-8)
    assert pt.period == pytest.approx(_vdp_period_ivp(1.0), abs=1e-8)
    assert abs(pt.trivial - 1) < 1e-6
    orb = pt.orbit
    t, X = orb.sample(4000)
    div = np.mean(1.0 * (1 - X[0] ** 2)) * pt.period
    (mu2,) = [m for m in pt.multipliers if abs(m - pt.trivial) > 0]
    assert mu2.real == pytest.approx(np.exp(div), rel=1e-6)
    assert pt.stable


def test_van_der_pol_continued_to_mu5_matches_solve_ivp():
    """Oracle: DOP853 (rtol 1e-13) period of van der Pol at mu = 5 (about 11.6122);
    the branch is continued from mu = 1 and lands exactly on p_max = 5."""
    f, jac = van_der_pol()
    seed = circle_seed(2.0, 2 * np.pi, 1.0)
    seed = CycleSeed(seed.t, np.array([seed.x[0], -seed.x[1]]), seed.period, seed.p)
    br = continue_periodic_orbits(f, jac, seed, options=PeriodicOptions(
        ntst=60, step=0.2, step_max=1.0, p_max=5.0, max_steps=100, adapt_every=2))
    assert br.status is Status.UPPER_BOUND
    last = br.points[-1]
    assert last.p == pytest.approx(5.0, abs=1e-12)
    t5 = _vdp_period_ivp(5.0)
    assert t5 == pytest.approx(11.6122, abs=1e-4)
    assert last.period == pytest.approx(t5, abs=1e-6)
    assert abs(last.trivial - 1) < 1e-6
    assert np.all(br.stable)
    assert np.all(np.diff(br.period) > 0)  # the period grows with mu


def test_mesh_adaptation_keeps_accuracy_on_stiff_cycle():
    """Oracle: DOP853 period at mu = 5.  With only 20 intervals, the uniform mesh misses the
    period by > 1e-3, the adapted mesh (equidistributing |x^(m+1)|^(1/(m+1))) gets within 1e-4
    and puts its smallest intervals at the fast jumps."""
    f, jac = van_der_pol()
    t5 = _vdp_period_ivp(5.0)
    sol = solve_ivp(lambda t, x: f(x, 5.0), (0, 4 * t5), [2.0, 0.0], method="DOP853",
                    rtol=1e-10, atol=1e-10, dense_output=True)
    t = np.linspace(3 * t5, 4 * t5, 400, endpoint=False)
    seed = CycleSeed(t, sol.sol(t), t5, 5.0)
    fine = refine_periodic_orbit(f, jac, seed, options=PeriodicOptions(ntst=100), adapt=2)
    assert fine.period == pytest.approx(t5, abs=1e-8)
    uni = refine_periodic_orbit(f, jac, fine.orbit, options=PeriodicOptions(ntst=20), adapt=0)
    ada = refine_periodic_orbit(f, jac, fine.orbit, options=PeriodicOptions(ntst=20), adapt=3)
    assert abs(uni.period - t5) > 1e-3
    assert abs(ada.period - t5) < 1e-4
    h = np.diff(ada.orbit.mesh)
    assert h.max() / h.min() > 5
    # smallest interval where |x'| is largest
    j = np.argmin(h)
    tm = 0.5 * (ada.orbit.mesh[j] + ada.orbit.mesh[j + 1]) * ada.period
    xdot = f(ada.orbit(tm)[:, 0], 5.0)
    assert np.linalg.norm(xdot) > 5.0


def test_refine_polishes_a_rough_nonuniform_predicted_cycle():
    """Oracle: exact cycle of r' = r (p - r^2) (radius sqrt(p), period pi) from a seed with
    a 10 % wrong radius and period, irregular sample times and an off-centre shift."""
    nf = NormalForm(omega=2.0, c=-1.0)
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0, 1.1 * np.pi, 30))
    th = 2 * t / 1.1
    x = 1.1 * 0.5 * np.array([np.cos(th), np.sin(th)]) + 0.02
    pt = refine_periodic_orbit(nf.f, nf.jac, CycleSeed(t - t[0], x, 1.1 * np.pi, 0.25),
                               options=PeriodicOptions(ntst=16))
    assert pt.period == pytest.approx(np.pi, rel=1e-10)
    assert pt.amplitude == pytest.approx(0.5, rel=1e-7)
    assert pt.p == 0.25
    N = pt.orbit.nodes[:: pt.orbit.ncol]  # mesh points: superconvergent, O(h^(2m))
    np.testing.assert_allclose(np.hypot(N[:, 0], N[:, 1]), 0.5, rtol=1e-10)
    _, X = pt.orbit.sample(50)
    np.testing.assert_allclose(np.hypot(X[0], X[1]), 0.5, rtol=1e-7)  # O(h^(m+1)) between


def test_stopping_rules_callback_amplitude_and_storage():
    """Oracle: radius sqrt(p) of the supercritical normal form: the amplitude bound stops
    the first point past it; a callback stops when asked; store_orbits=False keeps only
    the first and last orbits."""
    nf = NormalForm(omega=2.0, c=-1.0)
    H = _hopf(nf, 2)
    br = continue_periodic_orbits(nf.f, nf.jac, H, options=PeriodicOptions(
        ntst=12, step=0.05, max_amplitude=0.5, max_steps=200))
    assert br.status is Status.LIMIT and br.end.label == "max_amplitude"
    assert br.amplitude[-1] > 0.5 and np.all(br.amplitude[:-1] <= 0.5)
    seen = []

    def stop_at_third(point):
        assert point.orbit is not None  # the callback always sees the orbit
        seen.append(point.p)
        return len(seen) == 3

    br = continue_periodic_orbits(nf.f, nf.jac, H, callback=stop_at_third,
                                  options=PeriodicOptions(ntst=12, store_orbits=False))
    assert br.status is Status.CALLBACK
    assert len(br.points) == 3
    assert br.points[0].orbit is not None and br.points[-1].orbit is not None
    assert br.points[1].orbit is None
    with pytest.raises(ValueError, match="not stored"):
        br.orbit(1)


def test_orbit_evaluation_is_the_exact_circle():
    """Oracle: the cycle of radius sqrt(p) with period pi: x(t) evaluated at arbitrary times
    (not nodes) lies on the circle and advances at angular rate omega = 2."""
    nf = NormalForm(omega=2.0, c=-1.0)
    pt = refine_periodic_orbit(nf.f, nf.jac, circle_seed(0.6, np.pi, 0.36),
                               options=PeriodicOptions(ntst=20), adapt=0)
    t = np.linspace(0, 3 * np.pi, 97)
    X = pt.orbit(t)
    np.testing.assert_allclose(np.hypot(X[0], X[1]), 0.6, rtol=5e-8)  # O(h^(m+1)) off-node
    ang = np.unwrap(np.arctan2(X[1], X[0]))
    np.testing.assert_allclose(np.diff(ang), 2 * np.diff(t), atol=3e-7)
    np.testing.assert_allclose(pt.orbit.mean, 0.0, atol=1e-12)


def test_periodic_option_errors_name_the_option():
    """Oracle: the documented validation messages (option name and allowed range)."""
    for kwargs, msg in [
        ({"ntst": 1}, "ntst must be an integer >= 2"),
        ({"ncol": 9}, r"ncol must be an integer \[1, 7\]"),
        ({"step": 2.0}, "step must lie in"),
        ({"floquet": "some"}, "floquet must be"),
        ({"linear_solver": "dense"}, "linear_solver must be one of"),
        ({"direction": 0}, "direction must be one of"),
        ({"detect": ("XX",)}, "detect entries"),
        ({"p_min": 1.0, "p_max": 0.0}, "p_min must be < p_max"),
        ({"rtol": 0.0}, "rtol must be a finite number > 0"),
        ({"blas_threads": 0}, "blas_threads must be an integer >= 1"),
    ]:
        with pytest.raises(ValueError, match=msg):
            PeriodicOptions(**kwargs)
    nf = NormalForm()
    with pytest.raises(ValueError, match="shape"):
        refine_periodic_orbit(nf.f, nf.jac, CycleSeed(np.arange(5.0), np.zeros((5, 2)), 6.0, 0.0))
    with pytest.raises(TypeError, match="seed must be"):
        continue_periodic_orbits(nf.f, nf.jac, (np.zeros(2), 0.0))


def test_finite_difference_jacobian_fallback():
    """Oracle: radius sqrt(p) and period pi of the supercritical normal form, with jac=None
    (Jacobians by forward differences of the batched right-hand side)."""
    nf = NormalForm(omega=2.0, c=-1.0)
    H = _hopf(nf, 2)
    br = continue_periodic_orbits(nf.f, None, H, f_batch=nf.f_batch, options=PeriodicOptions(
        ntst=16, step=0.1, max_steps=6))
    np.testing.assert_allclose(br.amplitude, np.sqrt(br.p), rtol=1e-7)
    np.testing.assert_allclose(br.period, np.pi, rtol=1e-9)
    assert abs(br.points[-1].trivial - 1) < 1e-6


def test_explicit_seed_direction_and_p_min_landing():
    """Oracle: published van der Pol period at mu = 1 as the start, and the DOP853 period at
    mu = 0.5 where the branch (continued with direction=-1) must land exactly on p_min."""
    f, jac = van_der_pol()
    seed = circle_seed(2.0, 2 * np.pi, 1.0)
    seed = CycleSeed(seed.t, np.array([seed.x[0], -seed.x[1]]), seed.period, seed.p)
    br = continue_periodic_orbits(f, jac, seed, options=PeriodicOptions(
        ntst=30, step=0.1, direction=-1, p_min=0.5, max_steps=50))
    assert br.status is Status.LOWER_BOUND
    assert br.period[0] == pytest.approx(VDP_T1, abs=1e-7)
    assert np.all(np.diff(br.p) < 0)
    assert br.p[-1] == pytest.approx(0.5, abs=1e-12)
    assert br.period[-1] == pytest.approx(_vdp_period_ivp(0.5), abs=1e-8)
