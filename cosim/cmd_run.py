"""Co-simulation run: FMU plant (fmpy) + controller process over CAN, logged to MCAP, against the CMR reference.

With no options, it rehearses the default job: the L_b = 20 mm rotor 5 rpm past omega_w, first
uncontrolled (whip), then with gamma = -8e13 N/m^3 (whirl), both started on the predicted cycle.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cosim.cli import UserError, add_scenario_arguments, emit_json, scenario_from_args


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_scenario_arguments(p)
    sp = p.add_mutually_exclusive_group()
    sp.add_argument("--speed-offset-rpm", type=float, help="speed relative to omega_w, rpm (default 5)")
    sp.add_argument("--speed-rpm", type=float, help="absolute speed, rpm")
    p.add_argument("--duration", type=float, default=10.0, help="simulated time per run, s (default 10)")
    p.add_argument("--gamma", type=float, help="control coefficient, N/m^3 (default -8e13; 0 = uncontrolled)")
    p.add_argument("--force-limit", type=float, default=1.0, help="actuator saturation, N (default 1)")
    p.add_argument("--sample-rate", type=float, default=5000.0, help="controller sample rate, Hz (default 5000)")
    p.add_argument("--delay-samples", type=int, default=0, help="controller sampling delay, samples (default 0)")
    p.add_argument("--mode", choices=["lockstep", "realtime"], default="lockstep")
    p.add_argument("--bus", metavar="INTERFACE[:CHANNEL]",
                   help="python-can bus, e.g. socketcan:vcan0 (default: python-can config, else rotorbus)")
    p.add_argument("--busy-poll-us", type=float, default=200.0,
                   help="lock-step on the embedded bus: spin this long before sleeping in a receive, us "
                        "(default 200; 0 = always sleep)")
    p.add_argument("--log", metavar="PATH", help="MCAP log path (default logs/<timestamp>-<name>.mcap)")
    p.add_argument("--start-amplitude", type=float, help="start on the CMR cycle at this RMS/c_r")
    p.add_argument("--on-controller-failure", choices=["stop", "open-loop"], default="stop")
    p.add_argument("--command-timeout", type=float, default=0.25,
                   help="lock-step: wait this long for each command before holding the last force, s (default 0.25)")
    p.add_argument("--external-controller", action="store_true",
                   help="start no controller: pair with one already listening on the bus (HIL pattern)")
    p.add_argument("--fault-drop", type=float, default=0.0, help="probability a frame is dropped")
    p.add_argument("--fault-duplicate", type=float, default=0.0, help="probability a frame is sent twice")
    p.add_argument("--fault-corrupt", type=float, default=0.0, help="probability a frame gets a flipped bit")
    p.add_argument("--fault-delay", type=float, default=0.0, help="probability a frame is delayed")
    p.add_argument("--fault-delay-s", type=float, default=0.002, help="delay of a delayed frame, s")
    p.add_argument("--fault-seed", type=int, default=0, help="seed of the fault generator")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--json", action="store_true",
                   help="print the summary (a list for the default rehearsal) as JSON")


def config_from_args(args: argparse.Namespace):
    from cosim.run import RunConfig
    from cosim.tapbus import FaultPlan

    iface = chan = None
    if args.bus:
        iface, _, chan = args.bus.partition(":")
        chan = chan or None
    try:
        faults = FaultPlan(args.fault_drop, args.fault_duplicate, args.fault_corrupt, args.fault_delay,
                           args.fault_delay_s, args.fault_seed)
        cfg = RunConfig(
            speed_offset_rpm=5.0 if args.speed_offset_rpm is None else args.speed_offset_rpm,
            speed_rpm=args.speed_rpm, duration_s=args.duration,
            gamma=-8e13 if args.gamma is None else args.gamma, force_limit_n=args.force_limit,
            sample_rate_hz=args.sample_rate, delay_samples=args.delay_samples, mode=args.mode,
            start_amplitude=args.start_amplitude, bus_interface=iface or None, bus_channel=chan,
            busy_poll_us=args.busy_poll_us,
            log_path=Path(args.log) if args.log else None, faults=faults,
            on_controller_failure=args.on_controller_failure, plots=not args.no_plots,
            external_controller=args.external_controller, command_timeout_s=args.command_timeout,
        )
        cfg.validate()
    except ValueError as exc:
        raise UserError(str(exc)) from None
    return cfg


def is_default_job(args: argparse.Namespace) -> bool:
    explicit = [a for a in sys.argv[2:] if a.startswith("--") and a not in ("--json", "--no-plots")]
    return not explicit and args.gamma is None


def run(args: argparse.Namespace) -> int:
    from cosim.master import RunError
    from cosim.run import rehearsal, run_cosim

    scenario = scenario_from_args(args)
    cfg = config_from_args(args)
    try:
        if is_default_job(args) and not args.overrides and not args.scenario:
            results = rehearsal(scenario, cfg)
        else:
            from dataclasses import replace

            name = "uncontrolled" if cfg.gamma == 0 else "controlled"
            results = [run_cosim(scenario, replace(cfg, name=name))]
    except RunError as exc:
        raise UserError(str(exc)) from None
    if args.json:
        emit_json(results if len(results) > 1 else results[0])
    else:
        for r in results:
            print(format_summary(r))
            print()
        if len(results) == 2:
            a, b = results
            print(f"=> uncontrolled: {a['outcome']}; controlled (gamma = {b['gamma']:g} N/m^3): {b['outcome']}")
    return 0 if all(r["end_reason"] in ("completed", "contact") for r in results) else 1


def format_summary(r: dict) -> str:
    def f(v, fmt):
        return "n/a" if v is None else format(v, fmt)

    t = r["timing"]
    lines = [
        f"== {r['name']}: {r['speed_rad_s'] * 30 / 3.141592653589793:.2f} rpm ({r['speed_offset_rpm']:+.2f} rpm from "
        f"omega_w), gamma = {r['gamma']:g} N/m^3, {r['mode']} at {r['sample_rate_hz']:g} Hz, "
        f"delay {r['delay_samples']} samples",
        f"outcome            {r['outcome']}  (run {r['end_reason']}"
        f"{': ' + r['end_detail'] if r['end_detail'] else ''})",
        f"measured           RMS {f(r['amplitude_rms_bearing1'], '.5f')} c_r, f = {f(r['frequency_hz'], '.4f')} Hz, "
        f"growth {f(r['growth_rate_per_s'], '+.4f')} 1/s, eps_max {f(r['eccentricity_max_bearing1'], '.4f')}",
        f"CMR reference      RMS {f(r['reference_amplitude_rms_bearing1'], '.5f')} c_r, "
        f"f = {f(r['reference_frequency_hz'], '.4f')} Hz"
        + ("" if r["reference_stable"] is None else f" ({'stable' if r['reference_stable'] else 'unstable'})"),
    ]
    if r.get("amplitude_difference_relative") is not None:
        lines.append(f"difference         amplitude {r['amplitude_difference_relative'] * 100:+.2f} %, "
                     f"frequency {r['frequency_difference_hz'] * 1e3:+.2f} mHz")
    lines += [
        f"actuator           peak {r['control_force_peak_n']:.4g} N, RMS {r['control_force_rms_n']:.4g} N, "
        f"saturation duty {r['saturation_duty'] * 100:.1f} %",
        f"bus                {r['bus']['frames_tx']} frames out, {r['bus']['frames_rx']} in, "
        f"{r['bus']['missed_commands']} missed commands, load {f(r.get('bus_load_percent'), '.1f')} %",
        f"timing             {t['cycles']} cycles in {t['wall_s']:.2f} s = {t['cycles_per_s']:.0f} cycles/s, "
        f"real-time factor {t['realtime_factor']:.2f}, cycle median {t['cycle_median_us']:.0f} us "
        f"(FMU {t['fmu_median_us']:.0f}, bus {t['bus_median_us']:.0f}), p99 {t['cycle_p99_us']:.0f} us, "
        f"{'deadline misses' if r['mode'] == 'realtime' else 'cycles slower than real time'} {t['deadline_misses']}",
        f"log                {r['log_path']}",
    ]
    return "\n".join(lines)
