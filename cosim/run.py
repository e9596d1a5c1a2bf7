"""One co-simulation run end to end, and the default rehearsal (whip uncontrolled, whirl controlled).

:func:`prepare_run` does everything before the loop once (model, operating point, reference,
start state, FMU), so :func:`run_cosim` (controller process over the bus) and
:func:`cosim.inprocess.run_inprocess` (controller core in this process) share it, and
:func:`summarize` is the summary of both.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, replace
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from cosim.config import RunConfig
from cosim.loop import LoopOptions, RunRecord, SlotMap
from cosim.master import RunError, attach_log, drain, git_revision, open_log, run_loop, versions
from cosim.messages import channels
from cosim.reference import Reference, reference_cycle
from cosim.summary import bearing_summaries, motion_summary
from cosim.tapbus import TapBus
from plant.model import RotorModel, build_model
from plant.operating_point import OperatingPoint, rad_s_to_rpm
from plant.scenario import Scenario

#: in real time, more deadline misses than this fraction of cycles make the result meaningless
REALTIME_MISS_LIMIT = 0.1

__all__ = ["RunConfig", "RunPlan", "fmu_for", "prepare_run", "rehearsal", "run_cosim", "summarize"]


def fmu_for(scenario: Scenario, op: OperatingPoint, cache_dir: Path) -> Path:
    """The plant FMU for this scenario at the operating point's speed, rebuilt only when missing or stale.

    Safe with any number of processes building the same FMU: each builds under a unique temporary
    name and renames it into place atomically (the last rename wins; all are identical).
    """
    from fmu_export.build import GENERATOR, build_fmu, shell_source

    speed = op.speed_rad_s
    key = hashlib.sha256(json.dumps({"scenario": scenario.to_dict(), "speed": round(speed, 9),
                                     "generator": GENERATOR}, sort_keys=True).encode()
                         + shell_source().read_bytes()).hexdigest()[:16]
    path = cache_dir / f"rotor-{key}.fmu"
    if not path.exists():
        cache_dir.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f"rotor-{key}.", suffix=".fmu", dir=cache_dir)
        os.close(fd)
        tmp = Path(tmp_name)
        try:
            build_fmu(scenario, tmp, speed_rad_s=speed)
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
    return path


@dataclass(frozen=True)
class RunPlan:
    """Everything a run needs before its loop, computed once."""

    scenario: Scenario
    model: RotorModel
    op: OperatingPoint
    reference: Reference
    start_state: np.ndarray
    start_description: str
    fmu_path: Path

    @property
    def r_e(self) -> np.ndarray:
        """Bearing 1's equilibrium relative displacement (y, z), m: the summary's amplitude centre."""
        return self.op.relative_offset_m[0]


def run_reference(op: OperatingPoint, cfg: RunConfig) -> Reference:
    """The run's reference: the CMR with the run's own ZOH + N-sample delay (unless cfg.reference_delay is off).

    Each actuator takes its bus slot's gamma (one value when they agree); the delay is slot 1's.
    """
    return reference_cycle(op, cfg.actuator_gamma(op.model.n_actuators), order=cfg.reference_order,
                           actuator=cfg.reference_actuator)


def prepare_run(scenario: Scenario, cfg: RunConfig, *, omega_w_rad_s: float | None = None,
                op: OperatingPoint | None = None, fmu_cache: Path | None = None) -> RunPlan:
    """Model, operating point, reference cycle, start state and FMU of a run (cfg validated first)."""
    from plant.transient import start_state_at

    cfg.validate()
    if op is None:
        model = build_model(scenario)
        op = cfg.operating_point(model, omega_w_rad_s)
    model = op.model
    SlotMap(model.n_bearings, model.actuator_bearings)  # more actuators than the bus's slots: ValueError
    ref = run_reference(op, cfg)
    if cfg.start_state is not None:
        w0, desc = np.asarray(cfg.start_state, dtype=float), "given state"
    else:
        amp = cfg.start_amplitude
        if amp is None:
            amp = ref.cycle.amplitude_rms(0) if ref.cycle is not None else 0.03
        if ref.cycle is not None and amp > 0.0:
            w0, desc = ref.start_state(amp), f"cycle at RMS {amp:.4g} c_r"
        else:
            w0, _ = start_state_at(op, "perturbed", amp, gamma=cfg.actuator_gamma(model.n_actuators))
            desc = f"perturbed at RMS {amp:.4g} c_r"
    fmu_path = fmu_for(scenario, op, fmu_cache or cfg.log_dir / ".fmu-cache")
    return RunPlan(scenario, model, op, ref, w0, desc, fmu_path)


def realtime_verdict(mode: str, misses: int, cycles: int, rate_hz: float) -> str | None:
    """The warning when a real-time run missed more than REALTIME_MISS_LIMIT of its deadlines (else None)."""
    if mode != "realtime" or not cycles or misses <= REALTIME_MISS_LIMIT * cycles:
        return None
    return (f"{misses} of {cycles} real-time deadlines missed: the controller did not run at {rate_hz:g} Hz, "
            "so this result is not meaningful (use --mode lockstep, or a lower rate)")


def _busy_poll(cfg: RunConfig) -> tuple[dict, dict[str, str] | None]:
    """Bus keyword arguments of the master and the controller's environment for ``cfg.busy_poll_us``.

    Only the embedded bus in lock-step spins: there both ends wait for each other every sample, and a
    sleeping process on a VM takes tens of microseconds to wake. A busy-poll set in the python-can config
    (``busy_poll_us``) or ``$ROTORBUS_BUSY_POLL_US`` takes precedence.
    """
    from buscontract.affinity import busy_poll_budget_us
    from buscontract.busconfig import resolve_bus_config
    from buscontract.rotorbus import ENV_BUSY_POLL

    try:
        config = resolve_bus_config(cfg.bus_interface, cfg.bus_channel)
    except Exception:  # noqa: BLE001 - open_bus reports a bad configuration with its reason
        return {}, None
    if cfg.mode != "lockstep" or config.get("interface") != "rotorbus" or "busy_poll_us" in config \
            or ENV_BUSY_POLL in os.environ:
        return {}, None
    us = busy_poll_budget_us(cfg.busy_poll_us, spinners=2)  # master and controller: 0 unless each has a CPU
    env = dict(os.environ)
    env[ENV_BUSY_POLL] = repr(us)
    return {"busy_poll_us": us}, env


def run_cosim(scenario: Scenario, cfg: RunConfig, *, omega_w_rad_s: float | None = None,
              plan: RunPlan | None = None) -> dict:
    """Run one co-simulation and return its summary (also written beside the log as JSON).

    ``omega_w_rad_s``: the scenario's instability speed when the caller already has it (skips the scan);
    ``plan``: a prepared run (e.g. the rehearsal's, shared by its two runs).
    """
    from buscontract.busconfig import open_bus, plan_run_bus
    from buscontract.endpoint import PlantLink, foreign_traffic_warning
    from controller.launch import ControllerOptions, ControllerProcess
    from cosim.plant_fmu import PlantFMU

    cfg.validate()
    t_setup = time.perf_counter()
    plan = plan or prepare_run(scenario, cfg, omega_w_rad_s=omega_w_rad_s)
    op, ref, model = plan.op, plan.reference, plan.model
    speed = op.speed_rad_s
    load = cfg.bus_load()
    warnings = cfg.bus_load_warnings()
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    if cfg.log_path is None:
        cfg.log_dir.mkdir(parents=True, exist_ok=True)
    log_path = cfg.log_path or cfg.log_dir / f"{stamp}-{cfg.name}.mcap"
    n = model.n_dof
    plant = PlantFMU(plan.fmu_path)
    try:
        plant.initialize(speed, plan.start_state[:n], plan.start_state[n:], gamma=0.0)
    except Exception:
        plant.close()
        raise
    r_e = plan.r_e
    metadata = {
        "run": {**{k: str(v) for k, v in asdict(cfg).items() if k not in ("faults", "start_state", "speed_rpm")},
                **{f"fault_{k}": str(v) for k, v in asdict(cfg.faults).items()},
                "name": cfg.name, "speed_rad_s": repr(speed), "speed_rpm": repr(rad_s_to_rpm(speed)),
                "instability_speed_rad_s": repr(op.omega_w_rad_s), "start": plan.start_description,
                "equilibrium_relative_y_m": repr(float(r_e[0])), "equilibrium_relative_z_m": repr(float(r_e[1])),
                "n_bearings": str(model.n_bearings), "n_actuators": str(model.n_actuators),
                "actuator_bearings": " ".join(str(b + 1) for b in model.actuator_bearings),
                "equilibrium_relative_m": " ".join(repr(float(v)) for v in op.relative_offset_m.ravel()),
                "radial_clearance_m": " ".join(repr(float(b.radial_clearance)) for b in model.layout.bearings),
                "git_revision": git_revision(), "fmu_guid": plant.guid, "fmu_path": str(plan.fmu_path)},
        "scenario": _flatten(scenario.to_dict()),
        "versions": versions(),
        "reference": ref.metadata(),
    }
    import buscontract

    dbc = (Path(buscontract.__file__).parent / "rotor.dbc").read_bytes()
    attachments = {"scenario.json": ("application/json", json.dumps(scenario.to_dict(), indent=2).encode()),
                   "rotor.dbc": ("text/plain", dbc)}
    setup_s = time.perf_counter() - t_setup
    bus_kwargs, ctrl_env = _busy_poll(cfg)
    try:
        bus_plan = plan_run_bus(cfg.bus_interface, cfg.bus_channel)  # a private channel unless one is named
        raw_bus = open_bus(bus_plan.interface, bus_plan.channel, **bus_kwargs)
    except Exception as exc:
        plant.close()
        raise RunError(f"cannot open the CAN bus: {exc}") from None
    tap = TapBus(raw_bus, on_frame=lambda msg, rx: None, faults=cfg.faults)
    link = PlantLink(tap, sample_rate=cfg.sample_rate_hz)
    if not bus_plan.private and (line := foreign_traffic_warning(link.listen(0.25))):
        print(f"rotor-cosim run: warning: {line}", file=sys.stderr)
        warnings.append(line)
    ctrl_opts = ControllerOptions(gamma=cfg.gamma, force_limit=cfg.force_limit_n, sample_rate=cfg.sample_rate_hz,
                                  delay_samples=cfg.delay_samples, gamma2=cfg.gamma2,
                                  force_limit2=cfg.force_limit2_n, delay_samples2=cfg.delay_samples2, mode=cfg.mode,
                                  watchdog_timeout=cfg.watchdog_timeout_s, bus_interface=bus_plan.interface,
                                  bus_channel=bus_plan.channel, session=link.session)
    controller = None if cfg.external_controller else ControllerProcess(ctrl_opts, env=ctrl_env)
    stats: dict = {}
    rec: RunRecord | None = None
    try:
        with open_log(log_path, metadata=metadata, attachments=attachments,
                      types=channels(model.n_bearings, model.n_actuators)) as log:
            frames = attach_log(log, tap, ref, f"speed_rad_s={speed!r} mode={cfg.mode} start={plan.start_description}")
            try:
                if controller is not None:
                    controller.start()
                try:
                    wait_for_controller(link, controller, cfg.controller_start_timeout_s, pair=cfg.external_controller)
                except KeyboardInterrupt:  # Ctrl-C before the loop (which handles it itself) still says so
                    log.write("/events", 0.0, 0.0, "interrupted", "SIGINT while waiting for the controller")
                    raise
                opts = LoopOptions(sample_rate_hz=cfg.sample_rate_hz, mode=cfg.mode,
                                   command_timeout_s=cfg.command_timeout_s,
                                   on_controller_failure=cfg.on_controller_failure, faults=cfg.faults)
                alive = None if controller is None else controller.alive
                rec = run_loop(plant, link, tap, alive, log, speed_rad_s=speed, duration_s=cfg.duration_s,
                               opts=opts, frames=frames,
                               progress=_progress_line(cfg) if cfg.progress else None)
            finally:
                if cfg.progress:
                    sys.stderr.write("\r\033[K")
                stats = _stop_controller(controller, log, frames) if controller is not None else {}
                with contextlib.suppress(Exception):  # a bus that failed during the run is reported by then
                    link.finish()  # PlantStatus STOP: an external controller ends its session
                drain(tap, frames)  # the controller's last status frame is logged too
    finally:
        plant.close()
        tap.shutdown()
    summary = summarize(plan, rec.trimmed(), cfg, stats, tap, log_path, setup_s)
    summary["fmu"] = {"path": str(plan.fmu_path), "guid": metadata["run"]["fmu_guid"]}
    summary["bus_load_percent"] = load.load * 100
    summary["bus"].update(link.bus_report(), spec=bus_plan.spec, private_channel=bus_plan.private)
    if link.foreign_frames and (line := foreign_traffic_warning(link.foreign_sessions)):
        warnings.append(f"during the run: {line}")
    summary["warnings"] = warnings + summary.get("warnings", [])
    files = [str(log_path)]
    if cfg.plots:
        from reports.case import case_label
        from reports.run_plots import plot_run

        case = case_label(bearing_length_m=model.bearing.length, speed_rad_s=speed, omega_w_rad_s=op.omega_w_rad_s,
                          gamma=cfg.gamma)
        summary["plots"] = plot_run(rec.trimmed(), ref, model.bearing.clearance, log_path.with_suffix(""), case=case,
                                    clearances=[b.radial_clearance for b in model.layout.bearings])
        files += summary["plots"]
    json_path = log_path.with_suffix(".json")
    summary["files"] = [*files, str(json_path)]
    json_path.write_text(json.dumps(summary, indent=2, default=float))
    return summary


def wait_for_controller(link, controller, timeout_s: float, pair: bool = False) -> None:
    """Wait for the controller's first status frame, following the child: if it exits, say why at once.

    ``controller`` None: an external controller, found by asking the bus for a free one (``pair``).
    """
    from buscontract.endpoint import ContractMismatchError

    deadline = time.monotonic() + timeout_s
    while True:
        proc = None if controller is None else controller.proc
        if proc is not None and proc.poll() is not None:
            try:
                _out, err = proc.communicate(timeout=2.0)
            except Exception:  # noqa: BLE001 - the reason is best effort; the exit code is certain
                err = b""
            lines = [ln.strip() for ln in (err or b"").decode(errors="replace").splitlines() if ln.strip()]
            why = lines[-1] if lines else "no message"
            raise RunError(f"the controller exited with code {proc.returncode} before it was ready: {why}")
        left = deadline - time.monotonic()
        if left <= 0:
            if controller is None:
                raise RunError(f"no free controller answered the pairing request within {timeout_s:g} s "
                               "(is it running on this bus and channel, unbound? raise --controller-start-timeout)")
            raise RunError(f"no ControllerStatus frame within {timeout_s:g} s although the controller process "
                           "runs (a slow target? raise --controller-start-timeout)")
        try:
            link.wait_for_controller(min(0.25, left), pair=pair)
            return
        except TimeoutError:
            continue
        except ContractMismatchError as exc:
            raise RunError(str(exc)) from None


def _progress_line(cfg: RunConfig):
    def show(k: int, n: int) -> None:
        sys.stderr.write(f"\r{cfg.name}: {100 * k / max(n, 1):3.0f} % ({k / cfg.sample_rate_hz:.1f} of "
                         f"{cfg.duration_s:g} s simulated)")
        sys.stderr.flush()

    return show


def _stop_controller(controller, log, frames) -> dict:
    """Stop the controller process and log its exit at the time of the newest logged message."""
    frames.flush()
    t = frames.t
    if controller.proc is None:
        return {}
    alive = controller.proc.poll() is None
    try:
        stats = controller.stop(timeout=10.0) if alive else {}
    except Exception as exc:  # noqa: BLE001 - a controller that hangs on SIGTERM is killed below
        stats = {"error": str(exc)}
    if controller.proc.poll() is None:
        controller.proc.kill()
        controller.proc.wait(timeout=10)
    code = controller.proc.returncode
    log.write("/events", t, t, "controller_exit", f"exit code {code}" + ("" if alive else " (died during the run)"))
    return stats


def _flatten(d: dict, prefix: str = "") -> dict[str, str]:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = repr(v)
    return out


def summarize(plan: RunPlan, rec: RunRecord, cfg: RunConfig, stats: dict, tap: TapBus | None,
              log_path: Path | None, setup_s: float) -> dict:
    """The run summary (figures from :func:`cosim.summary.motion_summary`, as replay computes them)."""
    op, ref = plan.op, plan.reference
    c = plan.model.bearing.clearance
    out: dict = {
        "name": cfg.name,
        "log_path": None if log_path is None else str(log_path),
        "speed_rad_s": op.speed_rad_s,
        "speed_offset_rpm": rad_s_to_rpm(op.speed_offset_rad_s),
        "gamma": cfg.gamma,
        "mode": cfg.mode,
        "sample_rate_hz": cfg.sample_rate_hz,
        "delay_samples": cfg.delay_samples,
        "force_limit_n": cfg.force_limit_n,
        "simulated_s": float(rec.t[-1]) if rec.n else 0.0,
        "end_reason": rec.end_reason,
        "end_detail": rec.end_detail,
    }
    m = motion_summary(rec.t, rec.relative1, plan.r_e, c, force=rec.force, contact=rec.end_reason == "contact",
                       reference=ref.summary_dict())
    out.update(m)
    model = plan.model
    clearances = [b.radial_clearance for b in model.layout.bearings]
    out["bearings"] = bearing_summaries(rec.t, rec.relative, plan.op.relative_offset_m, clearances)
    law = cfg.law_params()
    out["actuators"] = [{"slot": s + 1, "bearing": b + 1, "gamma": law.slot_gamma[s],
                         "force_limit_n": law.slot_force_limit[s], "delay_samples": law.slot_delay[s]}
                        for s, b in enumerate(model.actuator_bearings)]
    rc = ref.cycle
    out["reference_amplitude_rms_bearing1"] = rc.amplitude_rms(0) if rc else None
    out["reference_frequency_hz"] = rc.frequency_hz if rc else None
    out["reference_stable"] = rc.stable if rc else None
    out["reference_model"] = ref.model_description
    out["reference_includes_delay"] = ref.actuator is not None and ref.gamma != 0.0
    out["reference_order"] = ref.order
    out["reference_converged"] = ref.converged
    out["reference_error_rms_estimate"] = ref.error_rms
    out["reference_cpu_s"] = ref.seconds
    if m["amplitude_rms_bearing1"] is not None and rc:
        out["amplitude_difference_relative"] = m["amplitude_rms_bearing1"] / rc.amplitude_rms(0) - 1
        out["frequency_difference_hz"] = m["frequency_hz"] - rc.frequency_hz
    if rec.end_reason not in ("completed", "contact"):
        out["outcome"] = f"{rec.end_reason}: {m['outcome']}" if rec.end_reason == "sensor_out_of_range" \
            else rec.end_reason
        out["outcome_kind"] = "undetermined" if rec.end_reason != "sensor_out_of_range" else m["outcome_kind"]
    out["saturation_duty"] = float(np.mean(rec.saturated)) if rec.n else 0.0
    out["failsafe_samples"] = int(np.sum(rec.failsafe))
    cyc = rec.cycle_wall_s
    out["timing"] = {
        "cycles": rec.n,
        "wall_s": rec.wall_s,
        "setup_s": setup_s,
        "cycles_per_s": rec.n / rec.wall_s if rec.wall_s > 0 else 0.0,
        "realtime_factor": (float(rec.t[-1]) / rec.wall_s) if rec.n and rec.wall_s > 0 else 0.0,
        "cycle_median_us": float(np.median(cyc) * 1e6) if rec.n else 0.0,
        "cycle_p99_us": float(np.percentile(cyc, 99) * 1e6) if rec.n else 0.0,
        "fmu_median_us": float(np.median(rec.fmu_wall_s) * 1e6) if rec.n else 0.0,
        "bus_median_us": float(np.median(rec.bus_wall_s) * 1e6) if rec.n else 0.0,
        "log_median_us": float(np.median(rec.log_wall_s) * 1e6) if rec.n else 0.0,
        "deadline_misses": rec.deadline_misses,
    }
    out["result_meaningful"] = True
    out["warnings"] = []
    verdict = realtime_verdict(cfg.mode, rec.deadline_misses, rec.n, cfg.sample_rate_hz)
    if verdict is not None:
        out["result_meaningful"] = False
        out["warnings"].append(verdict)
        out["outcome"] = f"not meaningful ({out['outcome']})"
    if tap is not None:
        out["bus"] = {"frames_tx": tap.frames_tx, "frames_rx": tap.frames_rx,
                      "missed_commands": rec.missed_commands, "injected": tap.counts.to_dict()}
    out["controller"] = stats
    return out


def rehearsal(scenario: Scenario, base: RunConfig) -> list[dict]:
    """The default job: the same start, first uncontrolled (gamma = 0), then controlled (base.gamma).

    Both start on the CMR-predicted stable cycle of the controlled machine, so a newcomer sees at once
    that without the actuator the orbit grows (whip) and with it the orbit stays on its reference (whirl).
    One operating point serves both runs (one omega_w, one equilibrium, one reduction per gamma).
    """
    base.validate()
    op = base.operating_point(build_model(scenario))
    ref = run_reference(op, base)
    if ref.cycle is None:
        raise RunError(f"no predicted cycle for gamma = {base.gamma:g} at this speed: choose another gamma or speed")
    w0 = ref.start_state(ref.cycle.amplitude_rms(0))
    runs = []
    for name, cfg in (("uncontrolled", replace(base, gamma=0.0, gamma2=None)), ("controlled", base)):
        cfg = replace(cfg, name=name, start_state=tuple(w0))
        runs.append(run_cosim(scenario, cfg, plan=prepare_run(scenario, cfg, op=op)))
    return runs
