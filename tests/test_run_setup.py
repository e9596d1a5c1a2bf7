"""The run set-up, the one loop, the one summary and the outcome test: the architecture's contracts."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import can
import numpy as np
import pytest

from controller.law import ControlLaw
from cosim.run.setup import RunConfig
from plant.scenario import apply_overrides, load_scenario
from plant.transient import CycleMeasurement, label_outcome

ROOT = Path(__file__).resolve().parent.parent
SUPER = apply_overrides(load_scenario(), ["bearing.length=0.0175"])


def cli(*argv: str, timeout: float = 120.0, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "cosim.cli", *argv], capture_output=True, text=True, env=env,
                          timeout=timeout, cwd=cwd)


# ---- set-up: refused before any computation -------------------------------------------------------
@pytest.mark.parametrize("argv", [["--gamma", "5e13"], ["--set", "control.gamma=5e13"], ["--force-limit", "500"],
                                  ["--sample-rate", "1"], ["--delay-samples", "-1"]])
def test_bad_law_parameters_are_refused_at_once(argv, tmp_path):
    """Oracle: the controller's own parameter ranges (controller.law); one line, exit 2, in well under 5 s."""
    t0 = time.monotonic()
    r = cli("run", *argv, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert time.monotonic() - t0 < 5.0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rotor-cosim run: error:") and "Traceback" not in r.stderr
    assert not (tmp_path / "logs").exists()  # nothing was computed or written


def test_log_in_a_missing_folder_is_refused(tmp_path):
    """Oracle: the documented rule (no folder is created silently)."""
    r = cli("run", "--gamma", "0", "--log", str(tmp_path / "no" / "such" / "x.mcap"), cwd=tmp_path)
    assert r.returncode == 2 and "does not exist" in r.stderr
    assert not (tmp_path / "no").exists()


def test_version_and_gamma_has_one_meaning():
    """--version answers; --gamma and --set control.gamma are the same parameter (a disagreement is refused)."""
    r = cli("--version")
    assert r.returncode == 0 and r.stdout.startswith("rotor-cosim ")
    r = cli("run", "--gamma", "-1e13", "--set", "control.gamma=-2e13")
    assert r.returncode == 2 and "mean the same" in r.stderr


def test_defaults_come_from_one_place():
    """Oracle: the run set-up owns every default: 5 kHz everywhere (config, loop, in-process controller)."""
    from cosim.run.loop import LoopOptions
    from cosim.run.setup import DEFAULT_SAMPLE_RATE_HZ

    assert RunConfig().sample_rate_hz == LoopOptions().sample_rate_hz == DEFAULT_SAMPLE_RATE_HZ == 5000.0


def test_parse_bus_spec():
    from buscontract.busconfig import parse_bus_spec

    assert parse_bus_spec("socketcan:vcan0") == ("socketcan", "vcan0")
    assert parse_bus_spec("rotorbus") == ("rotorbus", None)
    assert parse_bus_spec(None) == (None, None)
    with pytest.raises(ValueError, match="INTERFACE"):
        parse_bus_spec(":vcan0")


# ---- the outcome test -----------------------------------------------------------------------------
def _measure(amplitudes: np.ndarray, freq: float = 20.0, fs: float = 5000.0):
    from plant.transient import measure_cycle

    t = np.arange(int(len(amplitudes))) / fs
    r = np.vstack([amplitudes * np.cos(2 * np.pi * freq * t), amplitudes * np.sin(2 * np.pi * freq * t)])
    return measure_cycle(t, r, np.zeros(2), 1.0), float(t[-1])


def test_outcome_from_a_known_growth_rate():
    """Oracle: a synthetic orbit with a known growth rate (closed form): whip above, whirl at 0, decay below."""
    fs = 5000.0
    t = np.arange(int(4 * fs)) / fs
    for rate, kind in ((0.05, "whip"), (0.0, "whirl"), (-0.05, "decay")):
        m, dur = _measure(0.02 * np.exp(rate * t))
        assert m.growth_rate_per_s == pytest.approx(rate, abs=1e-6)
        assert label_outcome(m, duration_s=dur).kind == kind


def test_short_or_ambiguous_runs_are_undetermined():
    """A record too short to tell says so, with a duration that would tell."""
    out = label_outcome(None, duration_s=0.05)
    assert out.kind == "undetermined" and "run longer than" in out.label
    # growth 2.1e-3 +- 1e-3: the interval straddles the threshold
    m = CycleMeasurement(0.02, 0.2, 20.0, 2.1e-3, 4, 1e-3, 1.0)
    out = label_outcome(m, duration_s=2.0)
    assert out.kind == "undetermined" and out.label.startswith("undetermined: run longer than")


def test_too_few_periods_is_said_in_words():
    """Oracle: the output contract: no '+- inf' in a reason a user reads."""
    m = CycleMeasurement(0.02, 0.2, 20.0, 2.5e-3, 4, float("inf"), 0.1)
    out = label_outcome(m, duration_s=0.3)
    assert out.kind == "undetermined" and "inf" not in out.reason and "too few independent periods" in out.reason


def test_approach_to_a_stable_cycle_is_not_whip_and_a_whip_through_its_band_is():
    """Oracle: closed forms. A = 1.02 A_ref (1 - 0.04 exp(-0.1 t)) converges on a stable cycle 2 % above
    the reference (growth ~ +4e-3 1/s, slowing): never whip. ln A = ln A0 + 0.04 t passes through the
    reference's 5 % band in 1.2 s: whip over 4 s."""
    fs = 5000.0
    for dur in (1.0, 2.0):
        t = np.arange(int(dur * fs)) / fs
        m, d = _measure(0.0335 * 1.02 * (1 - 0.04 * np.exp(-0.1 * t)))
        assert m.growth_rate_per_s - m.growth_rate_ci95_per_s > 2e-3  # the growth test alone would say whip
        out = label_outcome(m, duration_s=d, reference_amplitude=0.0335, reference_stable=True)
        assert out.kind in ("whirl", "undetermined"), out
    t = np.arange(int(4 * fs)) / fs
    m, d = _measure(0.0335 * np.exp(0.04 * (t - 3.5)))
    out = label_outcome(m, duration_s=d, reference_amplitude=0.0335, reference_stable=True)
    assert out.kind == "whip", out


def test_on_a_stable_reference_is_whirl_not_whip():
    """The issue's case: growth +0.0021 1/s, 0.4 % from its stable reference, is a limit cycle."""
    m = CycleMeasurement(0.0337, 0.3, 20.8, 2.1e-3, 4, 5e-4, 1.0)
    out = label_outcome(m, duration_s=2.0, reference_amplitude=0.0337 / 1.004, reference_stable=True)
    assert out.kind == "whirl"
    assert label_outcome(m, duration_s=2.0, reference_amplitude=0.0337 / 1.004, reference_stable=False).kind != "whirl"


# ---- the loop: sensor range, drain bound ----------------------------------------------------------
class _RunawayPlant:
    """A plant whose horizontal foundation displacement grows 1 um per step (leaves the DBC range)."""

    def __init__(self) -> None:
        self.u = 0.0

    def _sample(self):
        from cosim.run.plant_fmu import PlantSample

        raw = np.zeros(24)
        raw[4] = raw[6] = self.u
        return PlantSample(raw)

    def read(self):
        return self._sample()

    def step(self, t, dt, force):
        self.u += 1e-6
        return self._sample()

    def contact(self) -> bool:
        return False


def test_a_sensor_leaving_its_dbc_range_is_a_recorded_event():
    """Oracle: the DBC's UyfBearing1 range. The run ends with an event and keeps its record (no exception)."""
    from buscontract.codec import Codec
    from controller.law import ControlLaw
    from cosim.run.exchange import InProcessExchange
    from cosim.run.loop import LoopOptions, run_lockstep

    hi = Codec().measurement.signal("UyfBearing1").maximum
    ex = InProcessExchange(ControlLaw.uniform(-8e13, 1.0, 0, 1000.0))
    rec = run_lockstep(_RunawayPlant(), ex, None, speed_rad_s=260.0, duration_s=10.0,
                       opts=LoopOptions(sample_rate_hz=1000.0, handle_signals=False, keep_samples=True))
    assert rec.end_reason == "sensor_out_of_range" and "UyfBearing1" in rec.end_detail
    # every sample is recorded, up to the first one the sensor frame cannot carry
    assert rec.u_yf[0, rec.n - 1] > hi >= rec.u_yf[0, rec.n - 2]


class _ForeignSender:
    """A tap on a bus where another node sends every 50 ms, forever."""

    def recv(self, timeout):
        time.sleep(min(0.05, timeout))
        return can.Message(arbitration_id=0x7FF, data=b"\x00") if timeout >= 0.05 else None


def test_final_drain_is_bounded_with_a_foreign_sender():
    """Oracle: the wall clock. Quiet time 0.2 s never comes; the drain still ends at its maximum."""
    from cosim.run.bus_session import drain

    t0 = time.monotonic()
    n = drain(_ForeignSender(), None, quiet_s=0.2, max_s=0.6)
    assert time.monotonic() - t0 < 1.0 and n >= 5


def test_controller_start_follows_the_child():
    """A controller child that exits at start-up is reported at once, with its last stderr line."""
    from cosim.errors import RunError
    from cosim.run.bus_session import wait_for_controller

    class Link:
        def wait_for_controller(self, timeout, *, pair=False):
            time.sleep(timeout)
            raise TimeoutError

    class Child:
        proc = subprocess.Popen([sys.executable, "-c", "import sys; sys.stderr.write('boom: bad bus\\n'); "
                                 "sys.exit(3)"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)

    t0 = time.monotonic()
    with pytest.raises(RunError, match=r"exited with code 3 before it was ready: boom: bad bus"):
        wait_for_controller(Link(), Child(), 60.0)
    assert time.monotonic() - t0 < 5.0


# ---- one run: solves counted, run summary == replay ----------------------------------------------
@pytest.fixture(scope="module")
def counted_run(tmp_path_factory):
    """One controlled run with the FMU already built, counting omega_w and equilibrium solves."""
    import plant.equilibrium as E
    import plant.linear as L
    from cosim.run.executor import run_cosim
    from cosim.run.plan import fmu_for
    from plant.model import build_model

    d = tmp_path_factory.mktemp("setup")
    cfg = RunConfig(name="count", speed_offset_rpm=2.0, duration_s=0.6, log_dir=d, plots=False,
                    law=ControlLaw.uniform(-8e13, sample_rate_hz=2000.0))
    fmu_for(SUPER, cfg.operating_point(build_model(SUPER)), d / ".fmu-cache")  # built before counting
    orig_eq, orig_w = E.solve_equilibrium, L.instability_speed
    counts = {"omega_w": 0, "equilibrium": 0}
    depth = [0]

    def counting_instability_speed(*a, **k):
        counts["omega_w"] += 1
        depth[0] += 1
        try:
            return orig_w(*a, **k)
        finally:
            depth[0] -= 1

    def counting_solve_equilibrium(*a, **k):
        if depth[0] == 0:  # the scan's own solves belong to finding omega_w
            counts["equilibrium"] += 1
        return orig_eq(*a, **k)

    mp = pytest.MonkeyPatch()
    for mod in list(sys.modules.values()):
        for name, orig, new in (("solve_equilibrium", orig_eq, counting_solve_equilibrium),
                                ("instability_speed", orig_w, counting_instability_speed)):
            if getattr(mod, name, None) is orig:
                mp.setattr(mod, name, new)
    try:
        summary = run_cosim(SUPER, cfg)
    finally:
        mp.undo()
    return summary, counts


def test_one_run_finds_omega_w_once_and_solves_one_equilibrium(counted_run):
    """Oracle: counters on plant.linear.instability_speed and plant.equilibrium.solve_equilibrium."""
    summary, counts = counted_run
    assert summary["end_reason"] == "completed"
    assert counts == {"omega_w": 1, "equilibrium": 1}


def test_run_summary_and_replay_compare_agree(counted_run):
    """Oracle: the same definition on the same numbers: run summary and replay agree to 1e-12 relative."""
    from cosim import replay

    summary, _ = counted_run
    d = replay.compare_logs(summary["log_path"], summary["log_path"])
    for key in ("amplitude_rms_bearing1", "frequency_hz", "growth_rate_per_s", "control_force_peak_n"):
        assert d["a"][key] == pytest.approx(summary[key], rel=1e-12, abs=0.0), key
    assert d["a"]["outcome"] == summary["outcome"] and d["a"]["equilibrium_offset"] == "recorded"
    # replay compares against the run's own reference: the delayed one, as recorded
    assert d["a"]["reference_model"] == summary["reference_model"] and "at 2000 Hz" in summary["reference_model"]
    ref = replay.reference_orbit(summary["log_path"])
    assert ref["amplitude_rms_bearing1"] == pytest.approx(summary["reference_amplitude_rms_bearing1"], rel=1e-12)


def test_two_workers_build_one_fmu_safely(tmp_path):
    """Oracle: atomic rename. Two processes building the same FMU at once both get a valid, identical file."""
    import zipfile
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=2) as pool:
        paths = list(pool.map(_build_in_worker, [str(tmp_path)] * 2))
    assert paths[0] == paths[1]
    assert zipfile.ZipFile(paths[0]).testzip() is None
    assert sorted(p.name for p in tmp_path.iterdir()) == [Path(paths[0]).name]  # no temporary left


def _build_in_worker(cache: str) -> str:
    from cosim.run.plan import fmu_for
    from plant.model import build_model
    from plant.operating_point import OperatingPoint

    model = build_model(SUPER)
    op = OperatingPoint.at(model, speed_offset_rad_s=0.3)
    return str(fmu_for(SUPER, op, Path(cache)))


# ---- the CLI's answers ------------------------------------------------------------------------------
def test_replay_refuses_empty_and_foreign_files(tmp_path):
    """One line and exit 2 for every mode; --recover writes nothing, --plot makes no folder."""
    empty, foreign = tmp_path / "e.mcap", tmp_path / "f.mcap"
    empty.write_bytes(b"")
    foreign.write_text("not a log\n")
    for f in (empty, foreign):
        for mode in (["--info"], ["--recover", str(tmp_path / "r.mcap")], ["--plot", str(tmp_path / "p")]):
            r = cli("replay", str(f), *mode)
            assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, (mode, r.stderr)
    assert not (tmp_path / "r.mcap").exists() and not (tmp_path / "p").exists()


def test_sweep_refuses_a_misspelt_key(tmp_path):
    """Oracle: the documented [sweep] keys; the message lists them."""
    from cosim.sweep import SWEEP_KEYS, SweepError, load_sweep

    f = tmp_path / "s.toml"
    f.write_text("[sweep]\nduraton = 1.0\n[axes]\ngamma = [-8e13]\n")
    with pytest.raises(SweepError, match="duraton") as exc:
        load_sweep(f)
    assert all(k in str(exc.value) for k in SWEEP_KEYS)


def test_stability_without_instability_is_an_answer():
    """A bearing so short that nothing goes unstable in the scanned range: say so and name the range."""
    r = cli("stability", "--set", "bearing.length=1e-9", "--json", timeout=300)
    assert r.returncode == 0, r.stderr
    import json

    d = json.loads(r.stdout)
    assert d["instability"] is None and d["searched_rpm"][0] < d["searched_rpm"][1]


def test_realtime_with_deadlines_missed_says_so_and_more_than_1_percent_is_not_meaningful():
    """Oracle: the stated rule (docs/timing.md): any miss is a warning, more than 1 % makes the result not
    meaningful; lock-step has no deadlines."""
    from cosim.run.report import realtime_verdict

    ok, text = realtime_verdict("realtime", 51, 5000, 5000.0, 1)
    assert not ok and "not meaningful" in text and "51 of 5000" in text
    ok, text = realtime_verdict("realtime", 10, 5000, 5000.0, 2)
    assert ok and "10 of 5000" in text and "k - 2" in text and "not meaningful" not in text
    assert realtime_verdict("realtime", 0, 5000, 5000.0, 1) == (True, None)
    assert realtime_verdict("lockstep", 5000, 5000, 5000.0, 1) == (True, None)


def _relative_offset(cfg: RunConfig) -> np.ndarray:
    from plant.model import build_model

    return cfg.operating_point(build_model(load_scenario())).relative_offset_m[0]


def test_controlled_default_job_is_not_whip_after_1_or_2_s(tmp_path):
    """Done-when of the outcome test: the controlled default job (20 mm, +5 rpm) on its stable reference is
    not whip after 2 s (whirl: its growth slows) nor after its first second (the same record cut at 1 s,
    whose growth cannot yet be told from convergence on the attracting cycle)."""
    from cosim.run.executor import run_inprocess
    from cosim.run.summary import motion_summary

    cfg = replace(RunConfig(), name="two", duration_s=2.0, log_dir=tmp_path, plots=False)
    s, rec = run_inprocess(load_scenario(), cfg, keep_samples=True)
    assert s["outcome_kind"] == "whirl", (s["outcome"], s["outcome_reason"])
    ref = {"amplitude_rms_bearing1": s["reference_amplitude_rms_bearing1"], "stable": s["reference_stable"],
           "frequency_hz": s["reference_frequency_hz"]}
    first = rec.t <= 1.0
    one = motion_summary(rec.t[first], rec.relative1[:, first], _relative_offset(cfg), 9e-5, reference=ref)
    assert one["outcome_kind"] in ("whirl", "undetermined"), (one["outcome"], one["outcome_reason"])
    assert "inf" not in one["outcome_reason"]


@pytest.mark.parametrize(("offset_rpm", "start", "kind"), [(5.0, None, "whip"), (-5.0, 0.01, "decay")])
def test_uncontrolled_whip_is_whip_and_a_decaying_run_is_decay(tmp_path, offset_rpm, start, kind):
    """Oracle: linear stability of the 20 mm (sub-critical) rotor: past omega_w the uncontrolled rotor
    whips (growth ~ +0.04 1/s), below omega_w a start inside the unstable cycle decays, in 2 s."""
    from cosim.run.executor import run_inprocess

    cfg = replace(RunConfig(), name=kind, duration_s=2.0, law=RunConfig().law.with_gamma(0.0),
                  speed_offset_rpm=offset_rpm,
                  start_amplitude=start, log_dir=tmp_path, plots=False)
    s, _ = run_inprocess(load_scenario(), cfg)
    assert s["outcome_kind"] == kind, (s["outcome"], s["outcome_reason"])


def test_the_reference_order_does_not_depend_on_the_machine_speed(monkeypatch):
    """Oracle: determinism. A machine 1000x slower (every CPU-time reading 100 s later than the one
    before) reaches the same adaptive order and the same cycle as this one: the run starts on that
    cycle, so an emulated or loaded machine must not start elsewhere."""
    import itertools

    import cosim.run.reference as reference
    from plant.model import build_model
    from plant.operating_point import OperatingPoint, rpm_to_rad_s
    from plant.sampled_control import SampledActuator

    model = build_model(load_scenario())
    actuator = SampledActuator(5000.0, 0)

    def ref(op):
        return reference.reference_cycle(op, -8e13, order=None, actuator=actuator)

    fast = ref(OperatingPoint.at(model, speed_offset_rad_s=rpm_to_rad_s(5.0)))
    clock = itertools.count(0.0, 100.0)
    monkeypatch.setattr(reference.time, "process_time", lambda: next(clock))
    slow = ref(OperatingPoint.at(model, speed_offset_rad_s=rpm_to_rad_s(5.0)))
    assert slow.order == fast.order >= 15
    assert slow.cycle.amplitude_rms(0) == fast.cycle.amplitude_rms(0)
