"""Runs of the general geometry: the bus's actuator slots, the per-slot law, n-bearing logs and replay."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controller.law import ControlLaw, CubicLaw, LawError, SlotLaw
from cosim.run.exchange import InProcessExchange
from cosim.run.loop import LoopOptions, SlotMap, run_lockstep
from cosim.run.plant_fmu import PlantSample
from fmu_export.variables import ValueReferences

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def test_each_slot_has_its_own_gain_limit_and_delay():
    """Oracle: the closed form sat(gamma_s u^3, F_s) of sample k - N_s, slot by slot."""
    law = CubicLaw(ControlLaw((SlotLaw(-2.0, 10.0, 2), SlotLaw(-3.0, 20.0, 0)), 1000.0))
    u = [1.0, 2.0, 3.0, 0.5, 1.5]
    out = [law.step(x, x) for x in u]
    for k, o in enumerate(out):
        f1 = 0.0 if k < 2 else float(np.clip(-2.0 * u[k - 2] ** 3, -10, 10))
        f2 = float(np.clip(-3.0 * u[k] ** 3, -20, 20))
        assert o.force == (f1, f2)
        assert o.saturated == (k >= 2 and abs(2.0 * u[k - 2] ** 3) > 10, abs(3.0 * u[k] ** 3) > 20)
    # one law for both slots (the paper's rotor): the outputs of a single shared delay line
    same = CubicLaw(ControlLaw((SlotLaw(-2.0, 100.0, 1), SlotLaw(-2.0, 100.0, 1)), 1000.0))
    assert [same.step(x, -x).force for x in u] == [(0.0, 0.0)] + [(-2.0 * x ** 3, 2.0 * x ** 3) for x in u[:-1]]
    with pytest.raises(LawError, match=r"gamma2 must be a finite number in \[-1e\+16, 0\]"):
        ControlLaw((SlotLaw(-1.0, 1.0), SlotLaw(1.0, 1.0)), 1000.0)


class _LayoutPlant:
    """An FMU stand-in with the layout of a built FMU: foundation b moves by (b + 1) um, journals by 2 um more."""

    def __init__(self, n_bearings: int, actuator_bearings: tuple[int, ...]) -> None:
        self.n_bearings, self.actuator_bearings = n_bearings, actuator_bearings
        self.layout = ValueReferences(n_bearings, len(actuator_bearings))
        self.slices = self.layout.sample_slices()
        self.forces: list = []

    def _sample(self) -> PlantSample:
        raw = np.zeros(len(self.layout.sample_outputs))
        found = np.zeros(2 * self.n_bearings)
        found[0::2] = 1e-6 * (1 + np.arange(self.n_bearings))
        raw[self.slices["foundation"]] = found
        raw[self.slices["journal"]] = found + 2e-6
        return PlantSample(raw, self.slices)

    def read(self) -> PlantSample:
        return self._sample()

    def step(self, t, dt, force) -> PlantSample:
        self.forces.append(tuple(force))
        return self._sample()

    def contact(self) -> bool:
        return False


class _Recording(InProcessExchange):
    def __init__(self, law):
        super().__init__(law)
        self.sent: list = []

    def send(self, meas, t):
        self.sent.append(meas.u_yf)
        super().send(meas, t)


@pytest.mark.parametrize("bearings, actuators", [(3, (0, 2)), (3, (1,)), (4, (3, 1)), (2, ())])
def test_slots_carry_each_actuators_foundation(bearings, actuators, tmp_path):
    """Oracle: the slot map. Slot s measures u_yf of actuator s's foundation ((b + 1) um here) and its command
    drives that actuator; an empty slot measures 0 and its command is ignored (also with no actuator at all).
    The log and replay keep every bearing (journal minus foundation = 2 um horizontally at each)."""
    from cosim.log.schemas import channels
    from cosim.log.writer import open_log
    from cosim.replay import plant_columns

    plant = _LayoutPlant(bearings, actuators)
    ex = _Recording(ControlLaw((SlotLaw(-1e12, 1.0, 0), SlotLaw(-2e12, 1.0, 0)), 1000.0))
    meta = {"run": {"n_bearings": str(bearings), "n_actuators": str(len(actuators))}}
    path = tmp_path / "slots.mcap"
    with open_log(path, metadata=meta, attachments={}, types=channels(bearings, len(actuators))) as log:
        log.started("/events", 0.0, 0.0, "run_started", "")
        rec = run_lockstep(plant, ex, log, speed_rad_s=100.0, duration_s=0.005, opts=LoopOptions(
            sample_rate_hz=1000.0, handle_signals=False, keep_samples=True))
    expect_u = tuple([1e-6 * (b + 1) for b in actuators] + [0.0] * (2 - len(actuators)))
    assert all(np.allclose(u, expect_u, rtol=0, atol=1e-11) for u in ex.sent)  # DBC quantum 1e-11 m
    gains = (-1e12, -2e12)
    expect_f = tuple(gains[s] * expect_u[s] ** 3 for s in range(len(actuators)))
    assert all(np.allclose(f, expect_f, rtol=1e-5) and len(f) == len(actuators) for f in plant.forces)
    assert rec.relative.shape == (bearings, 2, 5) and np.allclose(rec.relative[:, 0], 2e-6)
    if len(actuators) < 2:
        assert not rec.force[1].any()
    cols = plant_columns(path)
    assert cols.relative.shape == (bearings, 2, 5) and np.allclose(cols.relative[:, 0], 2e-6)
    assert cols.force.shape == (max(len(actuators), 1), 5)  # without actuators: one entry, 0
    assert not cols.force[len(actuators):].any()


def test_more_actuators_than_bus_slots_is_refused(tmp_path):
    """Oracle: the input contract: one line naming `actuators` and the limit 2, exit 2, no traceback."""
    text = (EXAMPLES / "two_disk_three_bearings.toml").read_text() + "\n[[actuators]]\nbearing = 2\n"
    sc = tmp_path / "three_actuators.toml"
    sc.write_text(text)
    with pytest.raises(ValueError, match="at most 2"):
        SlotMap(3, (0, 1, 2))
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "run", "--scenario", str(sc), "--duration", "0.1"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    line = p.stderr.strip()
    assert "\n" not in line and "actuators" in line and "at most 2" in line, line


def test_scenario_actuators_set_the_slots_law():
    """Oracle: the overhung example's [[actuators]]: F_max 50 N and 0.2 ms = 1 sample at 5000 Hz on both slots;
    options override them, and a delay that is no whole number of samples is refused."""
    from cosim.run.setup import LawRequest, SlotError, law_for_scenario
    from plant.scenario import load_scenario, resolve_scenario

    sc = load_scenario(EXAMPLES / "overhung_rotor.toml")
    law = law_for_scenario(sc)
    assert law.force_limits_n == (50.0, 50.0) and law.delays == (1, 1)
    assert law.gammas == (-8e13, -8e13) and law.sample_rate_hz == 5000.0  # gamma 0 in the file: the run's default
    law = law_for_scenario(sc, LawRequest.of(gamma=-1e13, force_limit_n=2.0, delay_samples=0))
    assert law.slots[0] == SlotLaw(-1e13, 2.0, 0) and law.uniform_slots
    sc2 = resolve_scenario(EXAMPLES / "overhung_rotor.toml", ["actuators.2.gamma=-3e13", "actuators.1.gamma=-1e13"])
    assert law_for_scenario(sc2).gammas == (-1e13, -3e13)
    with pytest.raises(SlotError, match=r"actuators.1.delay = 0.00015 s is not a whole number of samples"):
        law_for_scenario(resolve_scenario(EXAMPLES / "overhung_rotor.toml", ["actuators.1.delay=0.00015"]))
    with pytest.raises(SlotError, match=r"actuators.1.sample_rate = 5000 Hz differs from the run's sample rate"):
        law_for_scenario(sc, LawRequest.of(sample_rate_hz=2000.0))


def _direct_sampled(plan, gammas, force_limit_n: float, rate_hz: float, n: int) -> np.ndarray:
    """Independent path (no FMU, no bus, no controller code): the model's own vector field integrated
    interval by interval with the force sat(gamma_a u_yf(t_k)^3) held over [t_k, t_k + T) (zero-order hold);
    returns every bearing's journal-minus-foundation at t_1 .. t_n, shape (n_bearings, 2, n)."""
    from scipy.integrate import solve_ivp

    m, speed = plan.model, plan.op.speed_rad_s
    nd, c = m.n_dof, m.bearing.clearance
    atol = 1e-8 * np.concatenate([np.full(nd, c), np.full(nd, c * speed)])
    w, out = plan.start_state.copy(), []
    g = np.asarray(gammas, dtype=float)
    for _ in range(n):
        f = np.clip(g * w[m.actuator_dofs] ** 3, -force_limit_n, force_limit_n)
        sol = solve_ivp(lambda _t, y, f=f: m.rhs(y, speed, 0.0, control_force=f), (0.0, 1.0 / rate_hz), w,
                        method="Radau", jac=lambda _t, y: m.jacobian(y, speed, 0.0), rtol=1e-8, atol=atol)
        w = sol.y[:, -1]
        out.append(m.relative(w[:nd]))
    return np.array(out).transpose(1, 2, 0)


@pytest.mark.slow
def test_three_bearing_run_matches_direct_integration_at_every_bearing(tmp_path):
    """Oracle: direct integration of the model with the same sampled cubic control (:func:`_direct_sampled`).

    A 30 ms lock-step run of the two-disk, three-bearing example, in-process (one gamma on both actuators)
    and through the bus to the controller process (each actuator its own gamma, from the scenario): the
    logged journal motions at all three bearings agree with the direct integration to 1e-6 c_r (the FMU's
    error per step is 1e-5 c_r at most; measured 8e-8 c_r). The rotor is mirror-symmetric about bearing 2
    and so are its actuators in the first run: bearings 1 and 3 have the same orbit (to 1e-9 c_r). Replay
    of the bus run's log reads three bearings and draws three orbit panels.
    """
    from cosim import replay
    from cosim.replay import plant_columns
    from cosim.run.executor import run_cosim, run_inprocess
    from cosim.run.plan import prepare_run
    from cosim.run.setup import RunConfig
    from plant.scenario import load_scenario, resolve_scenario
    from reports.replay_plots import plot_log

    sc = load_scenario(EXAMPLES / "two_disk_three_bearings.toml")
    cfg = RunConfig(name="g3", duration_s=0.03, log_dir=tmp_path, plots=False)
    n = 150
    plan = prepare_run(sc, cfg)
    c = plan.model.bearing.clearance
    summary, rec = run_inprocess(sc, cfg, omega_w_rad_s=plan.op.omega_w_rad_s, keep_samples=True)
    assert rec.n == n and rec.relative.shape == (3, 2, n) and summary["end_reason"] == "completed"
    direct = _direct_sampled(plan, list(cfg.law.gammas), cfg.law.slots[0].force_limit_n, cfg.sample_rate_hz, n)
    assert np.abs(rec.relative - direct).max() / c < 1e-6
    assert np.abs(rec.relative[0] - rec.relative[2]).max() / c < 1e-9
    assert np.ptp(rec.relative[0, 0]) / c > 0.02  # a whirl orbit, not a rotor at rest
    assert [b["bearing"] for b in summary["bearings"]] == [1, 2, 3]

    sc2 = resolve_scenario(EXAMPLES / "two_disk_three_bearings.toml", ["actuators.2.gamma=-3e13"])
    cfg2 = RunConfig(name="g3bus", duration_s=0.03, log_dir=tmp_path, plots=False,
                     law=ControlLaw((SlotLaw(-8e13, 1.0), SlotLaw(-3e13, 1.0)), 5000.0))
    plan2 = prepare_run(sc2, cfg2)
    bus = run_cosim(sc2, cfg2, plan=plan2)
    assert bus["end_reason"] == "completed" and bus["bus"]["missed_commands"] == 0
    cols = plant_columns(bus["log_path"])
    direct2 = _direct_sampled(plan2, [-8e13, -3e13], cfg2.law.slots[0].force_limit_n, cfg2.sample_rate_hz, n)
    assert cols.relative.shape == (3, 2, n)
    assert np.abs(cols.relative - direct2).max() / c < 1e-6
    assert np.abs(cols.relative[0] - cols.relative[2]).max() / c > 1e-5  # the unequal gains break the symmetry
    keep: list = []
    files = plot_log(replay.figure_data(bus["log_path"]), tmp_path / "replay", keep=keep)
    assert Path(files[-1]).name.endswith("-bearings.png")
    assert len([a for a in keep[-1].axes if a.get_visible()]) == 3


@pytest.mark.slow
def test_sweep_on_the_three_bearing_example(tmp_path):
    """Oracle: the CMR prediction of each point (a stable cycle, RMS within 2 %: the runs start on it and stay);
    the stronger gamma gives the smaller orbit. (0.6 s is too short for the outcome label, not checked.)"""
    from cosim.sweep import load_sweep, run_sweep

    f = tmp_path / "s.toml"
    f.write_text(f'[sweep]\nmethod = "grid"\nduration = 0.6\nscenario = "{EXAMPLES / "two_disk_three_bearings.toml"}"\n'
                 "[axes]\ngamma = [-8e13, -2e14]\nspeed_offset_rpm = [5.0]\n")
    res = run_sweep(load_sweep(f), tmp_path / "out", workers=1)
    assert len(res.rows) == 2 and all(r.get("error") is None for r in res.rows), res.rows
    for r in res.rows:
        assert r["cmr_stable"]
        assert r["amplitude_rms_bearing1"] == pytest.approx(r["cmr_amplitude_rms_bearing1"], rel=0.02)
    assert res.rows[1]["amplitude_rms_bearing1"] < res.rows[0]["amplitude_rms_bearing1"]
