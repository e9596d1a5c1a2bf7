"""Co-simulation run: FMU plant + controller over CAN, MCAP log, CMR reference.

``--rehearsal`` (and ``run`` with no option that shapes the run) rehearses the default job: the
L_b = 20 mm rotor 5 rpm past omega_w, first uncontrolled (whip), then with gamma = -8e13 N/m^3
(whirl), both started on the predicted cycle. gamma: see :mod:`cosim.run.setup`.
"""

from __future__ import annotations

import argparse
from dataclasses import fields, replace
from pathlib import Path

from controller.law import LAW_OPTIONS
from cosim.cli import add_scenario_arguments, emit_json, progress_wanted, scenario_from_args
from cosim.errors import UserError
from cosim.run.setup import LawRequest, RunConfig, law_for_scenario

D = {f.name: f.default for f in fields(RunConfig)}
LAW = D["law"].slots[0]
#: run's law options: the law's own (controller.law.LAW_OPTIONS) that apply to every actuator at once
RUN_LAW_OPTIONS = tuple(o for o in LAW_OPTIONS if o.slot != 1)

# options that shape the run (a run with none of them is the rehearsal); output options are not among them
SHAPING = ("speed_offset_rpm", "speed_rpm", "duration", *(o.dest for o in RUN_LAW_OPTIONS), "mode", "latency_budget",
           "rt_priority", "bus", "busy_poll_us", "log", "start_amplitude", "on_controller_failure", "fault_drop",
           "fault_duplicate", "fault_corrupt", "fault_delay", "fault_delay_s", "fault_seed", "controller_start_timeout",
           "command_timeout", "external_controller", "scenario")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_scenario_arguments(p)
    p.add_argument("--rehearsal", action="store_true",
                   help="the default job: uncontrolled then controlled (also what `run` alone does)")
    sp = p.add_mutually_exclusive_group()
    sp.add_argument("--speed-offset-rpm", type=float, help=f"speed relative to omega_w, rpm (default "
                    f"{D['speed_offset_rpm']:g})")
    sp.add_argument("--speed-rpm", type=float, help="absolute speed, rpm")
    p.add_argument("--duration", type=float, help=f"simulated time per run, s (default {D['duration_s']:g})")
    for opt in RUN_LAW_OPTIONS:  # the law's own option table (controller.law), for every actuator at once
        default = D["law"].sample_rate_hz if opt.slot is None else getattr(LAW, opt.field)
        extra = "; same as --set control.gamma=..., 0 = uncontrolled" if opt.field == "gamma" else ""
        kind = int if opt.field == "delay_samples" else float
        p.add_argument(opt.flag, dest=opt.dest, metavar=opt.metavar, type=kind,
                       help=f"{opt.help} (every actuator; default: each actuator's own, else {default:g}){extra}")
    p.add_argument("--no-delay-in-reference", action="store_true",
                   help="compare with the continuous-actuator CMR cycle instead of the default reference, which "
                   "includes the controller's zero-order hold and --delay-samples delay at --sample-rate")
    p.add_argument("--no-exact-reference", action="store_true",
                   help="where the series is out of its depth (no valid, converged or unsaturated cycle at this "
                   "speed), do not compute the full model's orbit by collocation: faster set-up, but the verdict "
                   "then has no reference there (whip only at the wall)")
    p.add_argument("--mode", choices=["lockstep", "realtime"], help=f"default {D['mode']}")
    p.add_argument("--rt-priority", type=int, metavar="P",
                   help="SCHED_FIFO priority of the master and the controller where the OS grants it (0: off; "
                        "default 10 in real time, off in lock-step); the summary says what was granted")
    p.add_argument("--latency-budget", type=int, metavar="L",
                   help="real time: the command answering sample k takes effect at sample k + L, a later one is a "
                        f"deadline miss (whole samples, default {D['latency_budget_samples']}; docs/timing.md)")
    p.add_argument("--bus", metavar="INTERFACE[:CHANNEL]",
                   help="python-can bus, e.g. socketcan:vcan0 (default: python-can config, else rotorbus)")
    p.add_argument("--busy-poll-us", type=float,
                   help="lock-step on the embedded bus: spin this long before sleeping in a receive, us "
                        f"(default {D['busy_poll_us']:g}; 0 = always sleep)")
    p.add_argument("--controller-start-timeout", type=float, metavar="S",
                   help=f"wait this long for the controller's first status frame, s (default "
                        f"{D['controller_start_timeout_s']:g})")
    p.add_argument("--log", metavar="PATH", help="MCAP log path in an existing folder "
                   "(default logs/<timestamp>-<name>.mcap)")
    p.add_argument("--start-amplitude", type=float, help="start on the CMR cycle at this RMS/c_r")
    p.add_argument("--on-controller-failure", choices=["stop", "open-loop"], help="default stop")
    p.add_argument("--command-timeout", type=float, metavar="S",
                   help=f"lock-step: wait this long for each command before holding the last force, s "
                        f"(default {D['command_timeout_s']:g})")
    p.add_argument("--external-controller", action="store_true", default=None,
                   help="start no controller: pair with one already listening on the bus (HIL pattern)")
    p.add_argument("--fault-drop", type=float, help="probability a frame is dropped")
    p.add_argument("--fault-duplicate", type=float, help="probability a frame is sent twice")
    p.add_argument("--fault-corrupt", type=float, help="probability a frame gets a flipped bit")
    p.add_argument("--fault-delay", type=float, help="probability a frame is delayed")
    p.add_argument("--fault-delay-s", type=float, help="delay of a delayed frame, s (default 0.002)")
    p.add_argument("--fault-seed", type=int, help="seed of the fault generator (default 0)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--json", action="store_true",
                   help="print the summary (a list for the default rehearsal) as JSON")


def wants_rehearsal(args: argparse.Namespace) -> bool:
    """--rehearsal, or none of the run-shaping options and no scenario change."""
    if args.rehearsal:
        return True
    return not args.overrides and all(getattr(args, name) is None for name in SHAPING)


def _gamma_set(args: argparse.Namespace) -> bool:
    return any(o.split("=", 1)[0].strip() == "control.gamma" for o in args.overrides)


def law_request(args: argparse.Namespace, scenario) -> LawRequest:
    """What ``run``'s options say of the law (None where not given); --gamma and --set control.gamma agree."""
    own = [a.gamma for a in scenario.layout.actuators]
    if args.gamma is not None and _gamma_set(args) and any(g != args.gamma for g in own):
        raise UserError(f"--gamma {args.gamma:g} and --set control.gamma={own[0]:g} disagree: "
                        "give one (they mean the same)")
    return LawRequest.of(**{o.field: getattr(args, o.dest) for o in RUN_LAW_OPTIONS},
                         gamma_from_scenario=_gamma_set(args))


def config_from_args(args: argparse.Namespace, scenario) -> RunConfig:
    from buscontract.busconfig import parse_bus_spec
    from cosim.run.tapbus import FaultPlan

    def given(name, default):
        v = getattr(args, name)
        return default if v is None else v

    try:
        iface, chan = parse_bus_spec(args.bus)
        faults = FaultPlan(given("fault_drop", 0.0), given("fault_duplicate", 0.0), given("fault_corrupt", 0.0),
                           given("fault_delay", 0.0), given("fault_delay_s", 0.002), given("fault_seed", 0))
        cfg = RunConfig(
            speed_offset_rpm=given("speed_offset_rpm", D["speed_offset_rpm"]), speed_rpm=args.speed_rpm,
            duration_s=given("duration", D["duration_s"]), law=law_for_scenario(scenario, law_request(args, scenario)),
            mode=given("mode", D["mode"]),
            latency_budget_samples=given("latency_budget", D["latency_budget_samples"]),
            rt_priority=args.rt_priority,
            start_amplitude=args.start_amplitude, bus_interface=iface, bus_channel=chan,
            busy_poll_us=given("busy_poll_us", D["busy_poll_us"]),
            controller_start_timeout_s=given("controller_start_timeout", D["controller_start_timeout_s"]),
            command_timeout_s=given("command_timeout", D["command_timeout_s"]),
            external_controller=bool(args.external_controller),
            log_path=Path(args.log) if args.log else None, faults=faults,
            on_controller_failure=given("on_controller_failure", D["on_controller_failure"]),
            plots=not args.no_plots, progress=progress_wanted(args),
            reference_delay=not args.no_delay_in_reference, exact_reference=not args.no_exact_reference,
        )
    except ValueError as exc:
        raise UserError(str(exc)) from None
    return cfg


def run(args: argparse.Namespace) -> int:
    scenario = scenario_from_args(args)
    cfg = config_from_args(args, scenario)  # every check before the heavy imports and any computation
    from cosim.run.executor import rehearsal, run_cosim

    if wants_rehearsal(args):
        results = rehearsal(scenario, cfg, figures=run_figures)
    else:
        uncontrolled = all(g == 0 for g in cfg.law.gammas)
        results = [run_cosim(scenario, replace(cfg, name="uncontrolled" if uncontrolled else "controlled"),
                             figures=run_figures)]
    if args.json:
        emit_json(results if len(results) > 1 else results[0])
    else:
        for r in results:
            print(format_summary(r))
            print()
        if len(results) == 2:
            a, b = results
            print(f"=> uncontrolled: {a['outcome']}; controlled (gamma = {b['gamma']:g} N/m^3): {b['outcome']}")
        print("files written:")
        for r in results:
            for f in r["files"]:
                print(f"  {f}")
    return 0 if all(r["end_reason"] in ("completed", "contact", "sensor_out_of_range") for r in results) else 1


def run_figures(summary: dict, rec, plan, log_path: Path) -> list[str]:
    """The run's figures (reports.run_plots) beside its log: envelope, orbits, force, timing."""
    from reports.case import case_label
    from reports.run_plots import plot_run

    model, op = plan.model, plan.op
    case = case_label(bearing_length_m=model.bearing.length, speed_rad_s=op.speed_rad_s,
                      omega_w_rad_s=op.omega_w_rad_s, gamma=summary["gamma"])
    return plot_run(rec.digest.figure_data(), plan.reference, model.bearing.clearance, log_path.with_suffix(""),
                    case=case, clearances=[b.radial_clearance for b in model.layout.bearings])


def _delay_text(r: dict) -> str:
    """The total delay between a measurement and the force it causes, and what it is made of."""
    total, d = r.get("total_delay_samples", r["delay_samples"]), r["delay_samples"]
    if r["mode"] != "realtime":
        return f"total delay {total} sample{'s' if total != 1 else ''} (controller)"
    return (f"total delay {total} sample{'s' if total != 1 else ''} (controller {d} + latency budget "
            f"{r['latency_budget_samples']})")


def _latency_text(r: dict) -> str | None:
    lat = r.get("latency")
    if not lat or not lat["commands"]:
        return None
    counts = ", ".join(f"{k}: {v}" for k, v in lat["counts_by_samples"].items())
    budget = "answered at once (lock-step)" if lat["budget_samples"] is None else \
        f"budget {lat['budget_samples']}, {lat['deadline_misses']} deadline misses, {lat['late_commands']} late"
    return f"latency            {budget}; realized (samples: commands) {counts}"


def _reference_how(r: dict) -> str:
    """How the reference was computed: the series (its order, whether converged) or the full model's orbit by
    collocation (and why the series was not used), its actuator model and its estimated error."""
    if "reference_model" not in r:
        return ""
    err = r.get("reference_error_rms_estimate")
    est = "" if err is None or not r.get("reference_amplitude_rms_bearing1") else \
        f" (est. error {err / r['reference_amplitude_rms_bearing1'] * 100:.2g} %)"
    source = r.get("reference_source", "series")
    if source == "series":
        conv = {True: ", converged", False: ", NOT converged up to its highest order",
                None: ", no cycle to converge"}[r.get("reference_converged")]
        return (f"\n  computed with     {r['reference_model']}, P = {r['reference_order']}{conv}{est}, "
                f"{r.get('reference_cpu_s', 0.0):.2f} s CPU")
    return (f"\n  computed with     {r.get('reference_method')}: {r['reference_model']}{est}, "
            f"{r.get('reference_cpu_s', 0.0):.2f} s CPU"
            f"\n  because          {r.get('reference_fallback_reason')}"
            f"\n  it says          {r.get('reference_statement')}")


def _from_to(r: dict) -> str:
    """' from A to B c_r' for a record that grew or decayed (its first and last whole periods)."""
    a, b = r.get("amplitude_first_period_rms_bearing1"), r.get("amplitude_last_period_rms_bearing1")
    g, ci = r.get("growth_rate_per_s"), r.get("growth_rate_ci95_per_s") or 0.0
    if a is None or b is None or g is None or abs(g) <= ci:
        return ""
    return f" from {a:.4f} to {b:.4f} c_r"


def format_summary(r: dict) -> str:
    from plant.operating_point import rad_s_to_rpm

    def f(v, fmt):
        return "n/a" if v is None else format(v, fmt)

    t = r["timing"]
    ci = r.get("growth_rate_ci95_per_s")
    lines = [
        f"== {r['name']}: {rad_s_to_rpm(r['speed_rad_s']):.2f} rpm ({r['speed_offset_rpm']:+.2f} rpm from "
        f"omega_w), gamma = {r['gamma']:g} N/m^3, {r['mode']} at {r['sample_rate_hz']:g} Hz, "
        + _delay_text(r),
        f"outcome            {r['outcome']}{_from_to(r)}  (run {r['end_reason']}"
        f"{': ' + r['end_detail'] if r['end_detail'] else ''})",
        f"  because          {r.get('outcome_reason', '')}",
        f"measured           RMS {f(r['amplitude_rms_bearing1'], '.5f')} c_r, f = {f(r['frequency_hz'], '.4f')} Hz, "
        f"growth {f(r['growth_rate_per_s'], '+.3g')}"
        f"{'' if ci is None else f' +- {ci:.2g}'} 1/s, "
        f"eps_max {f(r['eccentricity_max_bearing1'], '.4f')}",
        f"{'CMR reference' if r.get('reference_source', 'series') == 'series' else 'exact reference':<19}"
        + (f"RMS {f(r['reference_amplitude_rms_bearing1'], '.5f')} c_r, "
           f"f = {f(r['reference_frequency_hz'], '.4f')} Hz" if r['reference_amplitude_rms_bearing1'] is not None
           else "no cycle at this speed")
        + ("" if r["reference_stable"] is None else f" ({'stable' if r['reference_stable'] else 'unstable'})")
        + _reference_how(r),
    ]
    if r.get("amplitude_difference_relative") is not None:
        lines.append(f"difference         amplitude {r['amplitude_difference_relative'] * 100:+.2f} %, "
                     f"frequency {r['frequency_difference_hz'] * 1e3:+.2f} mHz")
    bearings = r.get("bearings", [])
    if len(bearings) > 2 or any(a["bearing"] != a["slot"] for a in r.get("actuators", [])):
        lines.append("bearings           " + ", ".join(
            f"{b['bearing']}: RMS {f(b['amplitude_rms'], '.5f')} c_r, eps_max {f(b['eccentricity_max'], '.4f')}"
            for b in bearings))
        lines.append("actuator slots     " + (", ".join(
            f"{a['slot']} on bearing {a['bearing']} (gamma {a['gamma']:g} N/m^3, F_max {a['force_limit_n']:g} N, "
            f"delay {a['delay_samples']})" for a in r.get("actuators", [])) or "none (no actuator: both send 0)"))
    if (lat := _latency_text(r)) is not None and r["mode"] == "realtime":
        lines.append(lat)
    if r.get("law_check"):
        lc = r["law_check"]
        lines.append("law check          " + "; ".join(
            f"slot {s['slot']}: " + (f"{s['checked']} commands, all sat(gamma u^3)" if not s["differing"] else
                                     f"{s['differing']} of {s['checked']} differ from sat(gamma u^3), first at sample "
                                     f"{s['first_sample']}") for s in lc["slots"]))
    if (sched := r.get("scheduling")) and r["mode"] == "realtime":
        m = sched["master"]
        ctl = sched.get("controller") or {}
        lines.append(f"scheduling         master {m['policy']} {m['priority']} on CPU {m['cpu']}, controller "
                     f"{ctl.get('policy', 'n/a')} {ctl.get('priority', '')} on CPU {ctl.get('cpu', 'n/a')}"
                     + ("" if m["fifo_granted"] or m["requested_priority"] is None else
                        f" (SCHED_FIFO refused: {'; '.join(m['notes'])})"))
    lines += [
        f"actuator           peak {r['control_force_peak_n']:.4g} N, RMS {r['control_force_rms_n']:.4g} N, "
        f"saturation duty {r['saturation_duty'] * 100:.1f} %",
        f"bus                {r['bus']['frames_tx']} frames out, {r['bus']['frames_rx']} in, "
        f"{r['bus']['missed_commands']} missed commands, load {f(r.get('bus_load_percent'), '.1f')} %",
        f"timing             {t['cycles']} cycles in {t['wall_s']:.2f} s = {t['cycles_per_s']:.0f} cycles/s, "
        f"real-time factor {t['realtime_factor']:.2f}, cycle median {t['cycle_median_us']:.0f} us "
        f"(FMU {t['fmu_median_us']:.0f}, bus {t['bus_median_us']:.0f}), p99 {t['cycle_p99_us']:.0f} us, "
        + (f"deadline misses {t['deadline_misses']}, master overruns {t.get('master_overruns', 0)}"
           if r["mode"] == "realtime" else "lock-step (no deadlines)"),
    ]
    lines += [f"warning            {w}" for w in r.get("warnings", []) if "above 70 %" not in w]
    return "\n".join(lines)
