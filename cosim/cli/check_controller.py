"""Conformance check of a controller on a CAN bus: each rule of docs/controller-contract.md, passed or failed.

Checks whatever controller listens on ``--bus`` (started by you, e.g. on an ECU or a board on vcan0), or starts
one: ``--controller builtin`` (``rotor-cosim controller`` with the same law), ``--controller 'PROGRAM ARGS'`` (a
program that opens the bus itself; it finds the bus in ``CAN_INTERFACE``/``CAN_CHANNEL``), or
``--controller-stdio 'PROGRAM ARGS'`` (struct canfd_frame records on stdin/stdout, such as
``examples/c_controller/build/rotor_ctrl --stdio ...``, bridged onto the bus). Tell it the law the controller was
configured with (--gamma, --force-limit, --delay-samples, slot 2's own with --gamma2 ...) and its timing
(--mode, --watchdog-timeout, --status-period, --heartbeat-timeout). Exit code 0 when every check passed, 1
otherwise (or when no controller answered), 2 for bad input.
"""

from __future__ import annotations

import argparse
import os
import secrets
import shlex
import shutil
import sys

from controller.law import LAW_OPTIONS, law_from_options
from cosim.cli import emit_json
from cosim.errors import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bus", metavar="I[:C]",
                   help="python-can bus, e.g. socketcan:vcan0 or rotorbus:rig1 (default: python-can config, else "
                        "rotorbus:rotor; a private rotorbus channel when --controller/--controller-stdio starts one)")
    law = p.add_argument_group("the controller's configuration (what its answers are judged against)")
    for opt in LAW_OPTIONS:  # the law's own option table (controller.law), as the controller takes it
        kind = int if opt.field == "delay_samples" else float
        default = 5000.0 if opt.slot is None else opt.default
        required = opt.slot == 0 and opt.default is None
        extra = " (real time: the rate measurements are streamed at; default 5000)" if opt.slot is None else ""
        law.add_argument(opt.flag, dest=opt.dest, metavar=opt.metavar, type=kind, default=default, required=required,
                         help=opt.help + extra)
    law.add_argument("--mode", choices=["lockstep", "realtime"], default="lockstep",
                     help="the controller's timing mode (default lockstep)")
    law.add_argument("--latency-budget", type=int, default=1, metavar="L",
                     help="real time: a command answering sample k must arrive before sample k + L starts, samples "
                          "(default 1)")
    law.add_argument("--watchdog-timeout", type=float, default=None, metavar="S",
                     help="the controller's watchdog timeout, s (default: 1 in lock-step, max(0.05, 20 samples) in "
                          "real time)")
    law.add_argument("--status-period", type=float, default=0.1, metavar="S",
                     help="the controller's ControllerStatus period, s (default 0.1 = the DBC cycle time)")
    law.add_argument("--heartbeat-timeout", type=float, default=3.0, metavar="S",
                     help="the controller's master-heartbeat timeout, s (default 3)")
    chk = p.add_argument_group("checker")
    chk.add_argument("--command-timeout", type=float, default=None, metavar="S",
                     help="lock-step: the master's wait for each command, s (default 0.25, that of rotor-cosim run)")
    chk.add_argument("--force-tolerance", type=float, default=0.0, metavar="N",
                     help="accepted force difference, N (default 0: bit for bit with the reference law)")
    chk.add_argument("--startup-timeout", type=float, default=10.0, metavar="S",
                     help="wait this long for the first ControllerStatus, s (default 10)")
    chk.add_argument("--reply-timeout", type=float, default=2.0, metavar="S",
                     help="wait this long for each command (to tell a late one from none), s (default 2)")
    chk.add_argument("--max-late-fraction", type=float, default=0.01, metavar="FRACTION",
                     help="real time: answers allowed later than the latency budget, as a fraction (default 0.01)")
    chk.add_argument("--session", type=int, default=None, metavar="ID",
                     help="the session of a controller started with --session ID (1..65535; no PairRequest "
                          "then); default: a random one, which a free controller pairs with")
    chk.add_argument("--checks", metavar="NAME[,NAME...]",
                     help="run only these checks (and those they need); --list-checks names them")
    chk.add_argument("--list-checks", action="store_true", help="print the checks and the rule each checks, then exit")
    chk.add_argument("--keep-running", action="store_true",
                     help="do not end the controller (no PlantStatus STOP; the checks that end it are skipped)")
    start = p.add_mutually_exclusive_group()
    start.add_argument("--controller", metavar="builtin|'PROGRAM ARGS'",
                       help="start this controller for the check: 'builtin' (the built-in one with this "
                            "configuration) or a program that opens the bus itself (CAN_INTERFACE/CAN_CHANNEL)")
    start.add_argument("--controller-stdio", metavar="'PROGRAM ARGS'",
                       help="start PROGRAM (CAN frames on stdin/stdout) bridged onto the bus")
    p.add_argument("--json", action="store_true", help="print the report as JSON")


def _spec(args: argparse.Namespace):
    from cosim.conformance.spec import MASTER_COMMAND_TIMEOUT_S, ControllerSpec

    try:
        law = law_from_options(vars(args))
        spec = ControllerSpec(
            law=law, mode=args.mode, latency_budget=args.latency_budget,
            watchdog_timeout=args.watchdog_timeout, status_period=args.status_period,
            heartbeat_timeout=args.heartbeat_timeout,
            command_timeout=MASTER_COMMAND_TIMEOUT_S if args.command_timeout is None else args.command_timeout,
            force_tolerance=args.force_tolerance, startup_timeout=args.startup_timeout,
            reply_timeout=args.reply_timeout, max_late_fraction=args.max_late_fraction, shutdown=not args.keep_running,
            session=args.session)
        spec.validate()
    except ValueError as exc:
        raise UserError(str(exc)) from None
    return spec


def _bus_choice(args: argparse.Namespace) -> tuple[str | None, str | None]:
    if not args.bus:
        if args.controller is not None or args.controller_stdio is not None:
            return "rotorbus", f"check-controller-{os.getpid()}-{secrets.token_hex(3)}"
        return None, None
    interface, _, channel = args.bus.partition(":")
    if not interface:
        raise UserError(f"--bus must look like INTERFACE[:CHANNEL], got {args.bus!r}")
    return interface, channel or None


def _controller(args: argparse.Namespace, spec, interface: str | None, channel: str | None):  # type: ignore[no-untyped-def]
    """The controller to start for the check, or None."""
    from cosim.conformance import launcher

    if args.controller == "builtin":
        return launcher.builtin(spec, interface, channel)
    if args.controller is not None:
        argv = _split(args.controller, "--controller")
        return launcher.ProcessController(argv, launcher.bus_environment(interface, channel))
    if args.controller_stdio is not None:
        return launcher.bridged(_split(args.controller_stdio, "--controller-stdio"), interface, channel)
    return None


def _split(text: str, option: str) -> list[str]:
    try:
        argv = shlex.split(text)
    except ValueError as exc:
        raise UserError(f"{option}: cannot split {text!r}: {exc}") from None
    if not argv:
        raise UserError(f"{option} needs a program to run")
    if shutil.which(argv[0]) is None:
        raise UserError(f"{option}: no program {argv[0]!r} (not a path to an executable, nor on PATH)")
    return argv


def _list_checks() -> int:
    from cosim.conformance.registry import all_checks

    for c in all_checks():
        print(f"{c.name:<32} (section {c.section}) {c.rule}")
    return 0


def run(args: argparse.Namespace) -> int:
    from buscontract.busconfig import BusUnavailableError, open_bus
    from cosim.conformance.launcher import LaunchError
    from cosim.conformance.registry import select
    from cosim.conformance.runner import check_controller

    if args.list_checks:
        return _list_checks()
    spec = _spec(args)
    only = [n.strip() for n in (args.checks or "").split(",") if n.strip()]
    try:
        select(only)
    except ValueError as exc:
        raise UserError(f"--checks: {exc}") from None
    interface, channel = _bus_choice(args)
    controller = _controller(args, spec, interface, channel)
    try:
        bus = open_bus(interface, channel)
    except BusUnavailableError as exc:
        print(f"rotor-cosim check-controller: {exc}", file=sys.stderr)
        return 1
    try:
        report = check_controller(bus, spec, bus_name=str(bus.channel_info), controller=controller, only=only,
                                  bus_option=args.bus or "")
    except LaunchError as exc:
        print(f"rotor-cosim check-controller: {exc}", file=sys.stderr)
        return 1
    finally:
        bus.shutdown()
    if args.json:
        emit_json(report.to_dict())
    elif report.no_controller:
        print(report.no_controller)
    else:
        s = spec
        slot2 = "" if s.law.uniform_slots else (f" (slot 2: gamma = {s.gammas[1]:g} N/m^3, F_max = "
                                                f"{s.force_limits[1]:g} N, delay {s.delays[1]})")
        timing = (f"{s.mode} at {s.sample_rate:g} Hz" + (f", latency budget {s.latency_budget} samples"
                                                         if s.realtime else ""))
        print(f"check-controller on {report.bus}, contract '{report.contract}': gamma = {s.gammas[0]:g} N/m^3, "
              f"F_max = {s.force_limits[0]:g} N, delay {s.delays[0]} samples{slot2}, {timing}, watchdog "
              f"{s.watchdog:g} s, status every {s.status_period:g} s"
              + (f"; controller: {report.controller}" if report.controller else ""))
        print(report.text())
    return 0 if report.passed else 1
