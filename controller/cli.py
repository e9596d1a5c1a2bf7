"""``rotor-cosim controller``: run the foundation actuator controller on a CAN bus.

Mount in another CLI with ``build_parser(subparser)`` and ``subparser.set_defaults(
func=run)``, or call ``main(argv)`` directly (also ``python -m controller``).
Exit codes: 0 clean shutdown (SIGINT, SIGTERM or PlantStatus STOP), 1 runtime failure
(bus cannot be opened or went away, master heartbeat lost, master on another bus contract
version, the parent process given by ``--parent-pid`` ended), 2 invalid command line.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import sys

import can

from buscontract.busconfig import BusUnavailableError, open_bus
from buscontract.realtime import realtime_grant
from buscontract.wiretime import reject_extra_arguments
from controller.core import CoreConfig, Mode
from controller.law import LawError
from controller.lifecycle import exit_with_parent, parent_alive
from controller.options import HEARTBEAT_TIMEOUT, from_namespace
from controller.options import add_arguments as add_option_table
from controller.process import ControllerLoop, LoopConfig, StopFlag

PROG = "rotor-cosim controller"


#: Negative numbers in scientific notation ("-8e12") are values, not options. argparse's
#: own pattern only knows "-5" and "-.5"; ``--gamma=-8e12`` works with any argparse.
_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


def build_parser(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the controller options (controller.options' table) to ``parser`` (a top-level parser or a subparser)."""
    if hasattr(parser, "_negative_number_matcher"):
        parser._negative_number_matcher = _NEGATIVE_NUMBER  # accept --gamma -8e12
    parser.add_argument("--bus", metavar="I[:C]", dest="bus_spec",
                        help="shorthand for --bus-interface I --bus-channel C")
    add_option_table(parser)
    reject_extra_arguments(parser)
    return parser


def _error(msg: str) -> int:
    print(f"{PROG}: error: {msg}", file=sys.stderr)
    return 2


def _bus_args(args: argparse.Namespace) -> tuple[str | None, str | None] | str:
    """(interface, channel), or an error message."""
    interface, channel = args.bus_interface, args.bus_channel
    if args.bus_spec:
        if interface or channel:
            return "--bus cannot be combined with --bus-interface/--bus-channel"
        interface, _, chan = args.bus_spec.partition(":")
        channel = chan or None
        if not interface:
            return f"--bus must look like INTERFACE[:CHANNEL], got {args.bus_spec!r}"
    if interface is not None and interface not in can.VALID_INTERFACES:
        known = ", ".join(sorted(can.VALID_INTERFACES))
        return f"--bus-interface {interface!r} is unknown; allowed: {known}"
    return interface, channel


def _say(text: str, stream=None) -> None:  # type: ignore[no-untyped-def]
    """Print a line; a reader that went away (dead master) is not an error."""
    with contextlib.suppress(BrokenPipeError, OSError, ValueError):
        print(text, file=stream or sys.stdout, flush=True)


def format_stats(result: dict) -> str:
    """The exit statistics as a short human-readable table."""
    rej = result["rejected"]
    lines = [
        f"stopped            {result['stop_reason']}",
        f"session            {result['session']}",
        f"frames             {result['frames_received']} received, {result['frames_accepted']} "
        f"accepted, {result['frames_sent']} sent ({result['commands_sent']} commands, "
        f"{result['status_sent']} status)",
        f"not for us         {result['frames_foreign']} foreign (other sessions), "
        f"{result['frames_ignored']} own kind",
        f"rejected           {result['rejected_total']} ("
        + ", ".join(f"{k} {v}" for k, v in sorted(rej.items())) + f"), lost {result['lost_frames']}",
        f"control            {result['control_samples']} law samples, saturation duty "
        f"{result['saturation_duty'][0] * 100:.1f} % / {result['saturation_duty'][1] * 100:.1f} %, "
        f"{result['failsafe_commands']} failsafe commands",
        f"timing             {result['deadline_misses']} deadline misses, "
        f"{result['watchdog_trips']} watchdog trips, {result['watchdog_recoveries']} recoveries",
    ]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Run the controller with parsed ``args``; returns the exit code."""
    if args.parent_pid is not None:
        try:
            if not exit_with_parent(args.parent_pid):
                _say(f"{PROG}: the parent process {args.parent_pid} has already ended", sys.stderr)
                return 1
        except OSError as exc:
            return _error(f"--parent-pid needs Linux prctl: {exc}")
    bus_sel = _bus_args(args)
    if isinstance(bus_sel, str):
        return _error(bus_sel)
    if args.stats_json is not None and not args.stats_json.parent.is_dir():
        return _error(f"--stats-json directory {args.stats_json.parent} does not exist")
    if args.cpu is not None:
        allowed = sorted(os.sched_getaffinity(0))
        if args.cpu not in allowed:
            return _error(f"--cpu must be one of {allowed}, got {args.cpu}")
    try:
        options = from_namespace(args)
        core = CoreConfig(options.law, Mode(options.mode), options.watchdog_timeout)
        config = LoopConfig(core, options.status_period, options.session,
                            HEARTBEAT_TIMEOUT if options.heartbeat_timeout is None else options.heartbeat_timeout)
    except (LawError, ValueError) as exc:
        return _error(str(exc))
    grant = realtime_grant(args.rt_priority, args.cpu)  # before the bus opens: it sizes its busy-poll by it
    for note in grant.notes:
        _say(f"{PROG}: {note}", sys.stderr)
    stop = StopFlag()
    stop.install()
    if args.parent_pid is not None and not parent_alive(args.parent_pid):
        return 1  # the parent ended before the signal handler was in place
    interface, channel = bus_sel
    try:
        bus = open_bus(interface, channel, context=args.bus_context)
    except BusUnavailableError as exc:
        _say(f"{PROG}: {exc}", sys.stderr)
        return 1
    except (can.CanInterfaceNotImplementedError, ValueError) as exc:
        return _error(f"bus configuration: {exc}")
    pairing = f"session 0x{args.session:04X}" if args.session else "unbound (pairs on request)"
    s1, s2 = options.law.slots
    slot2 = "" if s2 == s1 else (
        f" (slot 2: gamma={s2.gamma:g} N/m^3, F_max={s2.force_limit_n:g} N, N={s2.delay_samples})")
    _say(f"{PROG}: {config.core.mode.value} on {bus.channel_info}, {getattr(bus, 'frame_path', 'python')} "
         f"frame path, {grant.policy}, gamma={s1.gamma:g} N/m^3, "
         f"F_max={s1.force_limit_n:g} N, N={s1.delay_samples}{slot2}, {options.law.sample_rate_hz:g} Hz, "
         f"watchdog {config.core.timeout:g} s, {pairing}", sys.stderr)
    loop = ControllerLoop(bus, config, stop)
    loop.stats.scheduling = grant.to_dict()
    code = 0
    try:
        loop.run()
    except can.CanOperationError as exc:
        _say(f"{PROG}: bus failure: {exc}", sys.stderr)
        code = 1
    finally:
        with contextlib.suppress(can.CanError, OSError):
            bus.shutdown()
    if args.parent_pid is not None and not parent_alive(args.parent_pid):
        stop.set(f"the parent process {args.parent_pid} ended", failure=True)
        stop.reason = f"the parent process {args.parent_pid} ended"
    if stop.failure:
        _say(f"{PROG}: {stop.reason}", sys.stderr)
        code = 1
    result = loop.stats.to_dict()
    result["stop_reason"] = stop.reason or "bus failure"
    result["session"] = f"0x{loop.session:04X}" if loop.session else "unbound"
    text = json.dumps(result, sort_keys=True)
    _say(text if args.json else format_stats(result))
    if args.stats_json is not None:
        args.stats_json.write_text(text + "\n", encoding="utf-8")
    return code


def main(argv: list[str] | None = None) -> int:
    """Entry point: parse ``argv`` and run; returns the exit code (2 on bad input)."""
    parser = build_parser(argparse.ArgumentParser(
        prog=PROG, description="Cubic-law foundation actuator controller on a CAN bus."))
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code) if isinstance(exc.code, int) else 2
    return run(args)
