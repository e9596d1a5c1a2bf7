"""The one executor: set-up -> exchange -> loop -> summary, for a run, a sweep point and the rehearsal.

:func:`execute` takes a scenario and a :class:`cosim.run.setup.RunConfig` and runs

1. the set-up (:func:`cosim.run.plan.prepare_run`: operating point, reference, start state, FMU; skipped
   when a plan is given),
2. the exchange with the controller, one of :data:`CONTROLLERS`: ``process`` (the built-in controller as a
   separate process over the bus), ``external`` (a controller already on the bus, paired by request) or
   ``inprocess`` (the controller core in this process, every value through the DBC codec),
3. the one lock-step loop (:func:`cosim.run.loop.run_lockstep`), writing the MCAP log as it goes,
4. the summary (:func:`cosim.run.report.summarize`), written beside the log as JSON.

Replay's controller re-drive uses the same loop and in-process exchange with the log as the plant
(:func:`cosim.replay.replay_controller`).
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from pathlib import Path

from cosim.errors import RunError
from cosim.log.schemas import channels
from cosim.log.writer import open_log
from cosim.run.bus_session import BusSession
from cosim.run.digest import RunDigest
from cosim.run.exchange import InProcessExchange
from cosim.run.loop import LoopOptions, RunRecord, run_lockstep
from cosim.run.metadata import run_attachments, run_metadata
from cosim.run.plan import RunPlan, prepare_run, run_reference
from cosim.run.reference import reference_message
from cosim.run.report import summarize
from cosim.run.setup import RunConfig
from plant.model import build_model
from plant.scenario import Scenario

__all__ = ["CONTROLLERS", "RunResult", "execute", "rehearsal", "run_cosim", "run_inprocess"]

CONTROLLERS = ("process", "external", "inprocess")

#: draws a run's figures: (summary, record, plan, log_path) -> the files written (the commands pass reports/' own)
Figures = Callable[[dict, RunRecord, RunPlan, Path], list[str]]


@dataclass
class RunResult:
    """What :func:`execute` returns: the summary (the JSON), the loop's record, the plan it ran."""

    summary: dict
    record: RunRecord
    plan: RunPlan


def _log_path(cfg: RunConfig) -> Path:
    if cfg.log_path is not None:
        return Path(cfg.log_path)
    cfg.log_dir.mkdir(parents=True, exist_ok=True)
    return cfg.log_dir / f"{datetime.now(UTC).strftime('%Y%m%dT%H%M%SZ')}-{cfg.name}.mcap"


def _progress_line(cfg: RunConfig):
    def show(k: int, n: int) -> None:
        sys.stderr.write(f"\r{cfg.name}: {100 * k / max(n, 1):3.0f} % ({k / cfg.sample_rate_hz:.1f} of "
                         f"{cfg.duration_s:g} s simulated)")
        sys.stderr.flush()

    return show


def execute(scenario: Scenario, cfg: RunConfig, *, controller: str | None = None, plan: RunPlan | None = None,
            omega_w_rad_s: float | None = None, log: bool = True, fmu_cache: Path | None = None,
            figures: Figures | None = None, keep_samples: bool = False) -> RunResult:
    """Run one co-simulation: set-up, exchange, loop, summary (module docstring).

    ``controller``: one of :data:`CONTROLLERS` (default: ``external`` when ``cfg.external_controller``, else
    ``process``); ``plan``: a prepared run (the rehearsal's two runs share one operating point);
    ``omega_w_rad_s``: the scenario's instability speed when the caller has it (skips the scan); ``log``: write
    the MCAP log and the JSON summary beside it; ``figures``: draws the run's figures when ``cfg.plots``;
    ``keep_samples``: keep every sample in memory too (``RunResult.record.samples``; the summary needs only the
    run's digest, whose memory does not grow with the duration).
    """
    from cosim.run.plant_fmu import PlantFMU

    controller = controller or ("external" if cfg.external_controller else "process")
    if controller not in CONTROLLERS:
        raise ValueError(f"controller = {controller!r} must be one of {', '.join(CONTROLLERS)}")
    if controller == "inprocess" and cfg.mode != "lockstep":
        raise ValueError("the in-process controller runs in lock-step only (mode = 'lockstep')")
    t_setup = time.perf_counter()
    plan = plan or prepare_run(scenario, cfg, omega_w_rad_s=omega_w_rad_s, fmu_cache=fmu_cache)
    op, model = plan.op, plan.model
    log_path = _log_path(cfg) if log else None
    n = model.n_dof
    plant = PlantFMU(plan.fmu_path, instance_name="plant" if controller != "inprocess" else "sweep")
    opts = LoopOptions(sample_rate_hz=cfg.sample_rate_hz, mode=cfg.mode, command_timeout_s=cfg.command_timeout_s,
                       on_controller_failure=cfg.on_controller_failure, faults=cfg.faults,
                       handle_signals=controller != "inprocess", latency_budget_samples=cfg.latency_budget_samples,
                       keep_samples=keep_samples, law=None if controller == "inprocess" else cfg.law,
                       pause_gc=controller != "inprocess")
    digest = RunDigest(model.n_bearings, op.relative_offset_m, [b.radial_clearance for b in model.layout.bearings])
    session: BusSession | None = None
    with contextlib.ExitStack() as stack:
        stack.callback(plant.close)
        plant.initialize(op.speed_rad_s, plan.start_state[:n], plan.start_state[n:], gamma=0.0)
        runlog = None
        if log_path is not None:
            runlog = stack.enter_context(open_log(log_path, metadata=run_metadata(scenario, cfg, plan, plant.guid),
                                                  attachments=run_attachments(scenario),
                                                  types=channels(model.n_bearings, model.n_actuators)))
        detail = f"speed_rad_s={op.speed_rad_s!r} mode={cfg.mode} start={plan.start_description}"
        setup_s = time.perf_counter() - t_setup
        if controller == "inprocess":
            exchange, frames = InProcessExchange(cfg.law), None
            if runlog is not None:
                runlog.started("/events", 0.0, 0.0, "run_started", detail)
                runlog.write("/reference", 0.0, *reference_message(plan.reference))
        else:
            session = stack.enter_context(BusSession(cfg, runlog, reference_message(plan.reference), detail))
            exchange, frames = session.exchange, session.frames
        try:
            rec = run_lockstep(plant, exchange, runlog, speed_rad_s=op.speed_rad_s, duration_s=cfg.duration_s,
                               opts=opts, frames=frames, progress=_progress_line(cfg) if cfg.progress else None,
                               digest=digest)
        finally:
            if cfg.progress:
                sys.stderr.write("\r\033[K")
    rec = rec.trimmed()
    summary = summarize(plan, rec, cfg, session.stats if session else {},
                        session.report(rec.missed_commands) if session else None, log_path, setup_s)
    summary["fmu"] = {"path": str(plan.fmu_path), "guid": plant.guid}
    summary["bus_load_percent"] = cfg.bus_load().load * 100
    summary["warnings"] = [*cfg.bus_load_warnings(), *(session.warnings if session else []), *summary["warnings"]]
    if controller == "inprocess":
        summary["controller_mode"] = "in-process"
    else:
        summary["scheduling"] = sched = session.scheduling()
        t = summary["timing"]
        if cfg.mode == "realtime" and (t["deadline_misses"] or t["master_overruns"]) and \
                sched["kernel_preemption"] in ("none", "voluntary"):
            summary["warnings"].append(
                f"this kernel's preemption model is '{sched['kernel_preemption']}': a real-time task that wakes waits "
                "until the process on its CPU leaves the kernel, so misses here may be the machine's (a HIL machine "
                "runs PREEMPT_RT or preempt=full; docs/timing.md)")
    if log_path is not None:
        files = [str(log_path)]
        if cfg.plots and figures is not None:
            summary["plots"] = figures(summary, rec, plan, log_path)
            files += summary["plots"]
        json_path = log_path.with_suffix(".json")
        summary["files"] = [*files, str(json_path)]
        json_path.write_text(json.dumps(summary, indent=2, default=float))
    return RunResult(summary, rec, plan)


def run_cosim(scenario: Scenario, cfg: RunConfig, *, omega_w_rad_s: float | None = None,
              plan: RunPlan | None = None, figures: Figures | None = None) -> dict:
    """One run with the controller over the bus (a process, or external); returns its summary."""
    return execute(scenario, cfg, plan=plan, omega_w_rad_s=omega_w_rad_s, figures=figures).summary


def run_inprocess(scenario: Scenario, cfg: RunConfig, *, fmu_cache: str | None = None,
                  omega_w_rad_s: float | None = None, keep_samples: bool = False) -> tuple[dict, RunRecord]:
    """One lock-step run with the controller core in this process and no log (sweeps); (summary, record).

    The same controller code and the same DBC quantization as the process over the bus, bit for bit
    (tests/test_sweep.py shows it).
    """
    r = execute(scenario, cfg, controller="inprocess", omega_w_rad_s=omega_w_rad_s, log=False,
                fmu_cache=Path(fmu_cache) if fmu_cache else None, keep_samples=keep_samples)
    return r.summary, r.record


def rehearsal(scenario: Scenario, base: RunConfig, figures: Figures | None = None) -> list[dict]:
    """The default job: the same start, first uncontrolled (gamma = 0), then controlled (base's law).

    Both start on the CMR-predicted stable cycle of the controlled machine, so a newcomer sees at once
    that without the actuator the orbit grows (whip) and with it the orbit stays on its reference (whirl).
    One operating point serves both runs (one omega_w, one equilibrium, one reduction per gamma).
    """
    op = base.operating_point(build_model(scenario))
    ref = run_reference(op, base)
    if ref.cycle is None:
        raise RunError(f"no predicted cycle for gamma = {base.law.slots[0].gamma:g} at this speed: choose another "
                       "gamma or speed")
    w0 = ref.start_state(ref.cycle.amplitude_rms(0))
    runs = []
    for name, cfg in (("uncontrolled", replace(base, law=base.law.with_gamma(0.0))), ("controlled", base)):
        cfg = replace(cfg, name=name, start_state=tuple(w0))
        runs.append(run_cosim(scenario, cfg, plan=prepare_run(scenario, cfg, op=op), figures=figures))
    return runs
