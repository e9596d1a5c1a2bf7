"""The plant FMU of a general rotor: three bearings (one on rigid ground), actuators on two foundations.

The value-reference header is generated from fmu_export/variables.py; the trajectory is checked
against the Python model, as for the paper's FMU in test_fmu_plant.py.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from scipy.integrate import solve_ivp

from fmu_export import variables as V
from fmu_export.build import MAX_DOF, build_fmu
from fmu_export.modal import output_values
from plant.equilibrium import solve_equilibrium
from plant.linear import critical_mode
from plant.model import BearingContact, build_model
from plant.scenario import load_scenario, scenario_from_dict

EXAMPLE = Path(__file__).resolve().parent / "data" / "three_bearings_rigid_middle.toml"
H = 1e-4


@pytest.fixture(scope="module")
def model():
    return build_model(load_scenario(EXAMPLE))


@pytest.fixture(scope="module")
def fmu_path(tmp_path_factory):
    return build_fmu(load_scenario(EXAMPLE), tmp_path_factory.mktemp("fmu3") / "rotor3.fmu")


def test_paper_value_references_are_todays():
    """Oracle: the value references the C shell had written by hand before they were generated."""
    assert V.VR_FC == (1, 2) and list(V.VR_OUTPUTS) == list(range(10, 26)) and V.VR_EPS == (26, 27)
    assert V.VR_FB == (28, 29, 30, 31) and V.VR_FCTL == (32, 33)
    assert V.OUTPUT_NAMES[:4] == ("journal1.y", "journal1.z", "journal2.y", "journal2.z")
    assert V.OUTPUT_NAMES[8:10] == ("journal1.vy", "journal1.vz")
    big = V.ValueReferences(8, 8)  # does not fit below the parameters: moved, and still disjoint
    refs = [*big.fc, *big.outputs, *big.eps, *big.fb, *big.fctl]
    assert len(set(refs)) == len(refs) and not set(refs) & set(range(100, 300))
    paper = V.ValueReferences(2, 2)  # cosim.run.plant_fmu reads its samples in this order
    assert paper.sample_outputs == (*V.VR_OUTPUTS, *V.VR_EPS, *V.VR_FB, *V.VR_FCTL)
    assert paper.sample_slices()["eccentricity"] == slice(16, 18)


def test_header_in_sources_and_variables_match(fmu_path, model):
    """Oracle: fmu_export.variables: the generated header is in sources/, and modelDescription lists
    an input per actuator and outputs per bearing at the references of value_references(model)."""
    with zipfile.ZipFile(fmu_path) as zf:
        header = zf.read("sources/rotor_fmu_model.h").decode()
    assert header == V.c_header(model)
    assert "#define NB 3" in header and "#define NA 2" in header
    md = read_model_description(str(fmu_path))
    vr = V.value_references(model)
    by_name = {v.name: v.valueReference for v in md.modelVariables}
    assert [by_name["Fc1"], by_name["Fc3"]] == list(vr.fc) and "Fc2" not in by_name
    assert [by_name[n] for n in V.output_names(3)] == list(vr.outputs)
    assert [by_name[f"bearing{b}.eps"] for b in (1, 2, 3)] == list(vr.eps)
    assert [by_name["control1.F"], by_name["control3.F"]] == list(vr.fctl)
    assert sum(v.name.startswith("x0[") for v in md.modelVariables) == model.n_dof
    assert V.ValueReferences.of_model_description(md) == vr
    sl = vr.sample_slices()
    assert [len(vr.sample_outputs[sl[k]]) for k in ("journal", "eccentricity", "control_force")] == [6, 3, 2]


def test_trajectory_of_three_bearing_rotor_matches_python_model(fmu_path, model):
    """Oracle: scipy Radau (rtol 1e-7, exact Jacobian) on plant.model.rhs: a 0.1 c_r whirl with control
    force steps on both actuated foundations, 0.03 s; every bearing's motion, eccentricity and film force."""
    md = read_model_description(str(fmu_path))
    omega_w = next(float(v.start) for v in md.modelVariables if v.name == "omega_w")
    vr = V.value_references(model)
    eq = solve_equilibrium(model, omega_w)
    _, phi = critical_mode(model, eq)
    w0 = eq.state + 2.0 * np.real(phi * 0.1)
    fc = np.array([0.5, -0.3])
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu_path)), modelIdentifier="rotor", instanceName="p3")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    n = model.n_dof
    s.setReal([V.VR_OMEGA, V.VR_GAMMA, *vr.fc], [omega_w, 0.0, *fc])
    s.setInteger([V.VRI_INIT_MODE], [2])
    s.setReal([V.VR_X0 + i for i in range(n)] + [V.VR_V0 + i for i in range(n)], list(w0))
    s.exitInitializationMode()
    outs = list(vr.outputs) + list(vr.eps) + list(vr.fb)
    rows = [s.getReal(outs)]
    for k in range(300):
        s.doStep(k * H, H)
        rows.append(s.getReal(outs))
    s.terminate()
    s.freeInstance()
    got = np.array(rows)

    c = model.bearing.clearance
    atol = 1e-7 * np.concatenate([np.full(n, c), np.full(n, c * omega_w)])

    def f(_t, w):
        try:
            return model.rhs(w, omega_w, 0.0, fc)
        except BearingContact:
            return np.full_like(w, np.nan)

    t_eval = np.arange(301) * H
    sol = solve_ivp(f, (0.0, t_eval[-1]), w0, method="Radau", jac=lambda _t, w: model.jacobian(w, omega_w, 0.0),
                    rtol=1e-7, atol=atol, t_eval=t_eval)
    ref_out = np.array([output_values(model, w) for w in sol.y.T])
    ref_eps = model.eccentricity(sol.y[:n]).T
    ref_fb = np.array([model.bearing_forces(w[:n], w[n:], omega_w).ravel() for w in sol.y.T])
    assert np.ptp(ref_out[:, 0]) > 0.1 * c
    assert np.all(got[:, [8, 9, 20, 21]] == 0.0)  # bearing 2's foundation: rigid ground
    assert np.abs(got[:, :12] - ref_out[:, :12]).max() / c < 3e-5
    assert np.abs(got[:, 24:27] - ref_eps).max() < 3e-5
    # film forces depend on the velocities: the force steps excite bending modes above the 10 kHz
    # sampling, damped numerically by the L-stable integrator, so they are compared after 10 ms
    assert np.abs(got[100:, 27:33] - ref_fb[100:]).max() < 2e-3 * np.abs(ref_fb).max()


def _hundred_elements_on_four_bearings():
    steel = {"youngs_modulus": 210e9, "poisson_ratio": 0.3, "density": 7800.0}
    bearing = {"length": 0.02, "radial_clearance": 9e-5, "viscosity": 0.028, "journal_diameter": 0.031,
               "sleeve_length": 0.02, "foundation": {"mass": 0.3, "stiffness": 1e5, "damping": 15.0}}
    d = {"materials": {"steel": steel},
         "sections": [{"length": 1.2, "outer_diameter": 0.012, "material": "steel", "elements": 100}],
         "bearings": [dict(bearing, position=x) for x in (0.0, 0.396, 0.804, 1.2)],
         "actuators": [{"bearing": 1}, {"bearing": 4}]}
    return scenario_from_dict(d)


def test_a_100_element_shaft_on_4_bearings_fits_the_fmu():
    """Oracle: the DOF count (4 per node, 2 per foundation mass) against the FMU's MAX_DOF."""
    m = build_model(_hundred_elements_on_four_bearings())
    assert m.n_nodes == 101 and m.n_dof == 4 * 101 + 8 <= MAX_DOF


@pytest.mark.slow
def test_the_100_element_4_bearing_fmu_builds_and_holds_its_equilibrium(tmp_path):
    """Oracle: the Python model's static equilibrium (plant.equilibrium, Newton on plant.model's forces): the
    FMU's C vector field vanishes there, so 200 steps (20 ms) at 0.9 omega_w (stable) started on it stay within
    1e-4 c_r at every one of the 4 bearings; the layout read back from the FMU has 412 DOFs, 4 bearings and 2
    actuators. Prints the build time."""
    import time

    from cosim.run.plant_fmu import PlantFMU

    sc = _hundred_elements_on_four_bearings()
    m = build_model(sc)
    from plant.linear import instability_speed

    speed = 0.9 * instability_speed(m).speed_rad_s
    t0 = time.perf_counter()
    path = build_fmu(sc, tmp_path / "r100.fmu", speed_rad_s=speed)
    build_s = time.perf_counter() - t0
    print(f"100 elements, 4 bearings: {m.n_dof} DOFs, FMU built in {build_s:.1f} s")
    eq = solve_equilibrium(m, speed)
    plant = PlantFMU(path)
    try:
        assert (plant.n_dof, plant.n_bearings, plant.n_actuators, plant.actuator_bearings) == (412, 4, 2, (0, 3))
        plant.initialize(speed, eq.x, np.zeros(m.n_dof))
        for k in range(200):
            sample = plant.step(k * H, H, (0.0, 0.0))
    finally:
        plant.close()
    want = m.relative(eq.x)
    got = (sample.journal - sample.foundation).reshape(-1, 2)
    assert np.abs(got - want).max() / m.bearing.clearance < 1e-4
