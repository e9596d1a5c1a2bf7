"""Slow checks of the plant FMU: rebuilding from sources/ with ``fmpy compile``, and the whirl
limit cycle against a tight scipy solution of the Python model (each test names its oracle)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.build import build_platform_binary
from fmpy.fmi2 import FMU2Slave
from scipy.integrate import solve_ivp

from fmu_export import variables as V
from fmu_export.build import build_fmu, default_basis_speeds
from fmu_export.modal import output_dofs
from fmu_export.stepper import PlantStepper, initialize
from plant.equilibrium import solve_equilibrium
from plant.linear import instability_speed
from plant.model import BearingContact, build_model
from plant.scenario import load_scenario

pytestmark = pytest.mark.slow

H = 1e-4
GAMMA = -8.75e13  # N/m^3: supercritical Hopf, a stable ~0.06 c_r cycle at omega_w + 10 rpm


@pytest.fixture(scope="module")
def model():
    return build_model(load_scenario())


@pytest.fixture(scope="module")
def speed(model):
    return instability_speed(model).speed_rad_s + 10.0 * np.pi / 30.0


@pytest.fixture(scope="module")
def fmu_path(tmp_path_factory, model, speed):
    omega_w = instability_speed(model).speed_rad_s
    return build_fmu(load_scenario(), tmp_path_factory.mktemp("fmu") / "rotor.fmu",
                     basis_speeds=(*default_basis_speeds(omega_w), speed))


def start(unzipdir, md, speed, state=None):
    s = FMU2Slave(guid=md.guid, unzipDirectory=str(unzipdir), modelIdentifier="rotor", instanceName="acc")
    s.instantiate()
    initialize(s, speed, GAMMA, state=state, amplitude=None if state is not None else 0.06)
    return s


def outputs(s, n_steps):
    st = PlantStepper(s, inputs=(), outputs=V.VR_OUTPUTS)
    rows = [np.array(s.getReal(list(V.VR_OUTPUTS)))]
    rows += [st.step(k * H, H).copy() for k in range(n_steps)]
    return np.array(rows)


def test_fmpy_compile_rebuilds_an_equivalent_binary(fmu_path, tmp_path, speed):
    """Oracle: the binary compiled by the generator (same C shell, other flags and build system)."""
    rebuilt = tmp_path / "rebuilt"
    shutil.copytree(extract(str(fmu_path)), rebuilt)
    (rebuilt / "binaries" / "linux64" / "rotor.so").unlink()
    build_platform_binary(str(rebuilt))
    md = read_model_description(str(fmu_path))
    runs = []
    for d in (extract(str(fmu_path)), rebuilt):
        s = start(d, md, speed)
        runs.append(outputs(s, 2000))
        s.freeInstance()
    np.testing.assert_allclose(runs[1], runs[0], rtol=1e-9, atol=1e-12 * 9e-5)


@pytest.mark.timeout(3600)
def test_limit_cycle_amplitude_matches_tight_scipy_solution(fmu_path, model, speed):
    """Oracle: scipy Radau on plant.model.rhs at rtol 1e-10, atol 1e-10 (c_r, c_r Omega), 0.5 s.

    From a state on the settled whirl cycle, the per-period RMS amplitude of the bearing-1 orbit
    must agree to 1e-4 relative (benchmarks/bench_fmu.py --accuracy runs the full 10 s; the
    reference costs minutes per simulated second).
    """
    md = read_model_description(str(fmu_path))
    d = extract(str(fmu_path))
    n, c = model.n_dof, model.bearing.clearance
    s = start(d, md, speed)
    s.doStep(0.0, 0.3)
    w0 = np.array(s.getReal([V.VR_X + i for i in range(n)] + [V.VR_V + i for i in range(n)]))
    s.freeInstance()
    t_end = 0.5
    s = start(d, md, speed, w0)
    got = outputs(s, int(round(t_end / H)))
    s.freeInstance()

    def f(_t, w):
        try:
            return model.rhs(w, speed, GAMMA)
        except BearingContact:
            return np.full_like(w, np.nan)

    atol = 1e-10 * np.concatenate([np.full(n, c), np.full(n, c * speed)])
    t_eval = np.arange(len(got)) * H
    sol = solve_ivp(f, (0.0, t_eval[-1]), w0, method="Radau", jac=lambda _t, w: model.jacobian(w, speed, GAMMA),
                    rtol=1e-10, atol=atol, t_eval=t_eval)
    assert sol.status == 0
    ref = sol.y.T[:, output_dofs(model)]
    eq = solve_equilibrium(build_model(load_scenario().replace(**{"control.gamma": GAMMA})), speed)
    r_e = eq.x[model.journal_dofs[0]] - eq.x[model.foundation_dofs[0]]
    window = 480  # one whirl period (20.8 Hz) in samples

    def amplitude(out):
        r = out[:, 0:2] - out[:, 4:6] - r_e
        m = len(r) // window
        return np.sqrt(np.sum(r[: m * window] ** 2, axis=1).reshape(m, window).mean(axis=1)) / c

    a_ref, a = amplitude(ref), amplitude(got)
    assert a_ref.min() > 0.03 and a_ref.max() < 0.1  # on the whirl cycle
    assert np.max(np.abs(a - a_ref) / a_ref) < 1e-4
