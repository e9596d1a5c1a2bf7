"""Center manifold reduction: closed-form normal forms, Kuznetsov's l1, invariance residual, paper results."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from plant.cmr import (
    CMRError,
    HopfProblem,
    amplitude_roots,
    fold_of_cycles,
    orders_needed,
    solve_invariance,
    truncation_error,
)
from plant.cmr_study import cmr_study
from plant.gamma_design import coefficients_vs_gamma
from plant.jets import Jet, JetSpace
from plant.linear import first_order_pencil, instability_speed
from plant.lyapunov import first_lyapunov
from plant.rotor_cmr import RPM, reduce_rotor, rotor_nonlinearity

LAM = -0.02 + 3.0j
ALPHA, BETA, DELTA, EPS = -0.7, 0.4, 0.25, -0.9  # cubic and quintic normal-form coefficients


def hidden_normal_form(n=12, seed=3, slaved=0.0, coupling=0.0, lam=LAM):
    """z' = B^-1 A z + ... equal to a Hopf normal form in y = T^-1 z, hidden by a random T and B.

    In y = (u, v, y3..): (u + iv)' = lam (u+iv) + (ALPHA+iBETA)|.|^2 (u+iv) + (DELTA+iEPS)|.|^4 (u+iv);
    y_j' = mu_j y_j + slaved * u^2 (a quadratic centre manifold, same reduced dynamics);
    coupling adds coupling * y3 * u to u' (this changes c1: checked against Kuznetsov).
    """
    rng = np.random.default_rng(seed)
    T = rng.normal(size=(n, n)) + n * np.eye(n)
    Bm = rng.normal(size=(n, n))
    Bm = Bm @ Bm.T + n * np.eye(n)
    mu = -rng.uniform(0.5, 4.0, size=n - 2)
    J = np.zeros((n, n))
    J[:2, :2] = [[lam.real, -lam.imag], [lam.imag, lam.real]]
    J[2:, 2:] = np.diag(mu)
    Tinv = np.linalg.inv(T)
    A = Bm @ T @ J @ Tinv

    def F(space: JetSpace, w: np.ndarray) -> np.ndarray:
        y = Tinv @ w
        u, v, y3 = (Jet(space, y[i].copy()) for i in range(3))
        r2 = u * u + v * v
        r4 = r2 * r2
        g = np.zeros((n, space.size), dtype=complex)
        g[0] = ((u * ALPHA - v * BETA) * r2 + (u * DELTA - v * EPS) * r4 + y3 * u * coupling).coef
        g[1] = ((u * BETA + v * ALPHA) * r2 + (u * EPS + v * DELTA) * r4).coef
        g[2:] = (u * u).coef[None, :] * slaved
        return Bm @ T @ g

    # eigenvector: y = (1, -i)/2 on the critical pair, so that u + i v = p exactly
    phi = T @ np.concatenate([[0.5, -0.5j], np.zeros(n - 2)])
    # left eigenvector of the pencil: psi^H A = lam psi^H B with psi^H = x^T T^-1 B^-1, J^T x = lam x
    x = np.concatenate([[1.0, 1.0j], np.zeros(n - 2)])
    psi = (x @ Tinv @ np.linalg.inv(Bm)).conj()
    psi = psi / np.conj(np.conj(psi) @ (Bm @ phi))
    return sp.csc_matrix(A), sp.csc_matrix(Bm), F, phi, psi, T, mu


def test_hidden_normal_form_is_recovered_exactly():
    """Oracle: a Hopf normal form with known cubic AND quintic coefficients, hidden by random linear maps."""
    A, B, F, phi, psi, _, _ = hidden_normal_form()
    par = solve_invariance(HopfProblem(A, B, F, LAM, phi, psi), order=7)
    np.testing.assert_allclose(par.resonant[0], ALPHA + 1j * BETA, rtol=1e-10)
    np.testing.assert_allclose(par.resonant[1], DELTA + 1j * EPS, rtol=1e-10)
    assert abs(par.resonant[2]) < 1e-10  # no septic term
    # the cycle radius: b1 + ALPHA s + DELTA s^2 = 0
    s_exact = np.roots([DELTA, ALPHA, LAM.real])
    s_exact = sorted(r.real for r in s_exact if r.real > 0)
    got = [s for s, _ in amplitude_roots(par.amplitude_coefficients)]
    np.testing.assert_allclose(got, s_exact, rtol=1e-10)


def test_slaved_modes_give_closed_form_manifold():
    """Oracle: y_j' = mu_j y_j + q u^2 has the centre manifold y_j = q/4 [p^2/(2 lam - mu_j) + ...] and
    leaves the reduced dynamics unchanged (exact normal form)."""
    q = 0.8
    A, B, F, phi, psi, T, mu = hidden_normal_form(slaved=q)
    par = solve_invariance(HopfProblem(A, B, F, LAM, phi, psi), order=5)
    np.testing.assert_allclose(par.resonant[0], ALPHA + 1j * BETA, rtol=1e-10)
    Tinv = np.linalg.inv(T)
    y20 = Tinv @ par.W[:, par.space.index((2, 0))]
    y11 = Tinv @ par.W[:, par.space.index((1, 1))]
    # u = (p + conj p)/2, so u^2 = (p^2 + 2 p pbar + pbar^2)/4
    np.testing.assert_allclose(y20[2:], q / 4 / (2 * LAM - mu), rtol=1e-10)
    np.testing.assert_allclose(y11[2:], q / 2 / (2 * LAM.real - mu), rtol=1e-10)


def test_c1_matches_kuznetsov_on_coupled_system():
    """Oracle: Kuznetsov's projection formula for the first Lyapunov coefficient (independent code path)."""
    lam_c = 3.0j  # exactly critical, where the normal-form c1 and Kuznetsov's c1 coincide
    A, B, F, phi, psi, _, _ = hidden_normal_form(slaved=1.3, coupling=0.9, lam=lam_c)
    par = solve_invariance(HopfProblem(A, B, F, lam_c, phi, psi), order=3)
    c1, l1 = first_lyapunov(A, B, F, lam_c.imag, phi, psi)
    assert abs(par.resonant[0] / c1 - 1) < 1e-10
    assert abs(par.resonant[0].real - ALPHA) > 1e-2  # the coupling through the slaved mode did change c1
    assert l1 == pytest.approx(c1.real / lam_c.imag)


@pytest.mark.parametrize("length, gamma", [(0.0175, 0.0), (0.02, 0.0), (0.02, -5e13)])
def test_rotor_c1_matches_kuznetsov(model_for, length, gamma):
    """Oracle: Kuznetsov's formula with jet-exact 2nd/3rd derivatives, at omega_w; agreement to 1e-8 relative."""
    m = model_for(f"bearing.length={length}")
    w = instability_speed(m).speed_rad_s
    red = reduce_rotor(m, w, order=3, gamma=gamma)
    A, B = first_order_pencil(m, red.equilibrium, gamma)
    q = red.param.W[:, red.param.space.index((1, 0))]
    from plant.cmr import critical_eigentriplet

    _, _, psi = critical_eigentriplet(A, B, red.param.lam * (1 + 1e-7))
    psi = psi / np.conj(np.conj(psi) @ (B @ q))
    c1, _ = first_lyapunov(A, B, rotor_nonlinearity(m, red.equilibrium, gamma), red.param.lam.imag, q, psi)
    assert abs(red.param.resonant[0] / c1 - 1) < 1e-8


def test_invariance_residual_falls_with_order(default_model):
    """Oracle: the full nonlinear vector field. DW(p) r(p) - F(w_e + W(p)) shrinks as the order P grows."""
    m = default_model
    w = instability_speed(m).speed_rad_s
    theta = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    a = 0.04
    res = []
    for order in (3, 5, 7, 9):
        red = reduce_rotor(m, w, order=order)
        p1 = a * np.exp(1j * theta)
        states = red.equilibrium.state[:, None] + red.param.evaluate(p1)
        lhs = red.param.time_derivative(p1)
        rhs = m.rhs(states, w)
        res.append(np.max(np.abs(lhs - rhs)) / np.max(np.abs(rhs)))
    assert all(r2 < r1 / 3 for r1, r2 in zip(res, res[1:], strict=False)), res


def test_paper_qualitative_results(model_for):
    """Oracle: the paper's Fig. 3 (qualitative). 17.5 mm: whirl; 18.75 mm: whirl turning into whip at a fold
    just past omega_w; 20 mm: whip. Fig. 6: gamma = -8e13 N/m^3 turns 20 mm whip into whirl."""
    kinds = {}
    for length in (0.0175, 0.01875, 0.02):
        m = model_for(f"bearing.length={length}")
        st = cmr_study(m, order=11, offsets_rpm=np.array([2.0]))
        kinds[length] = (st.to_dict()["classification"], st.fold)
    assert kinds[0.0175][0] == "supercritical"
    assert kinds[0.0175][1] is not None and kinds[0.0175][1]["speed_offset_rpm"] > 5.0  # safe >= 5 rpm past
    assert kinds[0.01875][0] == "supercritical"
    assert 0 < kinds[0.01875][1]["speed_offset_rpm"] < 1.0
    assert kinds[0.02][0] == "subcritical"
    m20 = model_for("bearing.length=0.02")
    w = instability_speed(m20).speed_rad_s
    assert reduce_rotor(m20, w, order=5, gamma=-8e13).classification() == "supercritical"


def test_control_shrinks_the_whirl_cycle(model_for):
    """Oracle: Fig. 6a (qualitative): a hardening gamma shrinks the 17.5 mm stable cycle at +5 rpm."""
    m = model_for("bearing.length=0.0175")
    w = instability_speed(m).speed_rad_s
    amps = []
    for g in (0.0, -8e12, -8e13):
        red = reduce_rotor(m, w + 5 * np.pi / 30, order=11, gamma=g)
        amps.append(min(c.amplitude_rms(0) for c in red.cycles() if c.stable))
    assert amps[0] > amps[1] > amps[2]


def test_c1_is_affine_in_gamma(default_model):
    """Oracle: gamma u_yf^3 enters at cubic order only (u_yf,e = 0), so W_2 is gamma-free and c1 is affine."""
    w = instability_speed(default_model).speed_rad_s
    c = coefficients_vs_gamma(default_model, w, np.array([0.0, -2e13, -6e13]), order=5)[:, 0]
    assert (c[2] - c[0]) / 6 == pytest.approx((c[1] - c[0]) / 2, rel=1e-9)


def test_small_cycle_amplitude_convention(default_model):
    """Oracle: the eigenvector scaling. At small a, the RMS of bearing 1's motion is a c_r (to O(a^2))."""
    w = instability_speed(default_model).speed_rad_s
    red = reduce_rotor(default_model, w, order=5)
    for a in (1e-3, 1e-2):
        assert red.cycle(a).amplitude_rms(0) == pytest.approx(a, rel=5 * a)


def test_orders_up_to_15_and_bad_order(default_model):
    """Oracle: the order contract (odd, 3..41; None is no order: the adaptive one is
    plant.cmr_convergence's); high orders run and keep the low coefficients."""
    w = instability_speed(default_model).speed_rad_s
    r5 = reduce_rotor(default_model, w, order=5)
    r15 = reduce_rotor(default_model, w, order=15)
    assert len(r15.param.resonant) == 7
    np.testing.assert_allclose(r15.param.resonant[:2], r5.param.resonant, rtol=1e-12)
    for bad in (4, 1, 43, None):
        with pytest.raises(CMRError, match="odd integer"):
            reduce_rotor(default_model, w, order=bad)


def test_fold_and_roots_helpers():
    """Oracle: closed forms for g(s) = b1 + c1 s + d1 s^2: roots and the fold s_f = -c1/(2 d1)."""
    b1, c1, d1 = 0.01, -1.0, 20.0
    s_f, b1_f = fold_of_cycles(np.array([b1, c1, d1]))
    assert s_f == pytest.approx(-c1 / (2 * d1))
    assert b1_f == pytest.approx(c1**2 / (4 * d1))
    roots = amplitude_roots(np.array([b1, c1, d1]))
    exact = sorted(np.roots([d1, c1, b1]).real)
    np.testing.assert_allclose([r for r, _ in roots], exact)
    assert [st for _, st in roots] == [True, False]


def test_truncation_equals_a_direct_reduction(model_for):
    """Oracle: the order-by-order solve: the order-7 truncation of an order-11 reduction is the order-7
    reduction itself (same W and resonant coefficients to rounding), so P-2 and P-4 come for free."""
    m = model_for("bearing.length=0.0175")
    w = instability_speed(m).speed_rad_s
    r11, r7 = reduce_rotor(m, w, order=11), reduce_rotor(m, w, order=7)
    t7 = r11.truncated(7)
    np.testing.assert_allclose(t7.param.resonant, r7.param.resonant, rtol=1e-9)
    np.testing.assert_allclose(t7.param.W, r7.param.W, rtol=1e-9, atol=1e-12 * np.abs(r7.param.W).max())
    with pytest.raises(CMRError, match="cannot truncate"):
        r7.truncated(11)


def test_truncation_error_and_orders_needed():
    """Oracle: a geometric sequence v_k = L + c r^k: the estimate from three terms is the exact error c r^2 of
    the last, and the steps needed to reach tol are ceil(log(tol / err) / log r)."""
    L, c, r = 5.77, 0.4, 0.5
    v = [L + c, L + c * r, L + c * r**2]
    assert truncation_error(v) == pytest.approx(c * r**2, rel=1e-12)
    assert orders_needed(v, 1e-3) == int(np.ceil(np.log(1e-3 / (c * r**2)) / np.log(r)))
    assert truncation_error([1.0, np.nan, 1.0]) == np.inf  # the root is missing at one order
    assert orders_needed([1.0, 2.0, 4.0], 1e-3) is None  # not contracting


def test_impossible_cycles_are_flagged_and_dropped(default_model):
    """Oracle: geometry and the linear whirl frequency. On the 20 mm rotor with gamma = -8e13 at -2.5 rpm
    the order-11 amplitude equation has a 'stable' root far outside the bearing (eps_max ~ 1e4, ~157 kHz):
    it is flagged invalid (radius, wall, frequency) and cycles() leaves it out."""
    w = instability_speed(default_model).speed_rad_s
    red = reduce_rotor(default_model, w - 2.5 / RPM, order=11, gamma=-8e13)
    every = red.cycles(include_invalid=True)
    wild = [c for c in every if c.eccentricity_max(0) >= 1]
    assert wild and all(not c.valid for c in wild)
    d = wild[0].to_dict()
    assert d["valid"] is False and d["within_series_radius"] is False
    assert any("bearing wall" in why for why in d["invalid_reasons"])
    assert all(c.valid and c.eccentricity_max(0) < 1 for c in red.cycles())


def test_cli_cmr_never_marks_an_impossible_cycle_valid():
    """Oracle: the bearing wall (eps < 1) and the series radius: the reproduction of the reported case."""
    p = subprocess.run([str(Path(sys.executable).with_name("rotor-cosim")), "cmr", "--gamma", "-8e13", "--order", "11",
                        "--speed-offsets-rpm=-4:1:0.5", "--json"], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert any(not b["valid"] for b in d["branch"])
    for b in d["branch"]:
        if b["eccentricity_max_bearing1"] >= 1 or b["within_series_radius"] is False:
            assert b["valid"] is False
    assert all(b["eccentricity_max_bearing1"] < 1 for b in d["branch"] if b["valid"])


def test_orbit_plot_draws_stable_and_unstable(model_for):
    """Oracle: 17.5 mm between omega_w and the fold has a stable and an unstable cycle at each speed:
    both kinds are drawn (not every second branch entry)."""
    from reports.cmr_plots import orbits_to_draw

    st = cmr_study(model_for("bearing.length=0.0175"), order=11, offsets_rpm=np.array([2.0, 4.0]))
    kinds = {c.stable for _, c in orbits_to_draw(st)}
    assert kinds == {True, False}


@pytest.mark.slow
def test_adaptive_fold_matches_the_continuation(model_for):
    """Oracle: numerical continuation (plant.continuation): the 17.5 mm fold of cycles at +5.770 rpm. The
    adaptive order gets there (P = 11 alone is 0.25 rpm off) and its error estimate covers the difference."""
    from plant.cmr import OrderControl
    from plant.fold import converged_fold

    m = model_for("bearing.length=0.0175")
    w = instability_speed(m).speed_rad_s
    onset = reduce_rotor(m, w, order=11)
    fold = converged_fold(m, w, onset, gamma=0.0, control=OrderControl(fold_tol_rpm=2e-3, time_budget_s=120))
    assert fold["order"] > 11
    assert fold["speed_offset_rpm"] == pytest.approx(5.770, abs=0.02)
    assert abs(fold["speed_offset_rpm"] - 5.770) <= 3 * fold["error_rpm"] + 2e-3
