"""The actuator design chart (plant.design, `rotor-cosim design`)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from controller.law import ControlLaw
from cosim.cli import main
from plant.design import GammaPolynomial, analyze_key, hopf_curve
from plant.fold import locate_fold
from plant.gamma_design import gamma_for_type_change
from plant.linear import instability_speed
from plant.model import build_model
from plant.rotor_cmr import RPM, reduce_rotor
from plant.sampled_control import SampledActuator
from plant.scenario import resolve_scenario

BASE = resolve_scenario(None, [])


@pytest.mark.parametrize("argv, words", [
    (["--vary", "foo.bar=1:2:1"], "unknown scenario key"),
    (["--vary", "name=1:2:1"], "not a continuous numeric"),
    (["--vary", "mesh.elements=8:16:1"], "not a continuous numeric"),
    (["--vary", "control.gamma=-1:0:0.5"], "other axis"),
    (["--vary", "bearing.length=0.02:0.0175:0.00025"], "empty range"),
    (["--vary", "bearing.length=0.0175:0.02:0"], "empty range"),
    (["--vary", "bearing.length=a:b:c"], "expected START:STOP:STEP"),
    (["--vary", "bearing.length"], "expected KEY=START:STOP:STEP"),
    (["--vary", "bearing.length=0:0.02:0.01"], "allowed range"),
    (["--vary", "bearing.length=0.0175:0.02:0.001", "--gamma-range=1e13:-1e13"], "empty range"),
    (["--vary", "bearing.length=0.0175:0.02:0.001", "--delay-samples", "2"], "needs --sample-rate"),
    (["--vary", "bearing.length=0.0175:0.02:0.001", "--speed-offset-rpm", "-5"], "speed-offset-rpm"),
])
def test_bad_input_is_one_line_and_exit_2(capsys, argv, words):
    assert main(["design", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err and "Traceback" not in err


def test_gamma_polynomial_reconstruction_is_exact():
    """Oracle: a direct reduction (plant.rotor_cmr.reduce_rotor) at a gamma off the Chebyshev nodes. The
    order-5 parameterization is a polynomial of degree 2 in gamma, so 3 nodes reproduce it to rounding:
    resonant coefficients, amplitude and peak force at +5 rpm (18.75 mm, controlled whirl)."""
    [pt] = hopf_curve(BASE, "bearing.length", np.array([0.01875]))
    k = analyze_key(pt, -1e14, 1e13, offset_rpm=5.0, order=5, actuator=None)
    g = -3.3e13
    direct = reduce_rotor(pt.model, pt.omega_w_rad_s + 5.0 / RPM, order=5, gamma=g)
    interp = k.offset_resonant(g)[0]
    assert np.allclose(interp, direct.param.resonant, rtol=1e-8)
    ev = k.evaluate(np.array([g]))
    cyc = min((c for c in direct.cycles() if c.stable), key=lambda c: c.a)
    assert ev["amplitude_rms_bearing1"][0] == pytest.approx(cyc.amplitude_rms(0), rel=1e-7)
    assert ev["peak_control_force_n"][0] == pytest.approx(cyc.peak_control_force_n(), rel=1e-3)  # 128 vs 256 phases
    # c1 at omega_w: affine, from the closed-form slope kappa, against two direct reductions
    c1 = [reduce_rotor(pt.model, pt.omega_w_rad_s, order=3, gamma=x).normal_form()["c1"] for x in (0.0, g)]
    assert k.c1(np.array([0.0, g])) == pytest.approx(c1, rel=1e-8)
    assert GammaPolynomial(np.array([-1.0, 0.5, 2.0]), np.array([1.0, 0.25, 4.0]))(np.array([1.5]))[0] == \
        pytest.approx(2.25)


def test_fold_agrees_with_the_reduction_at_the_folds_own_speed():
    """Oracle: plant.fold.locate_fold (re-reduces at the fold's own speed, 4 iterations) for 18.75 mm,
    gamma = 0 (whirl turning into whip at +0.36 rpm); the chart's two-speed model gives it to 2 %."""
    [pt] = hopf_curve(BASE, "bearing.length", np.array([0.01875]))
    k = analyze_key(pt, -1e13, 1e13, offset_rpm=1.0, order=7, actuator=None)
    fold = k.evaluate(np.array([0.0]))["fold_speed_offset_rpm"][0]
    onset = reduce_rotor(pt.model, pt.omega_w_rad_s, order=7, gamma=0.0)
    ref = locate_fold(pt.model, pt.omega_w_rad_s, onset, order=7, gamma=0.0)["speed_offset_rpm"]
    assert fold == pytest.approx(ref, rel=0.02)


def test_design_command_done_when(capsys):
    """The chart between 18.75 and 20 mm. Oracles: (1) the Hopf curve against a fresh scan with Brent's
    method (plant.linear.instability_speed); (2) at 20 mm the type-change gamma against cmr's
    gamma_for_type_change (two reductions); (3) the Bautin point is a root of c1(gamma = 0) to 1e-8
    relative: independent scans and order-3 reductions at (1 -+ 1e-8) x root give opposite signs."""
    argv = ["design", "--vary", "bearing.length=0.01875:0.02:0.00125", "--gamma-range=-2e13:1e13",
            "--gamma-points", "4", "--order", "5", "--json"]
    assert main(argv) == 0
    d = json.loads(capsys.readouterr().out)
    assert [r["bearing.length"] for r in d["hopf_curve"]] == pytest.approx([0.01875, 0.02])
    model20 = build_model(BASE)
    inst = instability_speed(model20)
    assert d["hopf_curve"][1]["omega_w_rad_s"] == pytest.approx(inst.speed_rad_s, rel=1e-9)
    tc = {round(r["bearing.length"], 6): r["gamma"] for r in d["type_change_points"]}
    assert tc[0.02] == pytest.approx(gamma_for_type_change(model20, inst.speed_rad_s), rel=1e-7)
    assert d["hopf_curve"][0]["c1_gamma0"] < 0 < d["hopf_curve"][1]["c1_gamma0"]
    b = d["bautin"]
    assert 0.01875 < b["bearing.length"] < 0.02 and b["d1"] > 0
    signs = []
    for f in (1 - 1e-8, 1 + 1e-8):
        m = build_model(BASE.replace(**{"bearing.length": b["bearing.length"] * f}))
        w = instability_speed(m).speed_rad_s
        signs.append(np.sign(reduce_rotor(m, w, order=3, gamma=0.0).normal_form()["c1"]))
    assert signs == [-1.0, 1.0]
    assert len(d["grid"]) == 8
    row = d["grid"][0]
    for name in ("bearing.length", "gamma", "classification", "fold_speed_offset_rpm", "amplitude_rms_bearing1",
                 "peak_control_force_n", "within_series_radius"):
        assert name in row


def test_design_on_a_general_format_rotor(capsys):
    """The overhung example (general format, two bearings on their own foundations), varying bearing 1's
    length (a list item's key). Oracles as for the paper rotor: (1) the Hopf curve against a fresh scan with
    Brent's method (plant.linear.instability_speed) of the scenario with that length set by --set; (2) the
    type-change gamma against cmr's gamma_for_type_change (two reductions at that speed)."""
    from pathlib import Path

    example = Path(__file__).resolve().parent.parent / "examples" / "overhung_rotor.toml"
    argv = ["design", "--scenario", str(example), "--vary", "bearings.1.length=0.015:0.0175:0.0025",
            "--gamma-range=-2e14:1e13", "--gamma-points", "4", "--order", "5", "--json"]
    assert main(argv) == 0
    d = json.loads(capsys.readouterr().out)
    assert [r["bearings.1.length"] for r in d["hopf_curve"]] == pytest.approx([0.015, 0.0175])
    for r in d["hopf_curve"]:
        sc = resolve_scenario(example, [f"bearings.1.length={r['bearings.1.length']!r}"])
        model = build_model(sc)
        inst = instability_speed(model)
        assert r["omega_w_rad_s"] == pytest.approx(inst.speed_rad_s, rel=1e-9)
        assert r["c1_gamma0"] > 0  # whip without the actuator, at both lengths
        tc = {round(x["bearings.1.length"], 6): x["gamma"] for x in d["type_change_points"]}
        assert tc[round(r["bearings.1.length"], 6)] == pytest.approx(
            gamma_for_type_change(model, inst.speed_rad_s), rel=1e-7)
    assert main(["design", "--scenario", str(example), "--vary", "bearing.length=0.015:0.0175:0.0025"]) == 2
    err = capsys.readouterr().err
    assert "unknown scenario key" in err and "bearings.1.length" in err


@pytest.mark.slow
def test_fold_offsets_against_continuation():
    """Oracle: numerical continuation of the cycles (plant.rotor_continuation), fold of cycles at 17.5 mm,
    gamma = 0 (+5.770 rpm, README). The chart at P = 11 with the amplitudes taken at +5 rpm gives it to 5 %."""
    from plant.rotor_continuation import continue_rotor_cycles

    [pt] = hopf_curve(BASE, "bearing.length", np.array([0.0175]))
    k = analyze_key(pt, -1e13, 1e13, offset_rpm=5.0, order=11, actuator=None)
    fold = k.evaluate(np.array([0.0]))["fold_speed_offset_rpm"][0]
    br = continue_rotor_cycles(pt.model, gamma=0.0, omega_w=pt.omega_w_rad_s, max_steps=80, ntst=60)
    folds = [s["speed_offset_rpm"] for s in br.special_points if s["type"] == "fold"]
    assert folds, br.status
    assert fold == pytest.approx(folds[0], rel=0.05)


@pytest.mark.slow
def test_map_point_against_lockstep_run(tmp_path):
    """Oracle: a 10 s lock-step co-simulation at 5 kHz (lag 0.1 ms, the bus's highest rate) of the chart's
    point 18.75 mm, gamma = -5e13, +5 rpm, with the chart computed for that sampled actuator, started on the
    predicted cycle: the run is whirl, amplitude within 1 %, peak force within 2 % (and the continuous
    chart's amplitude is more than 3 % off, so the sampled chart is what agrees)."""
    from pathlib import Path

    from cosim.run.executor import run_inprocess
    from cosim.run.setup import RunConfig

    [pt] = hopf_curve(BASE, "bearing.length", np.array([0.01875]))
    g = -5e13
    act = SampledActuator(5000.0, 0)
    k = analyze_key(pt, -1e14, 1e13, offset_rpm=5.0, order=11, actuator=act)
    ev = k.evaluate(np.array([g]))
    red = reduce_rotor(pt.model, pt.omega_w_rad_s + 5.0 / RPM, order=11, gamma=g, actuator=act)
    # the delayed series' root-test radius puts this cycle at a/rho = 1.005, so it comes flagged
    cyc = min((c for c in red.cycles(include_invalid=True) if c.stable), key=lambda c: c.a)
    cfg = RunConfig(name="design-point", duration_s=10.0, log_dir=Path(tmp_path), plots=False,
                    start_state=tuple(cyc.state_at(0, pt.model, red)), law=ControlLaw.uniform(g,
                    sample_rate_hz=5000.0))
    out, _ = run_inprocess(pt.model.scenario, cfg, fmu_cache=str(Path(tmp_path) / "fmu"),
                           omega_w_rad_s=pt.omega_w_rad_s)
    assert out["outcome_kind"] == "whirl"
    assert out["amplitude_rms_bearing1"] == pytest.approx(ev["amplitude_rms_bearing1"][0], rel=0.01)
    assert out["control_force_peak_n"] == pytest.approx(ev["peak_control_force_n"][0], rel=0.02)
    cont = analyze_key(pt, -1e14, 1e13, offset_rpm=5.0, order=11, actuator=None).evaluate(np.array([g]))
    assert out["amplitude_rms_bearing1"] > 1.03 * cont["amplitude_rms_bearing1"][0]


def test_vectorized_grid_matches_the_scalar_rules():
    """Oracle: plant.cmr.amplitude_roots and plant.cmr.series_radius applied gamma by gamma, and the fold
    as the first root of numpy.polynomial's (n_0' den - n_0 den') in (0, min(1, first pole)), for 40 gammas
    across whirl, whip and the type change (18.75 mm, P = 9)."""
    from plant.cmr import amplitude_roots, series_radius

    [pt] = hopf_curve(BASE, "bearing.length", np.array([0.01875]))
    k = analyze_key(pt, -1e14, 1e13, offset_rpm=2.0, order=9, actuator=None)
    gammas = np.linspace(-1e14, 1e13, 40)
    ev = k.evaluate(gammas)
    coef = np.concatenate([np.full((40, 1), k.offset.lam.real), k.offset_resonant(gammas).real], axis=1)
    P = np.polynomial.Polynomial
    n_found = 0
    for i in range(len(gammas)):
        stable = [s for s, st in amplitude_roots(coef[i]) if st]
        assert np.isfinite(ev["amplitude_rms_bearing1"][i]) == bool(stable)
        if stable:
            n_found += 1
            r = series_radius(coef[i])
            assert ev["within_series_radius"][i] == (None if r is None else bool(min(stable) < r))
        c1, d1 = ev["c1"][i], ev["d1"][i]
        n0 = P(np.concatenate([[0.0, c1, d1], coef[i, 3:]]))
        den = P([coef[i, 0], coef[i, 1] - c1, coef[i, 2] - d1])
        crit = n0.deriv() * den - n0 * den.deriv()
        pole = min([r.real for r in den.roots() if abs(r.imag) < 1e-12 * max(1, abs(r)) and r.real > 0],
                   default=np.inf)
        cands = sorted(r.real for r in crit.roots() if abs(r.imag) <= 1e-9 * max(1, abs(r))
                       and 1e-10 < r.real < min(1.0, pole))
        fold = -n0(cands[0]) / den(cands[0]) * 2.0 if cands else np.nan
        assert ev["fold_speed_offset_rpm"][i] == pytest.approx(fold, rel=1e-8, nan_ok=True)
    assert 5 < n_found < 40 and np.isfinite(ev["fold_speed_offset_rpm"]).any()  # whirl, whip and folds
