"""Replay an MCAP run log: info, plots, controller regression, frames onto a bus, compare, export."""

from __future__ import annotations

import argparse
from pathlib import Path

from cosim.cli import emit_json, output_dir


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", metavar="LOG.mcap", help="a rotor-cosim run log (logs cut short are read too)")
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--info", action="store_true", help="channels, duration, parameters and summary")
    mode.add_argument("--plot", metavar="DIR", help="time history, orbit, spectrum, force, timing histogram")
    mode.add_argument("--controller", action="store_true",
                      help="re-drive today's controller with the recorded measurements; compare bit for bit")
    mode.add_argument("--to-bus", action="store_true", help="put the recorded frames back onto a bus")
    mode.add_argument("--compare", metavar="OTHER.mcap", help="differences to another run")
    mode.add_argument("--export", choices=["csv", "parquet"], help="write /plant and /can as tables")
    mode.add_argument("--recover", metavar="OUT.mcap",
                      help="rewrite a log cut short as a complete file (every complete chunk; never over the input)")
    p.add_argument("--rate", type=float, default=1.0, help="--to-bus: speed-up of the original timing (default 1)")
    p.add_argument("--bus", metavar="INTERFACE[:CHANNEL]", help="--to-bus: python-can bus (default: config/rotorbus)")
    p.add_argument("--out", metavar="DIR", default=".", help="--export: output folder (default .)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    from cosim import replay

    log = replay.open_log_checked(Path(args.log))  # every mode: a non-empty MCAP file, or one line and exit 2
    if args.info:
        d = replay.log_info(log)
        text = format_info(d)
    elif args.plot:
        from reports.replay_plots import plot_log

        out = output_dir(args.plot)
        replay.require_channel(log, "/plant")  # before the folder is made
        d = {"plots": plot_log(replay.figure_data(log), out)}
        text = "files written:\n" + "\n".join(f"  {p}" for p in d["plots"])
    elif args.controller:
        d = replay.replay_controller(log)
        text = format_controller(d)
    elif args.to_bus:
        from buscontract.busconfig import open_bus, parse_bus_spec
        from cosim.errors import RunFailed, UserError

        try:
            iface, chan = parse_bus_spec(args.bus)
        except ValueError as exc:
            raise UserError(str(exc)) from None
        try:
            bus = open_bus(iface, chan)
        except Exception as exc:  # noqa: BLE001 - BusUnavailableError and python-can's own
            raise RunFailed(str(exc)) from None
        try:
            d = {"frames_sent": replay.frames_to_bus(log, bus, rate=args.rate)}
        finally:
            bus.shutdown()
        text = f"sent {d['frames_sent']} frames"
    elif args.compare:
        d = replay.compare_logs(log, args.compare)
        text = format_compare(d)
    elif args.export:
        d = {"files": replay.export_log(log, args.export, output_dir(args.out, "--out"))}
        text = "files written:\n" + "\n".join(f"  {p}" for p in d["files"])
    else:
        d = replay.recover_log(log, args.recover)
        text = format_recovery(d)
    if args.json:
        emit_json(d)
    else:
        print(text)
    ok = not args.controller or d["identical"]
    return 0 if ok else 1


def format_info(d: dict) -> str:
    state = "complete" if d["complete"] else "cut short: read up to its last chunk"
    lines = [f"log          {d['log_path']} ({state})",
             f"simulated    {d['simulated_s']:.3f} s, {d['messages']} messages"]
    lines += [f"  {topic:<12} {n}" for topic, n in sorted(d["channels"].items())]
    run = d["run"]
    for k in ("name", "speed_rpm", "sample_rate_hz", "mode", "total_delay_samples", "fmu_guid", "git_revision"):
        if k in run:
            lines.append(f"run.{k:<18} {run[k]}")
    if d.get("law"):
        lines += [f"law.slot{i}              gamma {s['gamma']:g} N/m^3, F_max {s['force_limit_n']:g} N, delay "
                  f"{s['delay_samples']} samples" for i, s in enumerate(d["law"]["slots"], 1)]
    if d.get("summary"):
        s = d["summary"]
        lines.append(f"summary      outcome {s.get('outcome')}, RMS {s.get('amplitude_rms_bearing1')}, "
                     f"reference {s.get('reference_amplitude_rms_bearing1')}")
    return "\n".join(lines)


def format_recovery(d: dict) -> str:
    lines = [f"recovered {d['messages']} messages ({d['simulated_s']:.3f} s of simulated time, {d['chunks']} "
             f"chunks) into {d['out']}"]
    if d["chunks_dropped"]:
        lines.append(f"dropped {d['chunks_dropped']} damaged chunks")
    if d["bytes_cut"]:
        lines.append(f"lost the last {d['bytes_cut']} bytes of the input (after its last complete record)")
    return "\n".join(lines)


def format_controller(d: dict) -> str:
    s1 = d["law"]["slots"][0]
    lines = [f"replayed {d['commands_compared']} commands with gamma = {s1['gamma']:g} N/m^3, "
             f"F_max = {s1['force_limit_n']:g} N, delay {s1['delay_samples']}: "
             f"{d['commands_matched']} identical"]
    if d["first_divergence"]:
        f = d["first_divergence"]
        lines.append(f"first divergence at command {f['index']} (t = {f['time_s']:.6f} s): "
                     f"recorded {f['recorded']} vs replayed {f['replayed']}")
    else:
        lines.append("bit for bit identical")
    return "\n".join(lines)


def format_compare(d: dict) -> str:
    lines = ["quantity                   A            B            B - A"]
    for k, dv in d["difference_b_minus_a"].items():
        a, b = d["a"].get(k), d["b"].get(k)
        if a is None or b is None:
            continue
        lines.append(f"{k:<24} {a:12.6g} {b:12.6g} {dv:+12.4g}")
    for side in ("a", "b"):
        if "reference_model" in d[side]:
            lines.append(f"reference {side.upper()} (the run's own)   {d[side]['reference_model']}")
    return "\n".join(lines)
