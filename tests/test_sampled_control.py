"""The sampled actuator (zero-order hold + N-sample delay) in the reduction: plant.sampled_control."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controller.law import ControlLaw
from plant.linear import instability_speed
from plant.model import build_model
from plant.rotor_cmr import RPM, critical_pair, reduce_rotor, sampled_reference_cycle
from plant.sampled_control import SampledActuator
from plant.scenario import resolve_scenario

GAMMA = -8e13


@pytest.fixture(scope="module")
def default_job():
    """The default job's operating point: 20 mm, omega_w + 5 rpm."""
    model = build_model(resolve_scenario(None, []))
    w = instability_speed(model).speed_rad_s
    return model, w, w + 5.0 / RPM


def test_transfer_is_the_hold_and_delay_closed_form():
    """Oracle: the describing function of sample, N-sample delay and zero-order hold, written out by hand,
    H(i w) = e^{-i w (N + 1/2) T} sin(w T / 2) / (w T / 2), and H(0) = 1."""
    for fs, n in ((1000.0, 0), (2000.0, 3), (5000.0, 10)):
        act = SampledActuator(fs, n)
        T = 1.0 / fs
        for w in (1.0, 131.0, 2000.0):
            x = w * T / 2
            expected = np.exp(-1j * w * (n + 0.5) * T) * np.sin(x) / x
            assert abs(act.phase_factor(w) - expected) < 1e-12
        assert act.transfer(0.0) == pytest.approx(1.0)
        assert act.lag_s == pytest.approx((n + 0.5) / fs)


@pytest.mark.parametrize("bad", [dict(sample_rate_hz=0.0), dict(sample_rate_hz=float("nan")),
                                 dict(sample_rate_hz=1000.0, delay_samples=-1),
                                 dict(sample_rate_hz=1000.0, delay_samples=1.5)])
def test_bad_actuator_is_refused_with_its_name(bad):
    with pytest.raises(ValueError, match="sample rate|delay samples"):
        SampledActuator(**bad)


def test_cubic_coefficient_is_affine_with_the_phase_factor(default_job):
    """Oracles: (1) dR_21/dgamma from two independent reductions (plant.rotor_cmr.reduce_rotor) equals the
    closed form kappa; (2) through a 1 kHz actuator R_21 = R_21(0) + gamma kappa H(Lambda_21) exactly."""
    model, _, speed = default_job
    r0 = reduce_rotor(model, speed, order=3, gamma=0.0).param.resonant[0]
    r1 = reduce_rotor(model, speed, order=3, gamma=GAMMA).param.resonant[0]
    cp = critical_pair(model, speed)
    kappa = cp.control_cubic_coefficient()
    assert abs((r1 - r0) / GAMMA - kappa) < 1e-9 * abs(kappa)
    act = SampledActuator(1000.0, 0)
    h = act.transfer(2 * cp.lam + np.conj(cp.lam))
    r_sampled = cp.reduction(GAMMA, 3, act).param.resonant[0]
    assert abs(r_sampled - (r0 + GAMMA * kappa * h)) < 1e-9 * abs(r_sampled)
    # the lag turns the control's share of c1: 20 mm at +5 rpm loses about a third of it at 1 kHz
    assert (kappa * h).real < 0.7 * kappa.real


def test_fast_sampling_recovers_the_continuous_reduction(default_job):
    """Oracle: plant.rotor_cmr.reduce_rotor (continuous actuator). The sampled order-5 coefficients tend to
    it linearly in the lag: at 1 MHz (lag 0.5 us) within 2e-3, and half the difference at 500 kHz."""
    model, _, speed = default_job
    cont = reduce_rotor(model, speed, order=5, gamma=GAMMA).param.amplitude_coefficients
    cp = critical_pair(model, speed)
    d1, d2 = (cp.reduction(GAMMA, 5, SampledActuator(fs, 0)).param.amplitude_coefficients - cont
              for fs in (1e6, 5e5))
    assert np.all(np.abs(d1[1:]) < 2e-3 * np.abs(cont[1:]))
    assert d1[1:] == pytest.approx(0.5 * d2[1:], rel=1e-2)
    ref, _ = sampled_reference_cycle(model, speed, GAMMA, order=5, sample_rate_hz=None)
    stable = [c for c in reduce_rotor(model, speed, order=5, gamma=GAMMA).cycles() if c.stable]
    assert ref.amplitude_rms(0) == pytest.approx(min(c.amplitude_rms(0) for c in stable), rel=1e-12)


def _lockstep(model, w, speed, fs, n, order, duration, tmp_path):
    from cosim.run.executor import run_inprocess
    from cosim.run.setup import RunConfig

    act = SampledActuator(fs, n)
    cp = critical_pair(model, speed)
    red = cp.reduction(GAMMA, order, act)
    stable = [c for c in red.cycles() if c.stable]
    cyc = min(stable, key=lambda c: c.a) if stable else None
    start = {"start_state": tuple(cyc.state_at(0, model, red))} if cyc else {"start_amplitude": 0.0335}
    cfg = RunConfig(name="sampled", duration_s=duration, log_dir=Path(tmp_path), plots=False, **start,
                    law=ControlLaw.uniform(GAMMA, delay_samples=n, sample_rate_hz=fs))
    out, _ = run_inprocess(model.scenario, cfg, fmu_cache=str(Path(tmp_path) / "fmu"), omega_w_rad_s=w)
    return cyc, out


@pytest.mark.slow
@pytest.mark.parametrize("fs, n", [(5000.0, 2), (2000.0, 0)])
def test_lockstep_amplitude_and_force_follow_the_delay(default_job, tmp_path, fs, n):
    """Oracle: lock-step runs (10 s) at 2 and 5 kHz started on the predicted cycle: amplitude within 0.5 %,
    peak force within 1.5 % (benchmarks/bench_design.py --lockstep gives the full 1-10 kHz, 0-10 sample table)."""
    model, w, speed = default_job
    cyc, out = _lockstep(model, w, speed, fs, n, 19, 10.0, tmp_path)
    assert out["amplitude_rms_bearing1"] == pytest.approx(cyc.amplitude_rms(0), rel=5e-3)
    assert out["control_force_peak_n"] == pytest.approx(cyc.peak_control_force_n(), rel=1.5e-2)


@pytest.mark.slow
def test_where_the_delayed_series_sees_no_cycle_the_lockstep_run_approaches_the_exact_one(default_job, tmp_path):
    """Oracle: a lock-step run at 2 kHz with 1 sample delay (lag 0.75 ms), +5 rpm, started at 0.0335 c_r. The
    delayed reduction (P = 11) has no stable cycle there, which is not that none exists: the collocated
    delay-differential equation has a stable one at 0.0467 c_r, and the run grows toward it with its growth
    slowing (over 40 s it reaches 0.0454 c_r, 2.6 % below it): not whip. (Before the exact reference this run
    was labelled "growing (whip)" on the series' word.)"""
    model, w, speed = default_job
    cyc, out = _lockstep(model, w, speed, 2000.0, 1, 11, 10.0, tmp_path)
    assert cyc is None
    assert out["reference_source"] == "collocation" and out["reference_stable"]
    assert out["reference_amplitude_rms_bearing1"] == pytest.approx(0.0467, abs=5e-4)
    assert out["outcome_kind"] in ("whirl", "undetermined"), (out["outcome"], out["outcome_reason"])
    first, last = out["amplitude_first_period_rms_bearing1"], out["amplitude_last_period_rms_bearing1"]
    assert first < last < out["reference_amplitude_rms_bearing1"]


# ---- the run's reference includes the delay ----------------------------------------------------------
def test_run_reference_is_the_delayed_reduction_at_the_runs_rate(default_job):
    """Oracle: the delayed reduction built independently (plant.rotor_cmr.critical_pair: its own
    equilibrium solve and eigentriplet) at the order the run's adaptive reference chose; the run's
    reference at 5 kHz is that cycle, says so, reuses the operating point's equilibrium, and the
    continuous reference (reference_delay off) is the plain reduce_rotor one."""
    from cosim.run.plan import run_reference
    from cosim.run.setup import RunConfig
    from plant.operating_point import OperatingPoint

    model, w, speed = default_job
    op = OperatingPoint.at(model, speed_offset_rad_s=5.0 / RPM, omega_w_rad_s=w)
    cfg = RunConfig(law=ControlLaw.uniform(GAMMA, delay_samples=0, sample_rate_hz=5000.0))
    ref = run_reference(op, cfg)
    assert ref.converged and ref.order >= 15 and ref.reduction.equilibrium is op.equilibrium
    assert ref.to_dict()["delay_in_reference"] and "0-sample delay at 5000 Hz" in ref.model_description
    red = critical_pair(model, speed).reduction(GAMMA, ref.order, SampledActuator(5000.0, 0))
    cyc = min((c for c in red.cycles() if c.stable), key=lambda c: c.a)
    assert ref.cycle.amplitude_rms(0) == pytest.approx(cyc.amplitude_rms(0), rel=1e-7)
    assert ref.start_state(ref.cycle.amplitude_rms(0)) == pytest.approx(cyc.state_at(0, model, red), rel=1e-6,
                                                                        abs=1e-12)
    cont = run_reference(op, RunConfig(reference_delay=False, law=ControlLaw.uniform(GAMMA, sample_rate_hz=5000.0)))
    assert not cont.to_dict()["delay_in_reference"] and cont.actuator is None
    plain = [c for c in reduce_rotor(model, speed, order=cont.order, gamma=GAMMA).cycles() if c.stable]
    assert cont.cycle.amplitude_rms(0) == pytest.approx(min(c.amplitude_rms(0) for c in plain), rel=1e-7)
    assert ref.cycle.amplitude_rms(0) > 1.03 * cont.cycle.amplitude_rms(0)  # 0.1 ms of lag: +3.8 %


@pytest.mark.slow
@pytest.mark.parametrize("fs", [1000.0, 5000.0])
def test_default_job_stays_within_1_percent_of_the_runs_own_reference(tmp_path, fs):
    """Oracle: the lock-step co-simulation itself (in-process controller, DBC quantization). The default
    job's controlled run (20 mm, +5 rpm, gamma = -8e13, 10 s, started on the run's reference) at
    --sample-rate fs settles within 1 % of the run's own reference, which includes the ZOH and the
    delay; at 1 kHz the continuous reference is more than 15 % off, so the check can fail."""
    from cosim.run.executor import run_inprocess
    from cosim.run.setup import RunConfig

    sc = resolve_scenario(None, [])
    cfg = RunConfig(name="controlled", log_dir=Path(tmp_path), plots=False, law=ControlLaw.uniform(-8e13,
                    sample_rate_hz=fs))
    out, _ = run_inprocess(sc, cfg, fmu_cache=str(Path(tmp_path) / "fmu"))
    assert out["reference_includes_delay"] and out["reference_converged"]
    assert out["outcome_kind"] == "whirl"
    assert abs(out["amplitude_difference_relative"]) < 0.01, out["amplitude_difference_relative"]
    if fs == 1000.0:
        model = build_model(sc)
        w = instability_speed(model).speed_rad_s
        cont = [c for c in reduce_rotor(model, w + 5.0 / RPM, order=15, gamma=GAMMA).cycles() if c.stable]
        assert out["amplitude_rms_bearing1"] > 1.15 * min(c.amplitude_rms(0) for c in cont)


def test_cmr_takes_the_sampled_actuator(capsys):
    """Oracles: (1) the delayed reduction from plant.rotor_cmr.critical_pair at +5 rpm (order 5);
    (2) cmr's type-change gamma against the closed form -c1(0) / Re(kappa H(Lambda_21)) at omega_w."""
    import json

    from cosim.cli import main

    argv = ["cmr", "--order", "5", "--gamma", "-8e13", "--speed-offsets-rpm", "5", "--sample-rate", "1000", "--json"]
    assert main(argv) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["actuator"]["sample_rate_hz"] == 1000.0 and d["actuator"]["delay_samples"] == 0
    model = build_model(resolve_scenario(None, []))
    w = d["instability_speed_rad_s"]
    act = SampledActuator(1000.0, 0)
    red = critical_pair(model, w + 5.0 / RPM).reduction(GAMMA, 5, act)
    cyc = min((c for c in red.cycles() if c.stable), key=lambda c: c.a)
    [row] = [b for b in d["branch"] if b["stable"]]
    assert row["amplitude_rms_bearing1"] == pytest.approx(cyc.amplitude_rms(0), rel=1e-7)
    cp = critical_pair(model, w)
    c1_0 = cp.reduction(0.0, 3).param.resonant[0].real
    slope = (cp.control_cubic_coefficient() * act.transfer(2 * cp.lam + np.conj(cp.lam))).real
    assert d["control"]["gamma_type_change"] == pytest.approx(-c1_0 / slope, rel=1e-6)
    assert main(["cmr", "--delay-samples", "2"]) == 2
    assert "needs --sample-rate" in capsys.readouterr().err
