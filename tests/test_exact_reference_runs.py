"""Issue 28's done-when: co-simulation runs against the exact reference where the series is out of its depth.

Oracles: the lock-step co-simulation itself (the FMU plant, the controller's true zero-order hold and N-sample
delay, the DBC's quantization) against the reference computed by collocation of the delay-differential
equation that models that hold and delay as a delay of (N + 1/2) samples (plant.exact_cycle). At 5 kHz the
controlled cycle of gamma = -2e13 N/m^3 at +3 rpm lies 0.7 rpm below its fold (+3.73 rpm), outside the series'
radius; at 1 kHz the longer lag moves the fold to +2.3 rpm and no stable cycle is left at +3 rpm.
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from cosim.run.executor import run_inprocess
from cosim.run.setup import LawRequest, RunConfig, law_for_scenario
from cosim.sweep import load_sweep, run_sweep
from plant.scenario import load_scenario

POINT = """
[sweep]
method = "grid"
duration = 3.0
controller = "inprocess"
target_amplitude = 0.05
[axes]
gamma = [-2e13]
force_limit = [1.0]
sample_rate = [5000]
delay_samples = [0]
speed_offset_rpm = [3.0]
"""


def test_the_sweep_small_point_is_whirl_on_its_exact_reference(tmp_path):
    """examples/sweep_small.toml's gamma = -2e13 N/m^3, F_max = 1 N, no delay at +3 rpm: the series' cycle is outside
    its radius, so the reference is the collocated cycle of the delayed model; the run starts on it and stays
    within 1 % (its first and last whole periods too), and the sweep's table and recommendation call it whirl."""
    f = tmp_path / "point.toml"
    f.write_text(POINT)
    res = run_sweep(load_sweep(f), tmp_path / "sweep", workers=1)
    (row,) = res.rows
    assert row["outcome"] == "whirl" and row["reference_source"] == "collocation", row
    ref = row["cmr_amplitude_rms_bearing1"]
    for key in ("amplitude_rms_bearing1", "amplitude_first_period_rms_bearing1",
                "amplitude_last_period_rms_bearing1"):
        assert row[key] == pytest.approx(ref, rel=0.01), key
    assert row["settles_at_rms_bearing1"] == ref
    whirl = res.recommendation["without_delay"]["whirl"]
    assert whirl == [{"force_limit_n": 1.0, "gammas": [-2e13]}]
    assert res.recommendation["without_delay"]["undetermined"] == []


def test_at_1_khz_the_delayed_reference_finds_no_stable_cycle_and_the_lock_step_run_grows(tmp_path):
    """The same law sampled at 1 kHz (a lag of 0.5 ms): the collocation, following the delayed branch born at the
    Hopf point to the wall, finds no stable cycle at +3 rpm; the lock-step run at 1 kHz grows, from its first to
    its last whole period: whip, on that evidence."""
    sc = load_scenario()
    law = law_for_scenario(sc, LawRequest.of(gamma=-2e13, force_limit_n=1.0, delay_samples=0, sample_rate_hz=1000.0))
    cfg = replace(RunConfig(), name="khz", duration_s=3.0, law=law, speed_offset_rpm=3.0, log_dir=tmp_path,
                  plots=False)
    s, _ = run_inprocess(sc, cfg)
    assert s["reference_source"] == "collocation" and s["reference_complete"], s["reference_statement"]
    assert not any(c["stable"] for c in s["reference_cycles"])
    assert s["amplitude_last_period_rms_bearing1"] > 1.03 * s["amplitude_first_period_rms_bearing1"]
    assert s["outcome_kind"] == "whip", (s["outcome"], s["outcome_reason"])
    assert "no stable cycle" in s["outcome_reason"]
