"""Conformance check of a lock-step controller on a CAN bus: each contract rule, passed or failed.

Checks whatever controller listens on ``--bus`` (started by you, e.g. on an ECU or a board on vcan0), or
starts one: ``--controller builtin`` (``rotor-cosim controller`` with the same law), or
``--controller-stdio "PROGRAM ARGS"`` (a program speaking struct canfd_frame records on stdin/stdout, such as
``examples/c_controller/build/rotor_ctrl --stdio ...``, bridged onto the bus). Tell it the law the controller
was configured with (--gamma, --force-limit, --delay-samples) and its timing (--watchdog-timeout,
--status-period). Exit code 0 when every check passed, 1 otherwise, 2 for bad input.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import secrets
import shlex
import subprocess
import sys

from cosim.cli import emit_json
from cosim.errors import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bus", metavar="I[:C]",
                   help="python-can bus, e.g. socketcan:vcan0 or rotorbus:rig1 (default: python-can config, else "
                        "rotorbus:rotor; a private rotorbus channel when --controller/--controller-stdio starts one)")
    law = p.add_argument_group("the controller's configuration (what its answers are judged against)")
    law.add_argument("--gamma", type=float, required=True, metavar="G", help="cubic gain, N/m^3 (<= 0)")
    law.add_argument("--force-limit", type=float, required=True, metavar="F", help="F_max, N")
    law.add_argument("--delay-samples", type=int, default=0, metavar="N", help="sampling delay, samples (default 0)")
    law.add_argument("--sample-rate", type=float, default=5000.0, metavar="HZ",
                     help="sample rate announced in PlantStatus, Hz (default 5000)")
    law.add_argument("--watchdog-timeout", type=float, default=1.0, metavar="S",
                     help="the controller's watchdog timeout, s (default 1, the lock-step default)")
    law.add_argument("--status-period", type=float, default=0.1, metavar="S",
                     help="the controller's ControllerStatus period, s (default 0.1 = the DBC cycle time)")
    chk = p.add_argument_group("checker")
    chk.add_argument("--force-tolerance", type=float, default=0.0, metavar="N",
                     help="accepted force difference, N (default 0: bit for bit with the reference law)")
    chk.add_argument("--startup-timeout", type=float, default=10.0, metavar="S",
                     help="wait this long for the first ControllerStatus, s (default 10)")
    chk.add_argument("--reply-timeout", type=float, default=2.0, metavar="S",
                     help="wait this long for each command, s (default 2)")
    chk.add_argument("--session", type=int, default=None, metavar="ID",
                     help="the session of a controller started with --session ID (1..65535; no PairRequest "
                          "then); default: a random one, which a free controller pairs with")
    chk.add_argument("--keep-running", action="store_true",
                     help="do not send PlantStatus STOP at the end (the shutdown check is skipped)")
    start = p.add_mutually_exclusive_group()
    start.add_argument("--controller", choices=["builtin"],
                       help="start the built-in controller with this configuration on the bus")
    start.add_argument("--controller-stdio", metavar="'PROGRAM ARGS'",
                       help="start PROGRAM (CAN frames on stdin/stdout) bridged onto the bus")
    p.add_argument("--json", action="store_true", help="print the report as JSON")


def _spec(args: argparse.Namespace):
    from cosim.conformance.checker import ControllerSpec

    spec = ControllerSpec(
        gamma=args.gamma, force_limit=args.force_limit, delay_samples=args.delay_samples,
        sample_rate=args.sample_rate, watchdog_timeout=args.watchdog_timeout, status_period=args.status_period,
        force_tolerance=args.force_tolerance, startup_timeout=args.startup_timeout,
        reply_timeout=args.reply_timeout, shutdown=not args.keep_running)
    try:
        spec.validate()
    except ValueError as exc:
        raise UserError(str(exc)) from None
    return spec


def _bus_choice(args: argparse.Namespace) -> tuple[str | None, str | None]:
    if not args.bus:
        if args.controller or args.controller_stdio:
            return "rotorbus", f"check-controller-{os.getpid()}-{secrets.token_hex(3)}"
        return None, None
    interface, _, channel = args.bus.partition(":")
    if not interface:
        raise UserError(f"--bus must look like INTERFACE[:CHANNEL], got {args.bus!r}")
    return interface, channel or None


def _start(args: argparse.Namespace, spec, interface: str | None, channel: str | None):
    """The controller process to start, or None; returns an object with stop() -> exit code."""
    from buscontract.busconfig import open_bus

    if args.controller == "builtin":
        from controller.launch import ControllerOptions, ControllerProcess

        opts = ControllerOptions(spec.law(), watchdog_timeout=spec.watchdog_timeout,
                                 status_period=spec.status_period, bus_interface=interface, bus_channel=channel)
        return _Builtin(ControllerProcess(opts).start())
    if args.controller_stdio:
        from cosim.conformance.stdio_bridge import StdioBridge

        argv = shlex.split(args.controller_stdio)
        bus = open_bus(interface, channel)
        try:
            return _Bridged(StdioBridge(argv, bus).start(), bus)
        except OSError as exc:
            bus.shutdown()
            raise UserError(f"--controller-stdio: cannot start {argv[0]!r}: {exc.strerror}") from None
    return None


class _Builtin:
    def __init__(self, ctrl) -> None:
        self.ctrl = ctrl

    def stop(self, wait_s: float) -> int:
        proc = self.ctrl.proc
        try:
            return proc.wait(timeout=wait_s)  # it ends by itself after PlantStatus STOP
        except subprocess.TimeoutExpired:
            proc.terminate()
            return proc.wait(timeout=10)


class _Bridged:
    def __init__(self, bridge, bus) -> None:
        self.bridge, self.bus = bridge, bus

    def stop(self, wait_s: float) -> int:
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.bridge.proc.wait(timeout=wait_s)
        code = self.bridge.stop()
        self.bus.shutdown()
        return code


def run(args: argparse.Namespace) -> int:
    from buscontract.busconfig import BusUnavailableError, open_bus
    from cosim.conformance.checker import CheckResult, check_controller

    spec = _spec(args)
    if args.session is not None and not 1 <= args.session <= 65535:
        raise UserError(f"--session must be in [1, 65535], got {args.session}")
    interface, channel = _bus_choice(args)
    try:
        bus = open_bus(interface, channel)
    except BusUnavailableError as exc:
        print(f"rotor-cosim check-controller: {exc}", file=sys.stderr)
        return 1
    started = None
    try:
        started = _start(args, spec, interface, channel)
        report = check_controller(bus, spec, bus_name=str(bus.channel_info), session=args.session)
    finally:
        code = started.stop(5.0 if spec.shutdown else 0.0) if started is not None else None
        bus.shutdown()
    if code is not None and spec.shutdown:
        shutdown = report.result("shutdown")
        if shutdown.passed and code != 0:
            report.results[report.results.index(shutdown)] = CheckResult(
                "shutdown", False, "", "the controller process", "exit code 0", f"exit code {code}")
        elif shutdown.passed:
            shutdown.summary += "; process exit code 0"
    if args.json:
        emit_json(report.to_dict())
    else:
        s = spec
        print(f"check-controller on {report.bus}, contract '{report.contract}': gamma = {s.gamma:g} N/m^3, "
              f"F_max = {s.force_limit:g} N, delay {s.delay_samples} samples, watchdog {s.watchdog_timeout:g} s, "
              f"status every {s.status_period:g} s")
        print(report.text())
    return 0 if report.passed else 1
