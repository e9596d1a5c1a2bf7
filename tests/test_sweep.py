"""Actuator sizing sweeps: points, cache/resume, in-process vs process agreement, Dask."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from controller.law import ControlLaw
from cosim.log.reader import read_messages
from cosim.run.executor import run_cosim, run_inprocess
from cosim.run.setup import RunConfig
from cosim.sweep import SweepError, SweepSpec, load_sweep, recommend, run_sweep
from plant.scenario import apply_overrides, load_scenario

SMALL = """
[sweep]
method = "grid"
duration = 1.0
target_amplitude = 0.05
[axes]
gamma = [-8e13, -2e14]
force_limit = [1.0]
sample_rate = [5000]
delay_samples = [0]
speed_offset_rpm = [3.0]
"""


def test_grid_and_lhs_points():
    """Oracle: combinatorics (grid = product) and Latin-hypercube stratification (one point per stratum)."""
    grid = SweepSpec(axes={"gamma": [1.0, 2.0, 3.0], "delay_samples": [0, 2]})
    assert len(grid.points()) == 6 and {p["delay_samples"] for p in grid.points()} == {0, 2}
    lhs = SweepSpec(axes={"gamma": [-1e14, -1e13], "speed_offset_rpm": [1.0, 5.0]}, method="lhs", samples=10, seed=3)
    pts = lhs.points()
    strata = sorted(int((p["gamma"] + 1e14) / 9e13 * 10) for p in pts)
    assert strata == list(range(10))
    assert pts == lhs.points()  # seeded: reproducible


def test_bad_sweep_files(tmp_path):
    """Oracle: the validation contract: bad axes are named."""
    f = tmp_path / "s.toml"
    f.write_text("[axes]\nbearing.lenght = [0.02]\n")
    with pytest.raises(SweepError, match="unknown key"):
        load_sweep(f)
    f.write_text('[sweep]\nmethod = "lhs"\n[axes]\ngamma = [1, 2, 3]\n')
    with pytest.raises(SweepError, match="low, high"):
        load_sweep(f)


def test_small_grid_runs_and_resumes_from_cache(tmp_path):
    """Oracle: the CMR prediction for the same point, and the cache contract (a rerun computes nothing)."""
    f = tmp_path / "s.toml"
    f.write_text(SMALL)
    spec = load_sweep(f)
    res = run_sweep(spec, tmp_path / "out", workers=2)
    assert len(res.rows) == 2 and res.cached == 0
    for r in res.rows:
        assert r["outcome"] == "whirl"
        assert r["amplitude_rms_bearing1"] == pytest.approx(r["cmr_amplitude_rms_bearing1"], rel=0.05)
    assert res.rows[1]["amplitude_rms_bearing1"] < res.rows[0]["amplitude_rms_bearing1"]  # stronger gamma: smaller
    assert res.table_csv.read_text().count("\n") == 3
    from cosim.cli.sweep import draw

    draw(res, spec.target_amplitude)
    assert res.plots and all(Path(p).exists() for p in res.plots)
    again = run_sweep(spec, tmp_path / "out", workers=2)
    assert again.cached == 2 and again.rows == res.rows


def test_inprocess_controller_agrees_bit_for_bit_with_the_process(tmp_path):
    """Oracle: the separate controller process over the bus. Same code, same quantization: identical runs."""
    sc = apply_overrides(load_scenario(), ["bearing.length=0.0175"])
    cfg = RunConfig(name="cmp", speed_offset_rpm=2.0, duration_s=0.3, log_dir=tmp_path, plots=False,
                    law=ControlLaw.uniform(-8e13, delay_samples=3, sample_rate_hz=2000.0),
                    exact_reference=False)  # the runs are compared with each other, not with a reference
    _, rec = run_inprocess(sc, cfg, keep_samples=True)
    b = run_cosim(sc, cfg)
    plant = [m.data for m in read_messages(b["log_path"], ["/plant"])]
    r_y = np.array([p["journal_displacement"][0] - p["foundation_displacement"][0] for p in plant])
    f1 = np.array([p["command_force"][0] for p in plant])
    np.testing.assert_array_equal(r_y, rec.relative1[0])
    np.testing.assert_array_equal(f1, rec.force[0])
    assert np.max(np.abs(f1)) > 0


def test_recommendation_logic():
    """Oracle: a hand-made table: the smallest force limit whose gammas keep every speed in whirl below target."""
    rows = []
    for f, g, s, amp, out in [(0.01, -1e14, 2, 0.08, "whirl"), (0.01, -1e14, 5, 0.09, "whip"),
                              (0.05, -1e14, 2, 0.03, "whirl"), (0.05, -1e14, 5, 0.04, "whirl"),
                              (0.05, -5e13, 2, 0.045, "whirl"), (0.05, -5e13, 5, 0.06, "whirl")]:
        rows.append({"force_limit": f, "gamma": g, "speed_offset_rpm": s, "delay_samples": 0,
                     "amplitude_rms_bearing1": amp, "outcome": out, "control_force_peak_n": f / 2})
    rec = recommend(rows, 0.05)
    assert rec["without_delay"]["force_limit_n"] == 0.05
    assert rec["without_delay"]["gamma_range"] == [-1e14, -1e14]
    assert rec["with_delay"] is None


def test_dask_scheduler_runs_the_same_points(tmp_path):
    """Oracle: the local-pool result. A Dask LocalCluster (loopback TCP) gives the same table."""
    distributed = pytest.importorskip("distributed")
    f = tmp_path / "s.toml"
    f.write_text(SMALL.replace("[-8e13, -2e14]", "[-8e13]"))
    spec = load_sweep(f)
    local = run_sweep(spec, tmp_path / "local", workers=1)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        remote = run_sweep(spec, tmp_path / "dask", scheduler=cluster.scheduler_address)
    keys = ("amplitude_rms_bearing1", "frequency_hz", "control_force_peak_n", "outcome")
    assert [{k: r[k] for k in keys} for r in remote.rows] == [{k: r[k] for k in keys} for r in local.rows]


def test_replace_keeps_config_valid():
    """Oracle: the validation contract -- a config or law that exists is valid; replace() checks again."""
    from controller.law import LawError, SlotLaw

    with pytest.raises(LawError, match="delay_samples"):
        replace(RunConfig().law, slots=(SlotLaw(-1.0, 1.0, 1001), SlotLaw(-1.0)))
    with pytest.raises(ValueError, match="duration_s"):
        replace(RunConfig(), duration_s=-1.0)


def test_a_known_instability_speed_gives_the_same_run(tmp_path):
    """Oracle: the run that computes omega_w itself. A sweep passes the scan's result to each point."""
    from plant.linear import instability_speed
    from plant.model import build_model

    sc = apply_overrides(load_scenario(), ["bearing.length=0.0175"])
    cfg = RunConfig(name="w", speed_offset_rpm=2.0, duration_s=0.2, log_dir=tmp_path, plots=False,
                    law=ControlLaw.uniform(-8e13, sample_rate_hz=2000.0))
    omega_w = instability_speed(build_model(sc)).speed_rad_s
    a, rec_a = run_inprocess(sc, cfg, keep_samples=True)
    b, rec_b = run_inprocess(sc, cfg, omega_w_rad_s=omega_w, keep_samples=True)
    np.testing.assert_array_equal(rec_a.relative1, rec_b.relative1)
    assert a["speed_rad_s"] == b["speed_rad_s"] and a["speed_offset_rpm"] == b["speed_offset_rpm"]
    assert b["timing"]["setup_s"] < a["timing"]["setup_s"]  # the scan is most of the setup


def test_a_sweep_honours_each_actuators_own_law_point_for_point(tmp_path):
    """Oracle: the same points run one by one with the law written out by hand from the scenario's own
    [[actuators]] (slot 1: gamma -8e13, F_max 0.5 mN, no delay; slot 2: gamma -3e13, 1 N, 0.4 ms = 2 samples
    at 5 kHz): the sweep's rows equal those runs; a sweep that used one law for both slots would not."""
    from controller.law import SlotLaw
    from plant.scenario import resolve_scenario

    example = Path(__file__).resolve().parent.parent / "examples" / "two_disk_three_bearings.toml"
    own = ["actuators.1.gamma=-8e13", "actuators.1.force_limit=0.0005", "actuators.2.gamma=-3e13",
           "actuators.2.delay=0.0004"]
    spec = SweepSpec(axes={"speed_offset_rpm": [2.0, 3.0]}, duration_s=0.2, scenario=str(example),
                     overrides=tuple(own))
    res = run_sweep(spec, tmp_path / "out", workers=1)
    sc = resolve_scenario(example, own)
    law = ControlLaw((SlotLaw(-8e13, 0.0005, 0), SlotLaw(-3e13, 1.0, 2)), 5000.0)
    keys = ("amplitude_rms_bearing1", "frequency_hz", "control_force_peak_n", "control_force_rms_n",
            "saturation_duty", "outcome")
    cache = str(tmp_path / "out" / ".fmu-cache")
    for row, offset in zip(res.rows, (2.0, 3.0), strict=True):
        cfg = RunConfig(name="one", speed_offset_rpm=offset, duration_s=0.2, law=law, log_dir=tmp_path, plots=False)
        s, _ = run_inprocess(sc, cfg, fmu_cache=cache)
        assert {k: row[k] for k in keys} == {k: (s["outcome_kind"] if k == "outcome" else s[k]) for k in keys}
        assert row["saturation_duty"] > 0  # slot 1's 0.5 mN limit is reached: the per-slot limit is in effect
    uniform = RunConfig(name="u", speed_offset_rpm=2.0, duration_s=0.2, log_dir=tmp_path, plots=False,
                        law=ControlLaw.uniform(-8e13, 1.0, 0, 5000.0))
    s, _ = run_inprocess(sc, uniform, fmu_cache=cache)
    assert s["control_force_peak_n"] != res.rows[0]["control_force_peak_n"]
