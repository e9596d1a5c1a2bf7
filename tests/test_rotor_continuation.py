"""Rotor limit cycles: numerical continuation vs the CMR, and direct time integration vs continuation."""

import sys
from pathlib import Path

import numpy as np
import pytest

from plant.linear import instability_speed
from plant.rotor_cmr import RPM, reduce_rotor
from plant.rotor_continuation import continue_rotor_cycles
from plant.transient import measure_cycle, simulate_transient

CLI = Path(sys.executable).with_name("rotor-cosim")  # the entry point (not python -m, which imports cli twice)


@pytest.fixture(scope="module")
def whip(model_for):
    m = model_for("bearing.length=0.02")
    w = instability_speed(m).speed_rad_s
    return m, w, continue_rotor_cycles(m, omega_w=w, max_steps=14, p_range_rpm=(-12.0, 0.0))


def test_cmr_agreement_tightens_as_speed_approaches_onset(whip):
    """Oracle: numerical continuation (collocation, MATCONT-style). The CMR error falls as dOmega -> 0."""
    m, w, br = whip
    assert all(not p["stable"] for p in br.points)  # 20 mm: unstable cycles below omega_w (whip)
    errs = []
    for p in (br.points[0], br.points[len(br.points) // 2], br.points[-1]):
        red = reduce_rotor(m, w + p["speed_offset_rpm"] / RPM, order=11)
        cmr = min(c.amplitude_rms(0) for c in red.cycles())
        errs.append((abs(p["speed_offset_rpm"]), abs(cmr / p["amplitude_rms_bearing1"] - 1)))
    assert errs[0][1] < 2e-3
    assert errs[0][1] < errs[1][1] < errs[2][1]
    assert errs[0][0] < errs[1][0] < errs[2][0]


def test_the_20mm_seed_converges_on_its_own_mesh(whip):
    """Oracle: Newton's quadratic convergence: the CMR seed at -1 rpm is corrected on NTST 80 itself. It
    used to need the retry at NTST 160: at the rounding floor the damped Newton backtracked on residual
    noise, skipped the convergence test and then declared divergence."""
    _, _, br = whip
    assert br.ntst == 80 and br.seed_offset_rpm == -1.0
    assert br.attempts == []


def test_trivial_floquet_multiplier_and_period(whip):
    """Oracle: autonomous-system theory (a multiplier equal to 1) and the CMR frequency near onset."""
    m, w, br = whip
    mults = br.raw.points[0].multipliers
    assert np.min(np.abs(mults - 1.0)) < 1e-5
    red = reduce_rotor(m, w + br.points[0]["speed_offset_rpm"] / RPM, order=11)
    assert br.points[0]["frequency_hz"] == pytest.approx(red.cycles()[0].frequency_hz, rel=1e-5)


def test_transient_stays_on_the_continued_stable_cycle(model_for):
    """Oracle: direct integration (Radau) started on a continued stable cycle (17.5 mm) keeps its amplitude."""
    m = model_for("bearing.length=0.0175")
    w = instability_speed(m).speed_rad_s
    br = continue_rotor_cycles(m, omega_w=w, max_steps=4)
    pt, raw = br.points[-1], br.raw.points[-1]
    from plant.rotor_continuation import scaled_rotor

    sr = scaled_rotor(m, w, 0.0)
    w0 = sr.unscale(raw.orbit.sample(8)[1])[:, 0]
    speed = w + pt["speed_offset_rpm"] / RPM
    tr = simulate_transient(m, speed, w0, 2.0)
    from plant.equilibrium import solve_equilibrium

    r_e = np.array(solve_equilibrium(m, speed).bearings[0].journal_displacement_m)
    meas = measure_cycle(tr.t, tr.relative_bearing(m, 0), r_e, m.bearing.clearance)
    assert pt["stable"]
    assert meas.amplitude_rms_bearing1 == pytest.approx(pt["amplitude_rms_bearing1"], rel=2e-3)
    assert meas.frequency_hz == pytest.approx(pt["frequency_hz"], rel=1e-4)


def test_equilibrium_continuation_finds_the_hopf_point(default_model):
    """Oracle: plant.linear.instability_speed (scan + Brent on Re lambda). Continuation locates the same Hopf."""
    from plant.rotor_continuation import continue_rotor_equilibria

    r = instability_speed(default_model)
    d = continue_rotor_equilibria(default_model, omega_w=r.speed_rad_s)
    assert len(d["hopf_points"]) == 1
    h = d["hopf_points"][0]
    assert h["speed_rad_s"] == pytest.approx(r.speed_rad_s, rel=1e-6)
    assert h["whirl_frequency_hz"] == pytest.approx(r.whirl_frequency_hz, rel=1e-6)
    assert d["stable"][0] and not d["stable"][-1]  # stable below omega_w, unstable above


def test_equilibrium_continuation_from_far_below_finds_the_hopf_point(model_for):
    """Oracle: plant.linear.instability_speed. The reported failure: from -300 rpm at 17.5 mm, Newton's
    tolerance was below rounding (now floored by it) and the Hopf crossing was missed."""
    from plant.rotor_continuation import continue_rotor_equilibria

    m = model_for("bearing.length=0.0175")
    r = instability_speed(m)
    d = continue_rotor_equilibria(m, omega_w=r.speed_rad_s, range_rpm=(-300.0, 300.0))
    assert d["status"] == "upper_bound" and d["status_message"].startswith("stopped at the upper speed bound")
    assert len(d["hopf_points"]) == 1
    assert d["hopf_points"][0]["speed_rad_s"] == pytest.approx(r.speed_rad_s, rel=1e-8)


def test_cli_continue_failure_is_one_line():
    """Oracle: the bad-input contract: no seed inside --range-rpm is one line on stderr, exit 2."""
    import subprocess

    p = subprocess.run([str(CLI), "continue", "--set", "bearing.length=0.0175", "--range-rpm=5:10"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and "seed" in p.stderr


CASES = [(length, gamma) for length in (0.0175, 0.01875, 0.02) for gamma in (0.0, -8e12, -8e13)]
FOLDS = {(0.0175, 0.0): 5.770, (0.01875, 0.0): 0.362}  # rpm (the CMR at P = 25 agrees to 1e-3)


@pytest.mark.slow
@pytest.mark.parametrize(("length", "gamma"), CASES)
def test_cli_continue_every_case_of_the_paper(length, gamma):
    """Oracle: the paper's cases from the command line with no options (exit 0, a Hopf point on the
    equilibrium branch), and the fold of cycles of the CMR at P = 25 where there is one."""
    import json
    import subprocess
    import time

    t0 = time.perf_counter()
    p = subprocess.run([str(CLI), "continue", "--set", f"bearing.length={length}", "--gamma", str(gamma),
                        "--json"], capture_output=True, text=True, timeout=3000)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    folds = [f"{sp['speed_offset_rpm']:+.4f}" for sp in d["special_points"] if sp["type"] == "fold"]
    print(f"\ncontinue L_b={length} gamma={gamma:g}: {time.perf_counter() - t0:.0f} s wall, {len(d['branch'])} cycles "
          f"({d['status']}), NTST {d['ntst']}, seed {d['seed_offset_rpm']:+g} rpm, folds {folds or 'none'}, "
          f"special {[sp['type'] for sp in d['special_points']]}")
    assert [sp["type"] for sp in d["special_points"]].count("hopf") == 1
    assert len(d["branch"]) > 10
    if (length, gamma) in FOLDS:
        folds = [sp for sp in d["special_points"] if sp["type"] == "fold"]
        assert folds and folds[0]["speed_offset_rpm"] == pytest.approx(FOLDS[length, gamma], abs=2e-3)


@pytest.mark.slow
def test_eliminating_the_positions_keeps_the_17_5mm_fold():
    """Oracle: the general collocation solver (full 320 x 320 interval LUs) on the same branch: the fold of
    cycles agrees to 1e-6 rpm, the amplitudes to the corrector's tolerance (1.4e-7 c_r measured next to the
    fold: the two solvers' Newton iterations stop at slightly different iterates)."""
    from plant.model import build_model
    from plant.scenario import resolve_scenario

    m = build_model(resolve_scenario(None, ["bearing.length=0.0175"]))
    w = instability_speed(m).speed_rad_s
    out = {elim: continue_rotor_cycles(m, omega_w=w, max_steps=16, ntst=60, p_range_rpm=(-20.0, 20.0),
                                       eliminate_positions=elim) for elim in (False, True)}
    folds = {k: [sp["speed_offset_rpm"] for sp in v.special_points if sp["type"] == "fold"] for k, v in out.items()}
    assert len(folds[False]) == len(folds[True]) == 1
    assert folds[True][0] == pytest.approx(folds[False][0], abs=1e-6)
    assert folds[True][0] == pytest.approx(5.770, abs=2e-3)
    a = [p["amplitude_rms_bearing1"] for p in out[False].points]
    b = [p["amplitude_rms_bearing1"] for p in out[True].points]
    assert len(a) == len(b)
    np.testing.assert_allclose(b, a, atol=1e-6)
    np.testing.assert_allclose([p["speed_offset_rpm"] for p in out[True].points],
                               [p["speed_offset_rpm"] for p in out[False].points], atol=1e-5)
