"""Limit cycles of general rotors: mirror symmetry, the CMR against direct integration with three
bearings, and every example through the commands."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from plant.linear import instability_speed
from plant.model import build_model
from plant.rotor_cmr import RPM, reduce_rotor
from plant.scenario import scenario_from_dict

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
STEEL = {"youngs_modulus": 210e9, "poisson_ratio": 0.3, "density": 7800.0}


def symmetric_rotor(bearing_length: float = 0.015, elements: int = 2, gamma: float = 0.0) -> dict:
    """Two equal disks on a two-span shaft over three bearings, mirror-symmetric about x = 0.4 m."""
    brg = {"length": bearing_length, "radial_clearance": 9e-5, "viscosity": 0.028, "journal_diameter": 0.031,
           "sleeve_length": 0.02, "foundation": {"mass": 0.25, "stiffness": 1e5, "damping": 15.0}}
    return {
        "name": "symmetric-3", "materials": {"steel": STEEL},
        "sections": [{"length": 0.4, "outer_diameter": 0.012, "material": "steel", "elements": elements}] * 2,
        "disks": [{"position": x, "outer_diameter": 0.12, "thickness": 0.02, "material": "steel"} for x in (0.2, 0.6)],
        "bearings": [dict(brg, position=x) for x in (0.0, 0.4, 0.8)],
        "actuators": [{"bearing": 1, "gamma": gamma}, {"bearing": 3, "gamma": gamma}],
    }


def test_mirror_symmetric_rotor_has_the_same_orbit_at_both_ends():
    """Oracle: the mirror symmetry x -> L - x (spin and the y, z axes unchanged): the CMR cycle's
    relative orbits at bearings 1 and 3 coincide up to the mode's parity, and so do the equilibria."""
    m = build_model(scenario_from_dict(symmetric_rotor()))
    w = instability_speed(m, n_scan=24).speed_rad_s
    red = reduce_rotor(m, w, order=3)
    side = 1.0 if red.classification() == "supercritical" else -1.0
    red = reduce_rotor(m, w + side * 1.0 / RPM, order=3, x0=red.equilibrium.x)
    (cyc,) = red.cycles()
    eq = red.equilibrium
    np.testing.assert_allclose(eq.bearings[0].journal_displacement_m, eq.bearings[2].journal_displacement_m,
                               rtol=1e-7)
    d1 = cyc.relative[0] - cyc.r_e[0][:, None]
    d3 = cyc.relative[2] - cyc.r_e[2][:, None]
    parity = np.sign(np.sum(d1 * d3))
    assert cyc.amplitude_rms(0) > 1e-3
    np.testing.assert_allclose(d3, parity * d1, atol=1e-6 * np.abs(d1).max())
    assert abs(cyc.amplitude_rms(2) / cyc.amplitude_rms(0) - 1.0) < 1e-6


@pytest.mark.slow
def test_three_bearing_cmr_cycle_matches_direct_integration():
    """Oracle: direct integration (Radau, rtol 1e-8, exact Jacobian) started on the CMR's stable
    cycle of a (supercritical) three-bearing rotor: the orbit stays on it (RMS
    and frequency of the last periods against the prediction)."""
    from plant.transient import measure_cycle, simulate_transient

    m = build_model(scenario_from_dict(symmetric_rotor()))
    w = instability_speed(m).speed_rad_s
    red = reduce_rotor(m, w + 2.0 / RPM, order=11)
    assert red.classification() == "supercritical"
    cyc = min((c for c in red.cycles() if c.stable), key=lambda c: c.a)
    tr = simulate_transient(m, red.speed_rad_s, cyc.state_at(0, m, red), 40 / cyc.frequency_hz, rtol=1e-8)
    assert tr.contact is None
    r_e = np.array(red.equilibrium.bearings[0].journal_displacement_m)
    meas = measure_cycle(tr.t, tr.relative_bearing(m, 0), r_e, m.bearing.clearance, periods=4)
    assert abs(meas.amplitude_rms_bearing1 / cyc.amplitude_rms(0) - 1) < 0.02, (meas, cyc.amplitude_rms(0))
    assert abs(meas.frequency_hz / cyc.frequency_hz - 1) < 1e-3


def cli(*args: str, timeout: float = 1200) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.slow
@pytest.mark.parametrize("example", ["paper_rotor.toml", "overhung_rotor.toml", "two_disk_three_bearings.toml"])
def test_every_example_runs_through_the_commands(example, tmp_path):
    """Oracle: the done-when of the general geometry: stability, cmr, continue, build-fmu and a short lock-step
    run exit 0 on every example and agree on omega_w; the continued branch agrees with the CMR (order 11) at
    -5 rpm (overhung: strongly subcritical, seeded where the CMR follows the whirl pair from the Hopf point)."""
    sc = str(EXAMPLES / example)
    st = cli("stability", "--scenario", sc, "--json", "--plot", str(tmp_path))
    assert st.returncode == 0, st.stderr
    w = json.loads(st.stdout)["instability_speed_rad_s"]
    assert (tmp_path / "mode_shape.png").stat().st_size > 1000
    cmr = cli("cmr", "--scenario", sc, "--order", "11", "--speed-offsets-rpm=-5,5", "--json")
    assert cmr.returncode == 0, cmr.stderr
    d = json.loads(cmr.stdout)
    assert np.isclose(d["instability_speed_rad_s"], w, rtol=1e-9)
    cont = cli("continue", "--scenario", sc, "--max-cycles", "12", "--ntst", "20", "--range-rpm=-6:6", "--json")
    assert cont.returncode == 0, cont.stderr
    branch = json.loads(cont.stdout)["branch"]
    assert len(branch) >= 2
    side = [c for c in d["branch"] if c["speed_offset_rpm"] * branch[-1]["speed_offset_rpm"] > 0 and c["valid"]]
    p = [b["speed_offset_rpm"] for b in branch]
    if side and min(p) <= side[0]["speed_offset_rpm"] <= max(p):
        order = np.argsort(p)
        cont_rms = np.interp(side[0]["speed_offset_rpm"], np.array(p)[order],
                             np.array([b["amplitude_rms_bearing1"] for b in branch])[order])
        assert cont_rms == pytest.approx(side[0]["amplitude_rms_bearing1"], rel=0.03)
    fmu = cli("build-fmu", "--scenario", sc, "-o", str(tmp_path / "x.fmu"), "--json")
    assert fmu.returncode == 0, fmu.stderr
    assert np.isclose(json.loads(fmu.stdout)["instability_speed_rad_s"], w, rtol=1e-9)
    run = cli("run", "--scenario", sc, "--duration", "0.05", "--no-plots", "--json", "--log",
              str(tmp_path / "run.mcap"))
    assert run.returncode == 0, run.stderr
    r = json.loads(run.stdout)
    assert r["end_reason"] in ("completed", "contact") and r["timing"]["cycles"] > 0
    assert len(r["bearings"]) == len(json.loads(st.stdout)["bearings"])
