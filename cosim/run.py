"""One co-simulation run end to end, and the default rehearsal (whip uncontrolled, whirl controlled)."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from cosim.master import (
    LoopOptions,
    RunError,
    RunRecord,
    attach_log,
    drain,
    git_revision,
    open_log,
    run_loop,
    versions,
)
from cosim.reference import Reference, reference_cycle
from cosim.tapbus import FaultPlan, TapBus
from plant.linear import instability_speed
from plant.model import build_model
from plant.scenario import Scenario

RPM = 30.0 / np.pi


@dataclass(frozen=True)
class RunConfig:
    """Everything a run needs besides the scenario (SI units; rpm only in the speed offset)."""

    name: str = "run"
    speed_offset_rpm: float = 5.0
    speed_rpm: float | None = None  # absolute speed, overrides the offset
    duration_s: float = 20.0
    gamma: float = -8e13  # N/m^3, applied by the controller process
    force_limit_n: float = 1.0
    sample_rate_hz: float = 1000.0
    delay_samples: int = 0
    mode: str = "lockstep"
    start_amplitude: float | None = None  # RMS/c_r on the reference cycle; None: the reference's own
    start_state: tuple[float, ...] | None = None  # a full (x, v) state; overrides start_amplitude
    bus_interface: str | None = None  # None: python-can config, else the embedded rotorbus
    bus_channel: str | None = None
    busy_poll_us: float = 200.0  # lock-step on the embedded bus: spin this long before sleeping in recv
    log_dir: Path = Path("logs")
    log_path: Path | None = None
    faults: FaultPlan = field(default_factory=FaultPlan)
    on_controller_failure: str = "stop"
    watchdog_timeout_s: float | None = None
    external_controller: bool = False  # pair with a controller already on the bus instead of starting one
    controller_start_timeout_s: float = 120.0  # an emulated kernel needs ~30 s to start a Python controller
    command_timeout_s: float = 0.25
    reference_order: int = 11
    plots: bool = True

    def validate(self) -> None:
        checks = [
            ("duration_s", 0 < self.duration_s <= 3600, "(0, 3600] s"),
            ("sample_rate_hz", 10 <= self.sample_rate_hz <= 20000, "[10, 20000] Hz"),
            ("delay_samples", 0 <= self.delay_samples <= 64, "[0, 64]"),
            ("force_limit_n", 0 < self.force_limit_n <= 134.0, "(0, 134] N (the DBC's command range)"),
            ("mode", self.mode in ("lockstep", "realtime"), "lockstep or realtime"),
            ("on_controller_failure", self.on_controller_failure in ("stop", "open-loop"), "stop or open-loop"),
            ("command_timeout_s", 0 < self.command_timeout_s <= 10, "(0, 10] s"),
            ("busy_poll_us", 0 <= self.busy_poll_us <= 100_000, "[0, 100000] us"),
        ]
        for name, ok, allowed in checks:
            if not ok:
                raise ValueError(f"{name} = {getattr(self, name)!r} is outside its allowed range {allowed}")
        if self.start_amplitude is not None and not 0 <= self.start_amplitude < 0.9:
            raise ValueError(f"start_amplitude = {self.start_amplitude!r} must be in [0, 0.9) of c_r")


def fmu_for(scenario: Scenario, speed_rad_s: float, cache_dir: Path) -> Path:
    """The plant FMU for this scenario and speed, rebuilt only when missing or stale."""
    from fmu_export.build import GENERATOR, build_fmu, shell_source

    key = hashlib.sha256(json.dumps({"scenario": scenario.to_dict(), "speed": round(speed_rad_s, 9),
                                     "generator": GENERATOR}, sort_keys=True).encode()
                         + shell_source().read_bytes()).hexdigest()[:16]
    path = cache_dir / f"rotor-{key}.fmu"
    if not path.exists():
        cache_dir.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.fmu")
        build_fmu(scenario, tmp, speed_rad_s=speed_rad_s)
        tmp.replace(path)
    return path


def _start_state(model, speed: float, cfg: RunConfig, ref: Reference) -> tuple[np.ndarray, str]:
    from plant.transient import start_state

    if cfg.start_state is not None:
        return np.asarray(cfg.start_state, dtype=float), "given state"
    amp = cfg.start_amplitude
    if amp is None:
        amp = ref.cycle.amplitude_rms(0) if ref.cycle is not None else 0.03
    kind = "cycle" if ref.cycle is not None else "perturbed"
    w0, _ = start_state(model, speed, kind, amp, gamma=cfg.gamma, order=cfg.reference_order)
    return w0, f"{kind} at RMS {amp:.4g} c_r"


def _busy_poll(cfg: RunConfig) -> tuple[dict, dict[str, str] | None]:
    """Bus keyword arguments of the master and the controller's environment for ``cfg.busy_poll_us``.

    Only the embedded bus in lock-step spins: there both ends wait for each other every sample, and a
    sleeping process on a VM takes tens of microseconds to wake. A busy-poll set in the python-can config
    (``busy_poll_us``) or ``$ROTORBUS_BUSY_POLL_US`` takes precedence.
    """
    from buscontract.busconfig import resolve_bus_config
    from buscontract.hubbus import ENV_BUSY_POLL

    try:
        config = resolve_bus_config(cfg.bus_interface, cfg.bus_channel)
    except Exception:  # noqa: BLE001 - open_bus reports a bad configuration with its reason
        return {}, None
    if cfg.mode != "lockstep" or config.get("interface") != "rotorbus" or "busy_poll_us" in config \
            or ENV_BUSY_POLL in os.environ:
        return {}, None
    env = dict(os.environ)
    env[ENV_BUSY_POLL] = repr(cfg.busy_poll_us)
    return {"busy_poll_us": cfg.busy_poll_us}, env


def run_cosim(scenario: Scenario, cfg: RunConfig, *, omega_w_rad_s: float | None = None) -> dict:
    """Run one co-simulation and return its summary (also written beside the log as JSON).

    ``omega_w_rad_s``: the scenario's instability speed when the caller already has it (skips the scan).
    """
    from buscontract.busconfig import open_bus, plan_run_bus
    from buscontract.endpoint import ContractMismatchError, ControllerExitedError, PlantLink, foreign_traffic_warning
    from buscontract.wiretime import BusLoadWarning, BusTiming, check_contract
    from controller.launch import ControllerOptions, ControllerProcess
    from cosim.plant_fmu import PlantFMU

    cfg.validate()
    t_setup = time.perf_counter()
    model = build_model(scenario)
    omega_w = instability_speed(model).speed_rad_s if omega_w_rad_s is None else float(omega_w_rad_s)
    speed = cfg.speed_rpm / RPM if cfg.speed_rpm is not None else omega_w + cfg.speed_offset_rpm / RPM
    warnings: list[str] = []
    try:
        import warnings as _w

        with _w.catch_warnings(record=True) as caught:
            _w.simplefilter("always", BusLoadWarning)
            load = check_contract(cfg.sample_rate_hz, BusTiming(1e6, 8e6))
        warnings += [str(c.message) for c in caught]
    except Exception as exc:  # BusOverloadError: the plan cannot run on the wire
        raise RunError(str(exc)) from None
    ref = reference_cycle(model, speed, cfg.gamma, order=cfg.reference_order)
    w0, start_desc = _start_state(model, speed, cfg, ref)
    fmu_path = fmu_for(scenario, speed, cfg.log_dir / ".fmu-cache")
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    log_path = cfg.log_path or cfg.log_dir / f"{stamp}-{cfg.name}.mcap"
    n = model.n_dof
    plant = PlantFMU(fmu_path)
    try:
        plant.initialize(speed, w0[:n], w0[n:], gamma=0.0)
    except Exception:
        plant.close()
        raise
    metadata = {
        "run": {**{k: str(v) for k, v in asdict(cfg).items() if k not in ("faults", "start_state", "speed_rpm")},
                **{f"fault_{k}": str(v) for k, v in asdict(cfg.faults).items()},
                "name": cfg.name, "speed_rad_s": repr(speed), "speed_rpm": repr(speed * RPM),
                "instability_speed_rad_s": repr(omega_w), "start": start_desc, "git_revision": git_revision(),
                "fmu_guid": plant.guid, "fmu_path": str(fmu_path)},
        "scenario": _flatten(scenario.to_dict()),
        "versions": versions(),
        "reference": {k: str(v) for k, v in (ref.cycle.to_dict() if ref.cycle else {"cycle": "none"}).items()},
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
                                  delay_samples=cfg.delay_samples, mode=cfg.mode,
                                  watchdog_timeout=cfg.watchdog_timeout_s, bus_interface=bus_plan.interface,
                                  bus_channel=bus_plan.channel, session=link.session)
    controller = None if cfg.external_controller else ControllerProcess(ctrl_opts, env=ctrl_env)
    stats: dict = {}
    rec: RunRecord | None = None
    try:
        with open_log(log_path, metadata=metadata, attachments=attachments) as log:
            frames = attach_log(log, tap, ref, f"speed_rad_s={speed!r} mode={cfg.mode} start={start_desc}")
            try:
                if controller is not None:
                    controller.start()
                try:
                    link.wait_for_controller(cfg.controller_start_timeout_s, pair=cfg.external_controller,
                                             alive=None if controller is None else controller.alive)
                except (TimeoutError, ControllerExitedError, ContractMismatchError) as exc:
                    raise RunError(_start_failure(exc, controller)) from None
                opts = LoopOptions(sample_rate_hz=cfg.sample_rate_hz, mode=cfg.mode,
                                   command_timeout_s=cfg.command_timeout_s,
                                   on_controller_failure=cfg.on_controller_failure, faults=cfg.faults)
                rec = run_loop(plant, link, tap, None if controller is None else controller.alive, log,
                               speed_rad_s=speed, duration_s=cfg.duration_s, opts=opts, frames=frames)
            finally:
                stats = _stop_controller(controller, log, frames) if controller is not None else {}
                with contextlib.suppress(Exception):  # a bus that failed during the run is reported by then
                    link.finish()  # PlantStatus STOP: an external controller ends its session
                drain(tap, frames)  # the controller's last status frame is logged too
    finally:
        plant.close()
        tap.shutdown()
    summary = summarize(model, rec.trimmed(), ref, speed, omega_w, cfg, stats, tap, log_path, setup_s)
    summary["fmu"] = {"path": str(fmu_path), "guid": metadata["run"]["fmu_guid"]}
    summary["bus_load_percent"] = load.load * 100
    summary["bus"].update(link.bus_report(), spec=bus_plan.spec, private_channel=bus_plan.private)
    if link.foreign_frames and (line := foreign_traffic_warning(link.foreign_sessions)):
        warnings.append(f"during the run: {line}")
    summary["warnings"] = warnings
    if cfg.plots:
        from reports.run_plots import plot_run

        summary["plots"] = plot_run(rec.trimmed(), ref, model.bearing.clearance, log_path.with_suffix(""))
    log_path.with_suffix(".json").write_text(json.dumps(summary, indent=2, default=float))
    return summary


def _start_failure(exc: Exception, controller) -> str:
    """One line: why the controller did not answer, with its own last words when it exited."""
    if controller is not None and controller.proc is not None and controller.proc.poll() is not None:
        err = _available(controller.proc.stderr).decode(errors="replace").strip().splitlines()
        return f"the controller exited with code {controller.proc.returncode}" + (f": {err[-1]}" if err else "")
    return str(exc)


def _available(stream) -> bytes:
    """What a child's pipe holds now, without waiting for an end of file a grandchild may hold back."""
    if stream is None:
        return b""
    os.set_blocking(stream.fileno(), False)
    try:
        return stream.read() or b""
    except OSError:
        return b""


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


def summarize(model, rec: RunRecord, ref: Reference, speed: float, omega_w: float, cfg: RunConfig, stats: dict,
              tap: TapBus | None, log_path: Path | None, setup_s: float) -> dict:
    from plant.equilibrium import solve_equilibrium
    from plant.transient import measure_cycle

    c = model.bearing.clearance
    eq = solve_equilibrium(model, speed)
    r_e = np.array(eq.bearings[0].journal_displacement_m)
    out: dict = {
        "name": cfg.name,
        "log_path": None if log_path is None else str(log_path),
        "speed_rad_s": speed,
        "speed_offset_rpm": (speed - omega_w) * RPM,
        "gamma": cfg.gamma,
        "mode": cfg.mode,
        "sample_rate_hz": cfg.sample_rate_hz,
        "delay_samples": cfg.delay_samples,
        "force_limit_n": cfg.force_limit_n,
        "simulated_s": float(rec.t[-1]) if rec.n else 0.0,
        "end_reason": rec.end_reason,
        "end_detail": rec.end_detail,
    }
    steady = None
    if rec.n > 10:
        try:
            steady = measure_cycle(rec.t, rec.relative1, r_e, c)
        except ValueError:
            steady = None
    out["amplitude_rms_bearing1"] = steady.amplitude_rms_bearing1 if steady else None
    out["frequency_hz"] = steady.frequency_hz if steady else None
    out["growth_rate_per_s"] = steady.growth_rate_per_s if steady else None
    out["eccentricity_max_bearing1"] = float(np.max(np.hypot(*rec.relative1)) / c) if rec.n else None
    rc = ref.cycle
    out["reference_amplitude_rms_bearing1"] = rc.amplitude_rms(0) if rc else None
    out["reference_frequency_hz"] = rc.frequency_hz if rc else None
    out["reference_stable"] = rc.stable if rc else None
    if steady and rc:
        out["amplitude_difference_relative"] = steady.amplitude_rms_bearing1 / rc.amplitude_rms(0) - 1
        out["frequency_difference_hz"] = steady.frequency_hz - rc.frequency_hz
    out["outcome"] = _outcome(rec, steady)
    f = rec.force
    out["control_force_peak_n"] = float(np.max(np.abs(f))) if rec.n else 0.0
    out["control_force_rms_n"] = float(np.sqrt(np.mean(f * f))) if rec.n else 0.0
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
    if tap is not None:
        out["bus"] = {"frames_tx": tap.frames_tx, "frames_rx": tap.frames_rx,
                      "missed_commands": rec.missed_commands, "injected": tap.counts.to_dict()}
    out["controller"] = stats
    return out


def _outcome(rec: RunRecord, steady) -> str:
    if rec.end_reason == "contact":
        return "contact (whip)"
    if rec.end_reason != "completed":
        return rec.end_reason
    if steady is None:
        return "undetermined"
    g = steady.growth_rate_per_s
    if steady.amplitude_rms_bearing1 < 1e-4 or g < -2e-3:
        return "decay"
    if g > 2e-3:
        return "growing (whip)"
    return "limit cycle (whirl)"


def rehearsal(scenario: Scenario, base: RunConfig) -> list[dict]:
    """The default job: the same start, first uncontrolled (gamma = 0), then controlled (base.gamma).

    Both start on the CMR-predicted stable cycle of the controlled machine, so a newcomer sees at once
    that without the actuator the orbit grows (whip) and with it the orbit stays on its reference (whirl).
    """
    from dataclasses import replace

    from plant.transient import start_state

    model = build_model(scenario)
    omega_w = instability_speed(model).speed_rad_s
    speed = base.speed_rpm / RPM if base.speed_rpm is not None else omega_w + base.speed_offset_rpm / RPM
    ref = reference_cycle(model, speed, base.gamma, order=base.reference_order)
    if ref.cycle is None:
        raise RunError(f"no predicted cycle for gamma = {base.gamma:g} at this speed: choose another gamma or speed")
    w0, _ = start_state(model, speed, "cycle", ref.cycle.amplitude_rms(0), gamma=base.gamma, order=base.reference_order)
    runs = []
    for name, gamma in (("uncontrolled", 0.0), ("controlled", base.gamma)):
        runs.append(run_cosim(scenario, replace(base, name=name, gamma=gamma, start_state=tuple(w0)),
                              omega_w_rad_s=omega_w))
    return runs
