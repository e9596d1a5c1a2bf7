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
import math
import os
import re
import sys
from collections.abc import Callable
from pathlib import Path

import can

from buscontract.busconfig import BusUnavailableError, open_bus
from buscontract.realtime import realtime_grant
from buscontract.wiretime import reject_extra_arguments
from controller.core import SAMPLE_RATE_MAX, WATCHDOG_MAX, CoreConfig, Mode
from controller.law import DELAY_MAX, FORCE_LIMIT_MAX, GAMMA_MIN, LawParams
from controller.lifecycle import exit_with_parent, parent_alive
from controller.process import HEARTBEAT_TIMEOUT, ControllerLoop, LoopConfig, StopFlag

PROG = "rotor-cosim controller"


def _number(option: str, lo: float, hi: float, unit: str, lo_open: bool = False,
            integer: bool = False) -> Callable[[str], float]:
    """argparse type: a number in [lo, hi] (or (lo, hi]) with a message naming the range."""
    left = "(" if lo_open else "["
    kind = "an integer" if integer else "a number"
    text = f"must be {kind} in {left}{lo:.10g}, {hi:.10g}]{(' ' + unit) if unit else ''}"

    def parse(raw: str) -> float:
        try:
            value = int(raw) if integer else float(raw)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text}, got {raw!r}") from None
        ok = math.isfinite(value) and (lo < value if lo_open else lo <= value) and value <= hi
        if not ok:
            raise argparse.ArgumentTypeError(f"{text}, got {raw!r}")
        return value

    parse.__name__ = option.lstrip("-")
    return parse


#: Negative numbers in scientific notation ("-8e12") are values, not options. argparse's
#: own pattern only knows "-5" and "-.5"; ``--gamma=-8e12`` works with any argparse.
_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


def build_parser(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the controller options to ``parser`` (a top-level parser or a subparser)."""
    if hasattr(parser, "_negative_number_matcher"):
        parser._negative_number_matcher = _NEGATIVE_NUMBER  # accept --gamma -8e12
    bus = parser.add_argument_group("bus selection (default: python-can config, else rotorbus)")
    bus.add_argument("--bus-interface", metavar="I",
                     help="python-can interface, e.g. rotorbus or socketcan")
    bus.add_argument("--bus-channel", metavar="C", help="channel, e.g. rotor or vcan0")
    bus.add_argument("--bus", metavar="I[:C]", dest="bus_spec",
                     help="shorthand for --bus-interface I --bus-channel C")
    bus.add_argument("--bus-context", metavar="NAME",
                     help="section of the python-can config file (~/can.conf) to use")
    law = parser.add_argument_group("control law f = sat(gamma*u_yf^3, +-F_max), delayed")
    law.add_argument("--gamma", required=True, metavar="G",
                     type=_number("--gamma", GAMMA_MIN, 0.0, "N/m^3"),
                     help="cubic gain in N/m^3, <= 0 (hardening), typical -8e12 .. -8e13")
    law.add_argument("--force-limit", required=True, metavar="F",
                     type=_number("--force-limit", 0.0, FORCE_LIMIT_MAX, "N", lo_open=True),
                     help=f"actuator force limit F_max in N, (0, {FORCE_LIMIT_MAX}]")
    law.add_argument("--delay-samples", default=0, metavar="N",
                     type=_number("--delay-samples", 0, DELAY_MAX, "", integer=True),
                     help="delay in controller samples (0: answer sample k from sample k)")
    law.add_argument("--gamma2", default=None, metavar="G",
                     type=_number("--gamma2", GAMMA_MIN, 0.0, "N/m^3"),
                     help="actuator slot 2's own gain (default: --gamma; the options above are slot 1's)")
    law.add_argument("--force-limit2", default=None, metavar="F",
                     type=_number("--force-limit2", 0.0, FORCE_LIMIT_MAX, "N", lo_open=True),
                     help="actuator slot 2's own force limit (default: --force-limit)")
    law.add_argument("--delay-samples2", default=None, metavar="N",
                     type=_number("--delay-samples2", 0, DELAY_MAX, "", integer=True),
                     help="actuator slot 2's own delay (default: --delay-samples)")
    timing = parser.add_argument_group("timing")
    timing.add_argument("--sample-rate", required=True, metavar="HZ",
                        type=_number("--sample-rate", 0.0, SAMPLE_RATE_MAX, "Hz", lo_open=True),
                        help="controller sample rate (real time); lock-step: the master's rate")
    timing.add_argument("--mode", choices=[m.value for m in Mode], default=Mode.LOCKSTEP.value,
                        help="lockstep: one command per measurement; realtime: own clock")
    timing.add_argument("--watchdog-timeout", metavar="S", default=None,
                        type=_number("--watchdog-timeout", 0.0, WATCHDOG_MAX, "s", lo_open=True),
                        help="failsafe after S seconds without measurements "
                             "(default 1 s lock-step, max(0.05, 20/HZ) real time)")
    timing.add_argument("--status-period", metavar="S", default=0.1,
                        type=_number("--status-period", 0.0, 3600.0, "s"),
                        help="ControllerStatus period in s (0: only at start and exit)")
    timing.add_argument("--cpu", metavar="K", default=None, type=int,
                        help="pin this process to CPU K (lock-step hand-offs are cheaper)")
    timing.add_argument("--rt-priority", metavar="P", default=None,
                        type=_number("--rt-priority", 1, 99, "", integer=True),
                        help="run under SCHED_FIFO at priority P (1..99) where the OS grants it; the "
                             "statistics' 'scheduling' says what was granted")
    pairing = parser.add_argument_group("pairing and lifetime (docs/bus.md, Sessions)")
    pairing.add_argument("--session", metavar="ID", default=None,
                         type=_number("--session", 1, 65535, "", integer=True),
                         help="serve only the master of this session id (1..65535; the master "
                              "passes it to the controller it starts); default: pair with the "
                              "first master that asks for a free controller")
    pairing.add_argument("--heartbeat-timeout", metavar="S", default=HEARTBEAT_TIMEOUT,
                         type=_number("--heartbeat-timeout", 0.0, 3600.0, "s", lo_open=True),
                         help="once paired, exit (code 1) after S s without a PlantStatus of "
                              f"the master (default {HEARTBEAT_TIMEOUT:g})")
    pairing.add_argument("--parent-pid", metavar="PID", default=None, type=int,
                         help="exit when process PID (the master that started this "
                              "controller) ends, by any signal (Linux parent-death signal)")
    parser.add_argument("--stats-json", metavar="PATH", type=Path,
                        help="also write the exit statistics to PATH")
    parser.add_argument("--json", action="store_true",
                        help="print the exit statistics as one JSON line (default: a table)")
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
    grant = realtime_grant(args.rt_priority, args.cpu)  # before the bus opens: it sizes its busy-poll by it
    for note in grant.notes:
        _say(f"{PROG}: {note}", sys.stderr)
    try:
        core = CoreConfig(LawParams(args.gamma, args.force_limit, args.delay_samples, args.gamma2,
                                    args.force_limit2, args.delay_samples2),
                          Mode(args.mode), args.sample_rate, args.watchdog_timeout)
        config = LoopConfig(core, args.status_period, args.session, args.heartbeat_timeout)
    except ValueError as exc:
        return _error(str(exc))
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
    lp = config.core.law
    slot2 = "" if (args.gamma2, args.force_limit2, args.delay_samples2) == (None, None, None) else (
        f" (slot 2: gamma={lp.slot_gamma[1]:g} N/m^3, F_max={lp.slot_force_limit[1]:g} N, N={lp.slot_delay[1]})")
    _say(f"{PROG}: {config.core.mode.value} on {bus.channel_info}, {getattr(bus, 'frame_path', 'python')} "
         f"frame path, {grant.policy}, gamma={args.gamma:g} N/m^3, "
         f"F_max={args.force_limit:g} N, N={args.delay_samples}{slot2}, {args.sample_rate:g} Hz, "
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
