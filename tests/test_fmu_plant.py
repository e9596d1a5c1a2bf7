"""The plant FMU (issue 5): export, FMI behaviour, and the trajectory against the Python model.

The FMU is built once per module into a temporary directory. Each test names its oracle.
"""

from __future__ import annotations

import shutil
import zipfile

import numpy as np
import pytest
from fmpy import calloc, extract, free, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.validation import validate_fmu
from scipy.integrate import solve_ivp

from fmu_export import variables as V
from fmu_export.build import build_fmu, model_guid, plant_data, shell_source
from fmu_export.stepper import PlantStepper
from plant.equilibrium import solve_equilibrium
from plant.linear import critical_mode
from plant.model import BearingContact, build_model
from plant.scenario import apply_overrides, load_scenario

H = 1e-4  # communication step, s
DISP = V.VR_OUTPUTS[:8]
VEL = V.VR_OUTPUTS[8:]


# ------------------------------------------------------------------------------------------------
# fixtures and helpers
@pytest.fixture(scope="module")
def model():
    return build_model(load_scenario())


@pytest.fixture(scope="module")
def fmu_path(tmp_path_factory):
    return build_fmu(load_scenario(), tmp_path_factory.mktemp("fmu") / "rotor.fmu")


@pytest.fixture(scope="module")
def fmu(fmu_path):
    """(model description, unzip directory, value references by name)."""
    md = read_model_description(str(fmu_path))
    return md, extract(str(fmu_path)), {v.name: v.valueReference for v in md.modelVariables}


@pytest.fixture(scope="module")
def omega_w(fmu):
    md, _, _ = fmu
    return next(float(v.start) for v in md.modelVariables if v.name == "omega_w")


class Log:
    """fmi2 callbacks that keep every logged message."""

    def __init__(self):
        self.messages: list[tuple[int, str, str]] = []
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)

    def _log(self, _env, _name, status, category, message):
        self.messages.append((status, category.decode(), message.decode()))

    def errors(self) -> list[str]:
        return [m for s, _, m in self.messages if s >= 3]


def slave(fmu, log: Log | None = None, name: str = "plant", unzipdir=None) -> FMU2Slave:
    md, d, _ = fmu
    s = FMU2Slave(guid=md.guid, unzipDirectory=str(unzipdir or d), modelIdentifier="rotor", instanceName=name)
    s.instantiate(callbacks=(log or Log()).callbacks)
    return s


def initialize(s: FMU2Slave, vr: dict, *, omega, mode=0, amp=0.0, phase=0.0, gamma=0.0, state=None,
               fc=(0.0, 0.0), **params) -> None:
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.setReal([vr["Omega"], vr["gamma"], vr["Fc1"], vr["Fc2"]], [omega, gamma, *fc])
    s.setInteger([vr["init_mode"]], [mode])
    s.setReal([vr["init_amplitude"], vr["init_phase"]], [amp, phase])
    for k, v in params.items():
        setter = s.setBoolean if isinstance(v, bool) else s.setInteger if isinstance(v, int) else s.setReal
        setter([vr[k]], [v])
    if state is not None:
        n = len(state) // 2
        s.setReal([V.VR_X0 + i for i in range(n)] + [V.VR_V0 + i for i in range(n)], list(state))
    s.exitInitializationMode()


def run(s: FMU2Slave, n_steps: int, fc=None, t0: float = 0.0, vrs=V.VR_OUTPUTS) -> np.ndarray:
    """Outputs at t0, t0 + H, ..., shape (n_steps + 1, len(vrs)); fc(k) gives the inputs of step k."""
    rows = [s.getReal(list(vrs))]
    t = t0
    for k in range(n_steps):
        if fc is not None:
            s.setReal(list(V.VR_FC), list(fc(k)))
        s.doStep(t, H)
        t = t0 + (k + 1) * H
        rows.append(s.getReal(list(vrs)))
    return np.array(rows)


def reference(model, speed, w0, fc, t_end, *, rtol=1e-7, gamma=None):
    """scipy Radau on the Python vector field (model.rhs, exact Jacobian), sampled every H."""
    n, c = model.n_dof, model.bearing.clearance
    atol = rtol * np.concatenate([np.full(n, c), np.full(n, c * speed)])

    def f(_t, w):
        try:
            return model.rhs(w, speed, gamma, np.asarray(fc))
        except BearingContact:
            return np.full_like(w, np.nan)

    t_eval = np.arange(int(round(t_end / H)) + 1) * H
    sol = solve_ivp(f, (0.0, t_eval[-1]), w0, method="Radau", jac=lambda _t, w: model.jacobian(w, speed, gamma),
                    rtol=rtol, atol=atol, t_eval=t_eval)
    assert sol.status == 0, sol.message
    return sol.y.T


def outputs_of(model, w: np.ndarray) -> np.ndarray:
    """The FMU's 16 displacement/velocity outputs computed from full states w (rows)."""
    from fmu_export.modal import output_dofs

    return np.atleast_2d(w)[:, output_dofs(model)]


# ------------------------------------------------------------------------------------------------
# export
def test_fmpy_validate_reports_no_problems(fmu_path):
    """Oracle: fmpy's validator (schema, names, ModelStructure, start values, units)."""
    assert validate_fmu(str(fmu_path)) == []


def test_model_description_declares_structure_units_and_capabilities(fmu, fmu_path):
    """Oracle: the FMI 2.0 rules the issue lists; value references equal fmu_export.variables."""
    md, _, vr = fmu
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    assert {u.variable.name for u in md.outputs} == {v.name for v in outputs}
    assert {u.variable.name for u in md.initialUnknowns} == {v.name for v in outputs}
    assert {u.name for u in md.unitDefinitions} >= {"m", "m/s", "N", "rad/s", "s", "1", "N/m3"}
    assert float(md.defaultExperiment.stepSize) == H
    assert {"logEvents", "logStatusError"} <= {c.name for c in md.logCategories}
    cs = md.coSimulation
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate and cs.canHandleVariableCommunicationStepSize
    assert vr["Omega"] == V.VR_OMEGA and next(v for v in md.modelVariables if v.name == "Omega").causality == "input"
    assert [vr[n] for n in V.OUTPUT_NAMES] == list(V.VR_OUTPUTS)
    assert [vr["Fc1"], vr["Fc2"]] == list(V.VR_FC)
    assert [vr["bearing1.Fy"], vr["bearing1.Fz"], vr["bearing2.Fy"], vr["bearing2.Fz"]] == list(V.VR_FB)
    assert vr["x0[1]"] == V.VR_X0 and vr["v0[40]"] == V.VR_V0 + 39 and vr["x[1]"] == V.VR_X
    with zipfile.ZipFile(fmu_path) as zf:
        names = set(zf.namelist())
    assert {"binaries/linux64/rotor.so", "resources/plant.bin", "sources/rotor_fmu.c",
            "sources/fmi2Functions.h"} <= names


def test_guid_is_deterministic_per_model():
    """Oracle: a content hash: same scenario -> same GUID, changed bearing length -> a new GUID."""
    src = shell_source().read_bytes()
    a = model_guid(plant_data(load_scenario(), basis_speeds=[260.0]), src)
    b = model_guid(plant_data(load_scenario(), basis_speeds=[260.0]), src)
    c = model_guid(plant_data(apply_overrides(load_scenario(), ["bearing.length=0.0175"]), basis_speeds=[260.0]), src)
    assert a == b != c
    assert a.startswith("{") and a.endswith("}") and len(a) == 38


def test_resource_path_with_spaces_and_non_ascii(fmu, tmp_path):
    """Oracle: the same FMU unpacked elsewhere; fmpy passes a percent-encoded file:// URI."""
    md, d, vr = fmu
    odd = tmp_path / "dir with spaces ü µ"
    shutil.copytree(d, odd)
    outs = []
    for where in (d, odd):
        s = slave(fmu, unzipdir=where)
        initialize(s, vr, omega=260.0, mode=1, amp=0.05)
        outs.append(run(s, 10))
        s.freeInstance()
    np.testing.assert_array_equal(outs[0], outs[1])


def test_guid_mismatch_is_refused_with_a_message(fmu):
    """Oracle: the GUID stored with the model data must equal the importer's."""
    md, d, _ = fmu
    log = Log()
    s = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=d, modelIdentifier="rotor",
                  instanceName="stale")
    with pytest.raises(Exception, match="instantiate"):
        s.instantiate(callbacks=log.callbacks)
    assert any("GUID mismatch" in m for m in log.errors())


# ------------------------------------------------------------------------------------------------
# initial states
def test_equilibrium_matches_plant_equilibrium(fmu, model, omega_w):
    """Oracle: plant.equilibrium.solve_equilibrium at a speed that is not a basis speed."""
    md, _, vr = fmu
    speed = 1.037 * omega_w
    s = slave(fmu)
    initialize(s, vr, omega=speed, mode=0)
    out = np.array(s.getReal(list(V.VR_OUTPUTS) + list(V.VR_FB) + list(V.VR_EPS)))
    x_full = np.array(s.getReal([V.VR_X + i for i in range(model.n_dof)]))
    s.freeInstance()
    eq = solve_equilibrium(model, speed)
    c = model.bearing.clearance
    np.testing.assert_allclose(out[:16], outputs_of(model, eq.state)[0], rtol=0, atol=1e-9 * c)
    np.testing.assert_allclose(x_full, eq.x, rtol=0, atol=1e-9 * c)
    fb = model.bearing_forces(eq.x, np.zeros(model.n_dof), speed).ravel()
    np.testing.assert_allclose(out[16:20], fb, rtol=0, atol=1e-8 * np.abs(fb).max())
    np.testing.assert_allclose(out[20:], [b.eccentricity_ratio for b in eq.bearings], rtol=1e-8)


def test_critical_mode_start_matches_plant_linear(fmu, model, omega_w):
    """Oracle: plant.linear.critical_mode: w = w_e + 2 Re(phi a e^(i theta)) at a basis speed."""
    md, _, vr = fmu
    a, theta = 0.08, 0.7
    s = slave(fmu)
    initialize(s, vr, omega=omega_w, mode=1, amp=a, phase=theta)
    out = np.array(s.getReal(list(V.VR_OUTPUTS)))
    s.freeInstance()
    eq = solve_equilibrium(model, omega_w)
    _, phi = critical_mode(model, eq)
    w = eq.state + 2.0 * np.real(phi * a * np.exp(1j * theta))
    c = model.bearing.clearance
    np.testing.assert_allclose(out[:8], outputs_of(model, w)[0, :8], rtol=0, atol=1e-9 * c)
    np.testing.assert_allclose(out[8:], outputs_of(model, w)[0, 8:], rtol=0, atol=1e-9 * c * omega_w)


# ------------------------------------------------------------------------------------------------
# trajectory against the Python model
@pytest.mark.parametrize("speed_factor", [pytest.param(1.0, marks=pytest.mark.slow), 1.02],
                         ids=["basis-speed", "off-basis-speed"])
def test_trajectory_matches_python_model(fmu, model, omega_w, speed_factor):
    """Oracle: scipy Radau (rtol 1e-7, exact Jacobian; its own error ~4e-8 c_r) on plant.model.rhs.

    A 0.5 N / -0.3 N control-force step at t = 0 on top of a 0.1 c_r whirl, 0.05 s. The 17 kHz
    bending modes that the step excites are above the 10 kHz sampling and damped numerically by the
    L-stable integrator, so velocities get a looser bound than displacements.
    """
    md, _, vr = fmu
    speed = speed_factor * omega_w
    eq = solve_equilibrium(model, speed)
    _, phi = critical_mode(model, eq)
    w0 = eq.state + 2.0 * np.real(phi * 0.1)
    fc = (0.5, -0.3)
    s = slave(fmu)
    initialize(s, vr, omega=speed, mode=2, state=w0)
    got = run(s, 500, fc=lambda k: fc)
    s.freeInstance()
    ref = outputs_of(model, reference(model, speed, w0, fc, 0.05))
    c = model.bearing.clearance
    disp_err = np.abs(got[:, :8] - ref[:, :8]).max() / c
    rel_err = np.abs((got[:, :4] - got[:, 4:8]) - (ref[:, :4] - ref[:, 4:8])).max() / c
    vel_err = np.abs(got[200:, 8:] - ref[200:, 8:]).max() / (c * speed)
    assert np.ptp(ref[:, 0]) > 0.1 * c  # a real orbit, not a resting rotor
    assert disp_err < 3e-5, disp_err
    assert rel_err < 1e-5, rel_err
    assert vel_err < 1e-3, vel_err


def test_oil_whip_orbit_converges_at_third_order(fmu, model, omega_w):
    """Oracle: scipy Radau (rtol 1e-9) on plant.model.rhs from a state on the oil-whip orbit.

    Above omega_w without control the whirl grows into a large orbit (eps ~ 0.91); the error of
    the order-3 Rosenbrock-W method must fall by about 4^3 when max_step is divided by 4.
    """
    _, _, vr = fmu
    speed = 1.05 * omega_w
    s = slave(fmu)
    initialize(s, vr, omega=speed, mode=1, amp=0.3)
    s.doStep(0.0, 3.0)
    w0 = np.array(s.getReal([V.VR_X + i for i in range(model.n_dof)] + [V.VR_V + i for i in range(model.n_dof)]))
    s.freeInstance()
    ref = outputs_of(model, reference(model, speed, w0, (0.0, 0.0), 0.05, rtol=1e-9))
    c = model.bearing.clearance
    errs = []
    for max_step in (H, H / 4):
        s = slave(fmu)
        initialize(s, vr, omega=speed, mode=2, state=w0, max_step=max_step)
        got = run(s, 500)
        s.freeInstance()
        errs.append(np.abs(got[:, :8] - ref[:, :8]).max() / c)
    eps = np.hypot(ref[:, 0] - ref[:, 4], ref[:, 1] - ref[:, 5]) / c
    assert eps.max() > 0.85
    assert errs[0] < 2e-5, errs
    assert errs[0] / errs[1] > 20, errs


def test_run_up_across_basis_speeds_matches_single_basis_export(fmu, model, omega_w, tmp_path):
    """Oracle: the same run-up through an FMU exported with one basis speed only.

    Both integrate the exact vector field; they differ only in the modal basis and in W, so
    they agree to the integrator's truncation error, and a basis switch leaves no jump.
    """
    single = build_fmu(load_scenario(), tmp_path / "single.fmu", basis_speeds=[omega_w])
    md1 = read_model_description(str(single))
    other = (md1, extract(str(single)), {v.name: v.valueReference for v in md1.modelVariables})
    results = []
    for f in (fmu, other):
        _, _, vr = f
        s = slave(f)
        initialize(s, vr, omega=1.1 * omega_w, mode=1, amp=0.05)
        rows, basis = [], []
        t = 0.0
        for k in range(400):  # 1.10 -> 1.16 omega_w: crosses the 1.125 omega_w midpoint of 1.0 and 1.25
            s.setReal([vr["Omega"]], [(1.1 + 0.06 * k / 400) * omega_w])
            s.doStep(t, H)
            t = (k + 1) * H
            rows.append(s.getReal(list(DISP)))
            basis.append(s.getInteger([vr["basis_index"]])[0])
        s.freeInstance()
        results.append((np.array(rows), basis))
    (a, basis_a), (b, basis_b) = results
    assert len(set(basis_a)) == 2 and len(set(basis_b)) == 1  # the default export switched basis
    c = model.bearing.clearance
    assert np.abs(a - b).max() < 2e-6 * c


def test_simulate_fmu_with_input_table(fmu, fmu_path, omega_w):
    """Oracle: the same inputs applied step by step through FMU2Slave (fmpy applies the table
    at each communication point: steps at repeated times, linear ramps in between)."""
    md, _, vr = fmu
    table = np.array([(0.0, 0.0, 0.0), (0.005, 0.0, 0.0), (0.005, 0.8, 0.0), (0.01, 0.8, -0.4),
                      (0.02, -0.2, 0.4)], dtype=[("time", np.float64), ("Fc1", np.float64), ("Fc2", np.float64)])
    start = {"Omega": 1.01 * omega_w, "init_mode": 1, "init_amplitude": 0.05}
    res = simulate_fmu(str(fmu_path), stop_time=0.02, output_interval=H, input=table, start_values=start,
                       output=["journal1.y", "bearing1.eps", "control1.F"])
    n = int(round(0.02 / H))

    def fc(k):
        t = k * H
        if t < 0.005:
            return 0.0, 0.0
        return np.interp(t, [0.005, 0.01, 0.02], [0.8, 0.8, -0.2]), np.interp(t, [0.005, 0.01, 0.02], [0.0, -0.4, 0.4])

    s = slave(fmu)
    initialize(s, vr, omega=start["Omega"], mode=1, amp=0.05)
    mine = run(s, n, fc=fc, vrs=[vr["journal1.y"], vr["bearing1.eps"]])
    s.freeInstance()
    assert len(res) == n + 1
    np.testing.assert_allclose(res["journal1.y"], mine[:, 0], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(res["bearing1.eps"], mine[:, 1], rtol=1e-9)
    assert res["control1.F"][-1] == pytest.approx(fc(n - 1)[0], abs=1e-9)


# ------------------------------------------------------------------------------------------------
# FMI behaviour
def test_two_instances_in_one_process_are_independent(fmu, omega_w):
    """Oracle: each instance stepped alone (no shared state in the C shell)."""
    _, _, vr = fmu
    cases = [dict(omega=omega_w, mode=1, amp=0.1), dict(omega=1.2 * omega_w, mode=1, amp=0.2, gamma=-1e13)]
    solo = []
    for kw in cases:
        s = slave(fmu, name="solo")
        initialize(s, vr, **kw)
        solo.append(run(s, 300, fc=lambda k: (0.1, 0.0)))
        s.freeInstance()
    a, b = slave(fmu, name="a"), slave(fmu, name="b")
    initialize(a, vr, **cases[0])
    initialize(b, vr, **cases[1])
    rows_a, rows_b = [a.getReal(list(V.VR_OUTPUTS))], [b.getReal(list(V.VR_OUTPUTS))]
    for k in range(300):
        for s, rows in ((a, rows_a), (b, rows_b)):
            s.setReal(list(V.VR_FC), [0.1, 0.0])
            s.doStep(k * H, H)
            rows.append(s.getReal(list(V.VR_OUTPUTS)))
    a.freeInstance()
    b.freeInstance()
    np.testing.assert_array_equal(np.array(rows_a), solo[0])
    np.testing.assert_array_equal(np.array(rows_b), solo[1])
    assert not np.array_equal(solo[0], solo[1])


def test_reset_gives_a_fresh_instance(fmu, omega_w):
    """Oracle: a freshly instantiated FMU with the same settings."""
    _, _, vr = fmu
    s = slave(fmu)
    initialize(s, vr, omega=omega_w, mode=1, amp=0.1, gamma=-1e13)
    first = run(s, 200, fc=lambda k: (0.2 * np.sin(k / 20), 0.0))
    s.reset()
    assert s.getReal([vr["gamma"]])[0] == 0.0  # back to the start value
    initialize(s, vr, omega=omega_w, mode=1, amp=0.1, gamma=-1e13)
    again = run(s, 200, fc=lambda k: (0.2 * np.sin(k / 20), 0.0))
    s.freeInstance()
    np.testing.assert_array_equal(first, again)


@pytest.mark.parametrize("warmup", [100, 102])
def test_fmu_state_rollback_reproduces_the_trajectory_bit_for_bit(fmu, omega_w, warmup):
    """Oracle: the trajectory recorded before the rollback (also through serialization).

    The segment includes force pulses that make the integrator halve its steps, a basis switch
    and a gamma change, so the step-size level, the basis and the parameters are part of the state.
    After 102 steps the snapshot falls inside a tangent_reuse window: the kept tangent's point
    is part of the state too.
    """
    _, _, vr = fmu
    s = slave(fmu)
    initialize(s, vr, omega=omega_w, mode=1, amp=0.15)
    run(s, warmup)

    def segment():
        rows = []
        for k in range(300):
            t = (warmup + k) * H
            if k == 150:
                s.setReal([vr["Omega"], vr["gamma"]], [1.2 * omega_w, -2e13])
            s.setReal(list(V.VR_FC), [3000.0 if 20 <= k < 23 else 0.0, 0.0])
            s.doStep(t, H)
            rows.append(s.getReal(list(V.VR_OUTPUTS)) + [s.getInteger([vr["substeps"]])[0],
                                                          s.getInteger([vr["basis_index"]])[0]])
        return np.array(rows)

    state = s.getFMUstate()
    blob = s.serializeFMUstate(state)
    first = segment()
    s.setFMUstate(state)
    second = segment()
    restored = s.deSerializeFMUstate(blob)
    s.setFMUstate(restored)
    third = segment()
    s.freeFMUstate(state)
    s.freeFMUstate(restored)
    s.freeInstance()
    assert first[:, 16].max() > 1 and len(set(first[:, 17])) == 2  # refined steps and a basis switch
    np.testing.assert_array_equal(first, second)
    np.testing.assert_array_equal(first, third)


def test_tangent_reuse_changes_w_not_the_solution(fmu, model, omega_w):
    """Oracle: a Rosenbrock-W method keeps its order for any W (Rang & Angermann 2005), so keeping
    the bearing tangent for several steps must move the solution far less than the method's own
    error, measured against the same integrator at a quarter of the step (tangent_reuse = 1 is the
    integrator held to scipy's Radau). Journal-minus-foundation motion on a 0.3 c_r orbit, with a
    force pulse."""
    _, _, vr = fmu
    c = model.bearing.clearance
    pulse = lambda k: (20.0 if 50 <= k < 53 else 0.0, 0.0)  # noqa: E731
    rel = {}
    for reuse, max_step in ((1, H), (4, H), (16, H), (1, H / 4)):
        s = slave(fmu)
        initialize(s, vr, omega=1.05 * omega_w, mode=1, amp=0.3, tangent_reuse=reuse, max_step=max_step)
        assert s.getInteger([vr["tangent_reuse"]]) == [reuse]
        out = run(s, 1000, fc=pulse)
        rel[(reuse, max_step)] = (out[:, 0:4] - out[:, 4:8]) / c
        s.freeInstance()
    own_error = np.abs(rel[(1, H)] - rel[(1, H / 4)]).max()
    d4 = np.abs(rel[(4, H)] - rel[(1, H)]).max()
    d16 = np.abs(rel[(16, H)] - rel[(1, H)]).max()
    # the default (4) is far inside the error; 16 is of the error's own size on this large orbit
    assert d4 < 0.05 * own_error and d4 < d16 < 2 * own_error, (d4, d16, own_error)
    assert np.abs(rel[(1, H)]).max() > 0.2  # a large orbit really was integrated


def test_plant_stepper_matches_fmpy_calls(fmu, omega_w):
    """Oracle: the same steps through FMU2Slave.setReal/doStep/getReal."""
    _, _, vr = fmu
    s = slave(fmu)
    initialize(s, vr, omega=omega_w, mode=1, amp=0.1)
    slow = run(s, 100, fc=lambda k: (0.3, -0.1))
    s.reset()
    initialize(s, vr, omega=omega_w, mode=1, amp=0.1)
    st = PlantStepper(s, outputs=V.VR_OUTPUTS)
    fast = [np.array(s.getReal(list(V.VR_OUTPUTS)))]
    st.inputs[:] = (0.3, -0.1)
    for k in range(100):
        fast.append(st.step(k * H, H).copy())
    s.freeInstance()
    np.testing.assert_array_equal(np.array(fast), slow)


# ------------------------------------------------------------------------------------------------
# error paths
def contact_time_reference(model, speed, w0, fc, limit, t_max):
    """First time a journal reaches eccentricity ``limit`` in the Python model (Radau, event)."""
    n, c = model.n_dof, model.bearing.clearance

    def f(_t, w):
        try:
            return model.rhs(w, speed, None, np.asarray(fc))
        except BearingContact:
            return np.full_like(w, np.nan)

    def wall(_t, w):
        r = w[model.journal_dofs] - w[model.foundation_dofs]
        return limit - np.max(np.hypot(r[:, 0], r[:, 1])) / c

    wall.terminal, wall.direction = True, -1
    atol = 1e-7 * np.concatenate([np.full(n, c), np.full(n, c * speed)])
    sol = solve_ivp(f, (0.0, t_max), w0, method="Radau", jac=lambda _t, w: model.jacobian(w, speed),
                    rtol=1e-7, atol=atol, events=wall)
    assert len(sol.t_events[0]) == 1
    return float(sol.t_events[0][0])


@pytest.mark.parametrize(("force", "limit"), [pytest.param(1e5, 0.98, marks=pytest.mark.slow), (1e3, 0.5)],
                         ids=["wall", "contact_limit"])
def test_contact_returns_error_with_a_logged_message(fmu, model, omega_w, force, limit):
    """Oracle: the Python model's contact time under the same force step (Radau with an event).

    The run stops with fmi2Error in that communication step, logs why, raises the contact flag
    and keeps finite outputs; the instance stays in its error state until fmi2Reset.
    """
    from fmpy.fmi2 import fmi2LastSuccessfulTime

    _, _, vr = fmu
    eq = solve_equilibrium(model, omega_w)
    t_ref = contact_time_reference(model, omega_w, eq.state, (force, 0.0), limit, 0.05)
    log = Log()
    s = slave(fmu, log)
    initialize(s, vr, omega=omega_w, contact_limit=limit)
    s.setReal([vr["Fc1"]], [force])
    with pytest.raises(FMICallException):
        run(s, 500)
    assert any("reached the bearing wall" in m for m in log.errors())
    assert abs(s.getRealStatus(fmi2LastSuccessfulTime) - t_ref) < H
    assert s.getBoolean([vr["contact"]]) == [1]
    out = np.array(s.getReal(list(V.VR_OUTPUTS) + list(V.VR_EPS) + list(V.VR_FB)))
    assert np.all(np.isfinite(out)) and limit <= out[16:18].max() < limit + 0.01
    with pytest.raises(FMICallException):
        s.doStep(1.0, H)
    s.reset()
    initialize(s, vr, omega=omega_w)
    run(s, 5)
    s.freeInstance()


@pytest.mark.parametrize(("kind", "name", "value", "fragment"), [
    ("Real", "contact_limit", 1.5, "contact_limit"),
    ("Real", "init_amplitude", -0.1, "init_amplitude"),
    ("Real", "Omega", -5.0, "Omega"),
    ("Real", "max_step", 0.0, "max_step"),
    ("Real", "tolerance", 0.0, "tolerance"),
    ("Real", "gamma", float("nan"), "not finite"),
    ("Integer", "init_mode", 7, "init_mode"),
    ("Integer", "tangent_reuse", 0, "tangent_reuse"),
])
def test_bad_parameter_values_are_rejected_with_a_reason(fmu, kind, name, value, fragment):
    """Oracle: the documented ranges of the variables (fmi2Error and a logged reason)."""
    _, _, vr = fmu
    log = Log()
    s = slave(fmu, log)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    setter = s.setReal if kind == "Real" else s.setInteger
    with pytest.raises(FMICallException):
        setter([vr[name]], [value])
    assert any(fragment in m for m in log.errors()), log.messages
    s.exitInitializationMode()  # the rejected value was not taken
    s.freeInstance()


def test_inconsistent_initial_states_fail_at_exit_initialization(fmu, model, omega_w):
    """Oracle: a journal outside its clearance, and no load capacity at zero speed (Eq. 5)."""
    _, _, vr = fmu
    bad = solve_equilibrium(model, omega_w).state.copy()
    bad[model.journal_dofs[0, 0]] += 2 * model.bearing.clearance
    for kwargs, fragment in ((dict(omega=omega_w, mode=2, state=bad), "eccentricity ratio"),
                             (dict(omega=0.0, mode=0), "Omega > 0")):
        log = Log()
        s = slave(fmu, log)
        with pytest.raises(FMICallException):
            initialize(s, vr, **kwargs)
        assert any(fragment in m for m in log.errors()), log.messages
        s.freeInstance()


def test_fixed_parameters_cannot_change_after_initialization(fmu, omega_w):
    """Oracle: FMI 2.0 variability: 'fixed' parameters are frozen after initialization."""
    _, _, vr = fmu
    log = Log()
    s = slave(fmu, log)
    initialize(s, vr, omega=omega_w)
    with pytest.raises(FMICallException):
        s.setReal([V.VR_X0], [0.0])
    s.setReal([vr["gamma"], vr["Omega"]], [-1e12, 1.1 * omega_w])  # tunable parameter, input: fine
    run(s, 3)
    s.freeInstance()
    assert any("before fmi2ExitInitializationMode" in m for m in log.errors())
