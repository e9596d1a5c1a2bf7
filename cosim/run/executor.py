"""One co-simulation run end to end over the bus, and the default rehearsal (whip uncontrolled, whirl controlled).

:func:`cosim.run.plan.prepare_run` does everything before the loop once (model, operating point,
reference, start state, FMU), so :func:`run_cosim` (controller process over the bus) and
:func:`cosim.run.inprocess.run_inprocess` (controller core in this process) share it, and
:func:`cosim.run.report.summarize` is the summary of both.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, replace
from datetime import UTC, datetime
from pathlib import Path

from cosim.errors import RunError
from cosim.log.frames import FrameLog, attach_log
from cosim.log.schemas import channels
from cosim.log.writer import RunLog, open_log
from cosim.run.exchange import BusExchange
from cosim.run.loop import LoopOptions, RunRecord, run_lockstep
from cosim.run.plan import RunPlan, prepare_run, run_reference
from cosim.run.provenance import git_revision, versions
from cosim.run.reference import reference_message
from cosim.run.report import summarize
from cosim.run.setup import RunConfig
from cosim.run.tapbus import TapBus
from plant.model import build_model
from plant.operating_point import rad_s_to_rpm
from plant.scenario import Scenario

__all__ = ["drain", "rehearsal", "run_cosim", "run_loop", "wait_for_controller"]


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


#: draws a run's figures: (summary, record, plan, log_path) -> the files written (the commands pass reports/' own)
Figures = Callable[[dict, RunRecord, RunPlan, Path], list[str]]


def run_cosim(scenario: Scenario, cfg: RunConfig, *, omega_w_rad_s: float | None = None,
              plan: RunPlan | None = None, figures: Figures | None = None) -> dict:
    """Run one co-simulation and return its summary (also written beside the log as JSON).

    ``omega_w_rad_s``: the scenario's instability speed when the caller already has it (skips the scan);
    ``plan``: a prepared run (e.g. the rehearsal's, shared by its two runs); ``figures``: draws the run's
    figures when ``cfg.plots`` (this room draws none itself).
    """
    from buscontract.busconfig import open_bus, plan_run_bus
    from buscontract.endpoint import PlantLink, foreign_traffic_warning
    from controller.launch import ControllerOptions, ControllerProcess
    from cosim.run.plant_fmu import PlantFMU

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
            frames = attach_log(log, tap, reference_message(ref),
                                f"speed_rad_s={speed!r} mode={cfg.mode} start={plan.start_description}")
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
    if cfg.plots and figures is not None:
        summary["plots"] = figures(summary, rec.trimmed(), plan, log_path)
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


def rehearsal(scenario: Scenario, base: RunConfig, figures: Figures | None = None) -> list[dict]:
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
        runs.append(run_cosim(scenario, cfg, plan=prepare_run(scenario, cfg, op=op), figures=figures))
    return runs


def drain(tap: TapBus, frames: FrameLog | None = None, quiet_s: float = 0.2, max_s: float = 2.0,
          clock=time.monotonic) -> int:
    """Receive (and so log) what is still on the bus until it is quiet for ``quiet_s``, for ``max_s`` at most.

    The bound matters on a shared bus: another node sending more often than ``quiet_s`` would
    otherwise hold the end of the run forever.
    """
    n = 0
    deadline = clock() + max_s
    try:
        while (left := deadline - clock()) > 0 and tap.recv(min(quiet_s, left)) is not None:
            n += 1
    finally:
        if frames is not None:
            frames.flush()
    return n


def run_loop(plant, link, tap: TapBus, controller_alive, log: RunLog, *, speed_rad_s: float,
             duration_s: float, opts: LoopOptions, frames: FrameLog, progress=None) -> RunRecord:
    """Step plant and controller over the bus for ``duration_s``; returns the in-memory record.

    ``controller_alive()`` tells whether the controller process still runs (None: not ours to watch).
    """
    exchange = BusExchange(link, mode=opts.mode, command_timeout_s=opts.command_timeout_s,
                           controller_alive=controller_alive)
    return run_lockstep(plant, exchange, log, speed_rad_s=speed_rad_s, duration_s=duration_s, opts=opts,
                        frames=frames, progress=progress)
