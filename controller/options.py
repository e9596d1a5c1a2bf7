"""The controller's command line as one table: parsed by ``rotor-cosim controller``, written by the master.

:data:`OPTIONS` (with the law's own :data:`controller.law.LAW_OPTIONS`) is the only list of the controller's
options: :func:`add_arguments` builds the argparse groups from it, :func:`from_namespace` turns parsed
arguments into :class:`ControllerOptions`, and :meth:`ControllerOptions.argv` writes the same options back
as the arguments of a child process (the master's launch). Ranges are checked where the value is defined:
the law's in :mod:`controller.law`, the others here.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from controller.law import LAW_OPTIONS, ControlLaw, LawError, law_argv, law_from_options, parse_option

HEARTBEAT_TIMEOUT = 3.0  # default: a bound controller ends after this long without PlantStatus [s]
WATCHDOG_MAX = 3600.0  # [s]
SESSION_MAX = 0xFFFF
MODES = ("lockstep", "realtime")


@dataclass(frozen=True)
class ControllerOptions:
    """Everything ``python -m controller`` takes, as one parameter set (the law is one record)."""

    law: ControlLaw
    mode: str = "lockstep"
    watchdog_timeout: float | None = None  # [s]; None: 1 s lock-step, max(0.05 s, 20 samples) real time
    status_period: float = 0.1  # [s]; 0: only at start and exit
    bus_interface: str | None = None
    bus_channel: str | None = None
    bus_context: str | None = None
    stats_json: Path | None = None
    cpu: int | None = None
    rt_priority: int | None = None  # SCHED_FIFO priority (1..99) where the OS grants it
    session: int | None = None  # the master's session id; None: pair on request
    heartbeat_timeout: float | None = None  # [s]; None: HEARTBEAT_TIMEOUT
    parent_pid: int | None = None  # exit when this process ends (ControllerProcess sets it)
    json: bool = True  # print the exit statistics as one JSON line (the master reads it)

    def argv(self) -> list[str]:
        """The command-line arguments (without the program), from the one option table."""
        out = law_argv(self.law)
        for opt in OPTIONS:
            value = getattr(self, opt.dest)
            if opt.kind == "flag":
                out += [opt.flag] if value else []
            elif value is not None:
                out += [opt.flag, repr(value) if isinstance(value, float) else str(value)]
        return out


@dataclass(frozen=True)
class Option:
    """One non-law option: ``kind`` float | int | str | path | choice | flag, range [lo, hi] (``lo_open``: (lo, hi])."""

    flag: str
    kind: str
    group: str
    help: str
    metavar: str | None = None
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    unit: str = ""
    choices: tuple[str, ...] = ()

    @property
    def dest(self) -> str:
        return self.flag.lstrip("-").replace("-", "_")

    def parse(self, raw: str) -> Any:
        if self.kind == "str":
            return raw
        if self.kind == "path":
            return Path(raw)
        if self.kind == "choice":
            return raw  # argparse's own choices check names the allowed values
        integer = self.kind == "int"
        left = "(" if self.lo_open else "["
        text = (f"must be {'an integer' if integer else 'a number'} in {left}{self.lo:.10g}, {self.hi:.10g}]"
                f"{(' ' + self.unit) if self.unit else ''}, got {raw!r}")
        try:
            value = int(raw) if integer else float(raw)
        except ValueError:
            raise argparse.ArgumentTypeError(text) from None
        lo_ok = value > self.lo if self.lo_open else value >= self.lo  # type: ignore[operator]
        if not (math.isfinite(value) and lo_ok and value <= self.hi):  # type: ignore[operator]
            raise argparse.ArgumentTypeError(text)
        return value


BUS, TIMING, PAIRING, OUTPUT = ("bus selection (default: python-can config, else rotorbus)", "timing",
                                "pairing and lifetime (docs/bus.md, Sessions)", "output")

#: The controller's options besides the law (ControllerOptions' fields, in this order).
OPTIONS: tuple[Option, ...] = (
    Option("--mode", "choice", TIMING, "lockstep: the master waits for each command; realtime: each measurement "
           "answered at once, applied by the master after its latency budget", choices=MODES),
    Option("--watchdog-timeout", "float", TIMING, "failsafe after S seconds without measurements "
           "(default 1 s lock-step, max(0.05, 20/HZ) real time)", "S", 0.0, WATCHDOG_MAX, True, "s"),
    Option("--status-period", "float", TIMING, "ControllerStatus period in s (0: only at start and exit)", "S",
           0.0, 3600.0, False, "s"),
    Option("--bus-interface", "str", BUS, "python-can interface, e.g. rotorbus or socketcan", "I"),
    Option("--bus-channel", "str", BUS, "channel, e.g. rotor or vcan0", "C"),
    Option("--bus-context", "str", BUS, "section of the python-can config file (~/can.conf) to use", "NAME"),
    Option("--stats-json", "path", OUTPUT, "also write the exit statistics to PATH", "PATH"),
    Option("--cpu", "int", TIMING, "pin this process to CPU K (lock-step hand-offs are cheaper)", "K", 0, 4095),
    Option("--rt-priority", "int", TIMING, "run under SCHED_FIFO at priority P where the OS grants it (the "
           "statistics' 'scheduling' says what was granted)", "P", 1, 99),
    Option("--session", "int", PAIRING, "serve only the master of this session id (1..65535; the master passes it "
           "to the controller it starts); default: pair with the first master that asks for a free controller",
           "ID", 1, SESSION_MAX),
    Option("--heartbeat-timeout", "float", PAIRING, "once paired, exit (code 1) after S s without a PlantStatus of "
           f"the master (default {HEARTBEAT_TIMEOUT:g})", "S", 0.0, 3600.0, True, "s"),
    Option("--parent-pid", "int", PAIRING, "exit when process PID (the master that started this controller) ends, "
           "by any signal (Linux parent-death signal)", "PID", 1, 2**22),
    Option("--json", "flag", OUTPUT, "print the exit statistics as one JSON line (default: a table)"),
)

def _law_type(opt) -> Callable[[str], Any]:
    def parse(raw: str) -> Any:
        try:
            return parse_option(opt, raw)
        except LawError as exc:
            raise argparse.ArgumentTypeError(str(exc).removeprefix(f"{opt.flag} ")) from None

    parse.__name__ = opt.dest
    return parse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The controller's options on ``parser``, from the table (the law's first)."""
    law = parser.add_argument_group("control law f = sat(gamma*u_yf^3, +-F_max), delayed")
    for opt in LAW_OPTIONS:
        required = opt.slot in (0, None) and opt.default is None
        law.add_argument(opt.flag, dest=opt.dest, metavar=opt.metavar, required=required, default=opt.default,
                         type=_law_type(opt), help=opt.help)
    groups: dict[str, argparse._ArgumentGroup] = {}
    for opt in OPTIONS:
        group = groups.get(opt.group) or groups.setdefault(opt.group, parser.add_argument_group(opt.group))
        if opt.kind == "flag":
            group.add_argument(opt.flag, dest=opt.dest, action="store_true", help=opt.help)
            continue
        default = {"--mode": "lockstep", "--status-period": 0.1}.get(opt.flag)
        group.add_argument(opt.flag, dest=opt.dest, metavar=opt.metavar, default=default, type=opt.parse,
                           help=opt.help, **({"choices": opt.choices} if opt.kind == "choice" else {}))


def from_namespace(args: argparse.Namespace) -> ControllerOptions:
    """Parsed arguments as ControllerOptions (LawError when the law's values do not make a law)."""
    values = vars(args)
    law = law_from_options({o.dest: values.get(o.dest) for o in LAW_OPTIONS})
    return ControllerOptions(law, **{o.dest: values.get(o.dest) for o in OPTIONS
                                     if not (o.kind == "flag" and values.get(o.dest) is None)})
