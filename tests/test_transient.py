"""Direct time integration against the CMR-predicted cycles (oracle: time integration)."""

import numpy as np
import pytest

from plant.linear import instability_speed
from plant.rotor_cmr import reduce_rotor
from plant.transient import measure_cycle, simulate_transient, start_state

RPM = 30 / np.pi


def test_measure_cycle_on_a_known_signal():
    """Oracle: an exact circular orbit of radius 0.1 c_r at 20 Hz: RMS 0.1, f = 20 Hz, no growth."""
    t = np.linspace(0, 1, 20001)
    c = 1e-4
    r_e = np.array([1e-5, -2e-5])
    r = r_e[:, None] + 0.1 * c * np.array([np.cos(2 * np.pi * 20 * t), np.sin(2 * np.pi * 20 * t)])
    m = measure_cycle(t, r, r_e, c)
    assert m.amplitude_rms_bearing1 == pytest.approx(0.1, rel=1e-6)
    assert m.frequency_hz == pytest.approx(20.0, rel=1e-6)
    assert abs(m.growth_rate_per_s) < 1e-6


def test_transient_stays_on_predicted_stable_cycle(model_for):
    """Oracle: direct integration (Radau, exact Jacobian) started on the CMR cycle stays on it: 17.5 mm, +2 rpm."""
    m = model_for("bearing.length=0.0175")
    w = instability_speed(m).speed_rad_s + 2 / RPM
    red = reduce_rotor(m, w, order=11)
    (cyc,) = [c for c in red.cycles() if c.stable]
    w0, eq = start_state(m, w, "cycle", cyc.amplitude_rms(0))
    tr = simulate_transient(m, w, w0, 3.0)
    meas = measure_cycle(tr.t, tr.relative_bearing(m, 0), np.array(eq.bearings[0].journal_displacement_m),
                         m.bearing.clearance)
    assert meas.amplitude_rms_bearing1 == pytest.approx(cyc.amplitude_rms(0), rel=5e-3)
    assert meas.frequency_hz == pytest.approx(cyc.frequency_hz, rel=1e-4)
    assert abs(meas.growth_rate_per_s) < 2e-3  # vs |b1| ~ 0.015 1/s off the cycle


def test_whip_grows_outside_the_unstable_cycle(model_for):
    """Oracle: paper Fig. 4a. 20 mm, -2 rpm: outside the unstable cycle the orbit grows, inside it decays."""
    m = model_for("bearing.length=0.02")
    w = instability_speed(m).speed_rad_s - 2 / RPM
    red = reduce_rotor(m, w, order=11)
    (cyc,) = red.cycles()
    assert not cyc.stable
    rates = []
    for factor in (0.8, 1.15):
        w0, eq = start_state(m, w, "cycle", factor * cyc.amplitude_rms(0))
        tr = simulate_transient(m, w, w0, 3.0)
        meas = measure_cycle(tr.t, tr.relative_bearing(m, 0), np.array(eq.bearings[0].journal_displacement_m),
                             m.bearing.clearance)
        rates.append(meas.growth_rate_per_s)
    assert rates[0] < -2e-3 and rates[1] > 2e-3


def test_contact_is_an_event_not_a_crash(default_model):
    """Oracle: the contract. A large orbit at 20 mm above omega_w reaches the wall and is reported."""
    m = default_model
    w = instability_speed(m).speed_rad_s + 200 / RPM
    w0, _ = start_state(m, w, "perturbed", 0.4)
    tr = simulate_transient(m, w, w0, 20.0, contact_limit=0.6)
    assert tr.contact is not None and tr.contact.eccentricity == pytest.approx(0.6, abs=1e-3)
    assert np.all(np.isfinite(tr.w))
