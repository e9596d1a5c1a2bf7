"""The exact reference where the series is out of its depth: the full model's cycles by collocation.

Oracles: central differences (the actuated field's Jacobians); direct time integration of the full model with
scipy's Radau (a cycle found by collocation is a periodic orbit of Eqs. 1-10: the state returns after its period
and the amplitude holds); the paper's L_b = 20 mm rotor, purely oil whip (Fig. 3: the branch born at omega_w is
unstable and runs to lower speeds), whose branch followed to the wall has no cycle past omega_w; the
continuation's own fold event (the cycles on both sides of a fold that one step jumped); the reference's own
summary (replay's evidence, read back from the log's metadata, is the run's).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cosim.run.reference import evidence_from_metadata, reference_cycle
from plant.actuated_rotor import ActuatedRotor, ActuatorLaw
from plant.linear import instability_speed
from plant.model import build_model
from plant.operating_point import OperatingPoint, rpm_to_rad_s
from plant.scenario import load_scenario
from plant.transient import measure_cycle


@pytest.fixture(scope="module")
def rotor():
    m = build_model(load_scenario())
    return m, instability_speed(m).speed_rad_s


def _fd(f, Y: np.ndarray, rows: int, cols: np.ndarray, h: float = 1e-6) -> np.ndarray:
    out = np.zeros((Y.shape[1], rows, cols.size))
    for j, c in enumerate(cols):
        Yp, Ym = Y.copy(), Y.copy()
        Yp[c] += h
        Ym[c] -= h
        out[:, :, j] = ((f(Yp) - f(Ym)) / (2 * h)).T
    return out


def test_actuated_field_jacobians_are_its_derivatives(rotor):
    """Oracle: central differences. The ODE field's Jacobian with one actuator below its force limit and one held
    at it (slope 0 there), and the DDE form's two Jacobians; with z = the state's own u_yf the DDE field is the
    ODE field."""
    m, w = rotor
    ar = ActuatedRotor(m, w, ActuatorLaw.of(m, -2e13, 0.02, 1e-4))
    rng = np.random.default_rng(3)
    Y = 0.01 * rng.standard_normal((m.n_state, 3))
    for b, u in zip(m.actuator_bearings, (0.05, 0.3), strict=True):  # 4.5e-6 m: 1.8 mN (free); 2.7e-5 m: 0.39 N
        Y[m.foundation_dofs[b, 0]] += u  # (held at 0.02 N); the journal moves with its foundation
        Y[m.journal_dofs[b, 0]] += u
    assert np.abs(ar.law.force(ar._u(Y[ar.fy]))[1]).max() == pytest.approx(0.02)
    J = ar.jac_batch(Y, 3.0)
    num = _fd(lambda Z: ar.f_batch(Z, 3.0), Y, m.n_state, np.arange(m.n_state))
    assert np.max(np.abs(J - num)) < 1e-8 * np.max(np.abs(J))
    assert np.all(J[:, m.n_dof:, ar.fy[1]] == ar._jx(Y, 3.0)[:, m.n_dof:, ar.fy[1]])  # held: no slope
    A, B = ar.jac_delayed(Y, Y[ar.fy], 3.0)
    np.testing.assert_array_equal(ar.f_delayed(Y, Y[ar.fy], 3.0), ar.f_batch(Y, 3.0))
    numB = _fd(lambda Z: ar.f_delayed(Y, Z, 3.0), Y[ar.fy].copy(), m.n_state, np.arange(2))
    assert np.max(np.abs(B - numB)) < 1e-6 * np.max(np.abs(B))
    np.testing.assert_allclose(A[:, :, ar.fy] + B, J[:, :, ar.fy], rtol=1e-12, atol=1e-9)


def test_near_fold_reference_is_a_periodic_orbit_of_the_full_model(rotor):
    """A controlled cycle just below its fold (gamma = -2e13, continuous actuator, +4.05 rpm; the fold is at
    +4.09 rpm): the series is not converged at P = 31, the reference is the collocation's stable cycle. Oracle:
    direct integration (Radau, rtol 1e-9, exact Jacobian) from the reference's state for three periods returns to
    it within 1e-5 of c_r and keeps its RMS within 1e-4."""
    m, w = rotor
    op = OperatingPoint.at(m, speed_offset_rad_s=rpm_to_rad_s(4.05), omega_w_rad_s=w)
    ref = reference_cycle(op, -2e13, order=None)
    assert ref.source == "collocation" and "not converged" in ref.fallback_reason
    c = ref.cycle
    assert c.stable and 0.9 < c.max_multiplier < 1.0 and c.trivial_multiplier_error < 1e-6
    assert c.error_rms is not None and c.error_rms < 1e-4 * c.amplitude_rms(0)
    assert evidence_from_metadata(ref.metadata()) == ref.summary_dict()  # what replay reads back from the log
    T, speed = c.period_s, op.speed_rad_s
    scale = np.concatenate([np.full(m.n_dof, m.bearing.clearance), np.full(m.n_dof, m.bearing.clearance * speed)])
    sol = solve_ivp(lambda _t, W: m.rhs(W, speed, -2e13), (0.0, 3 * T), c.state_at(0), method="Radau",
                    jac=lambda _t, W: m.jacobian(W, speed, -2e13), rtol=1e-9, atol=1e-9 * scale, dense_output=True)
    assert np.max(np.abs((sol.sol(3 * T) - c.state_at(0)) / scale)) < 1e-5
    t = np.linspace(0.0, 3 * T, 3001)
    r = m.relative(sol.sol(t)[: m.n_dof])[0]
    got = measure_cycle(t, r, op.relative_offset_m[0], m.bearing.clearance, periods=2).amplitude_rms_bearing1
    assert got == pytest.approx(c.amplitude_rms(0), rel=1e-4)


def test_a_missing_cycle_is_not_converged_and_the_branch_shows_there_is_none(rotor):
    """Oracle: the paper's L_b = 20 mm rotor is purely whip (Fig. 3): uncontrolled, +5 rpm past omega_w, the series
    has no cycle, which the reference reports as not converged (there is nothing to compare between orders),
    and the branch born at the Hopf point, followed to eps 0.9, runs to lower speeds without a cycle at +5 rpm."""
    m, w = rotor
    op = OperatingPoint.at(m, speed_offset_rad_s=rpm_to_rad_s(5.0), omega_w_rad_s=w)
    ref = reference_cycle(op, 0.0, order=None)
    assert ref.cycle is None and ref.converged is None and ref.source == "collocation"
    assert ref.complete and ref.search.cycles == [] and "no stable cycle" in ref.statement
    assert "which is not the same as no cycle" in ref.fallback_reason
    d = ref.summary_dict()
    assert d["complete"] and d["cycles"] == [] and d["amplitude_rms_bearing1"] is None
    assert evidence_from_metadata(ref.metadata()) == d  # what replay reads back from the log


@pytest.mark.slow
def test_a_fold_inside_one_step_does_not_hide_its_cycles(rotor):
    """gamma = -8e13 through 10 samples of delay at 5 kHz (a DDE), +3 rpm: the branch turns back at a fold at about
    +3.15 rpm within one step whose ends both lie below +3 rpm. Oracle: the continuation's located fold, beyond the
    run's speed: the reference still finds the two (unstable) cycles on its sides, and no stable one."""
    from plant.sampled_control import SampledActuator

    m, w = rotor
    op = OperatingPoint.at(m, speed_offset_rad_s=rpm_to_rad_s(3.0), omega_w_rad_s=w)
    ref = reference_cycle(op, -8e13, order=None, actuator=SampledActuator(5000.0, 10), force_limit_n=1.0)
    amps = sorted(c.amplitude_rms(0) for c in ref.search.cycles)
    assert ref.complete and len(amps) == 2 and not any(c.stable for c in ref.search.cycles)
    assert amps == pytest.approx([0.0927, 0.1044], abs=5e-4)
