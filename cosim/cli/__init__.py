"""The ``rotor-cosim`` command line: thin subcommands over the packages' Python APIs."""

from __future__ import annotations

import argparse
import importlib
import json
import os
import re
import sys
from collections.abc import Callable
from pathlib import Path

from cosim.errors import CliError, RunFailed, UserError

__all__ = ["CliError", "RunFailed", "UserError", "add_scenario_arguments", "emit_json", "main", "output_dir",
           "progress_wanted", "scenario_from_args"]


# subcommand name -> (module, help); each module has add_arguments(parser) (or build_parser(parser))
# and run(args) -> int
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "stability": ("cosim.cli.stability", "equilibrium, instability speed, Campbell diagram"),
    "cmr": ("cosim.cli.cmr", "center manifold reduction: normal form, whirl/whip, predicted limit cycles"),
    "simulate": ("cosim.cli.simulate", "transient simulation of the full nonlinear model"),
    "continue": ("cosim.cli.continuation",
                 "continuation of the limit cycles (collocation, Floquet), seeded from the CMR"),
    "paper": ("cosim.cli.paper", "regenerate the paper's Figs. 3-8 with data and an agreement report"),
    "build-fmu": ("fmu_export.cli", "write the plant as an FMI 2.0 co-simulation FMU"),
    "run": ("cosim.cli.run", "co-simulation: FMU plant + controller over CAN, MCAP log, CMR reference"),
    "design": ("cosim.cli.design", "actuator design chart: whirl/whip over a scenario key and gamma, with the force"),
    "sweep": ("cosim.cli.sweep", "actuator sizing sweep over gamma, force limit, rate, delay, speed"),
    "replay": ("cosim.cli.replay", "replay an MCAP log: info, plots, controller regression, bus, compare, export"),
    "controller": ("controller.cli", "run the cubic foundation-actuator controller on a CAN bus"),
    "check-controller": ("cosim.cli.check_controller", "conformance check of a controller on a CAN bus"),
    "wiretime": ("buscontract.wiretime", "CAN wire-time and bus-load check of the frame plan"),
}


# argparse's own pattern knows "-5" and "-.5" but not "-8e13" or "-2:8:2"
NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?([:,][-+\d.eE:,]*)?$")


def add_scenario_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", metavar="FILE", help="scenario TOML (SI units); default: the packaged paper scenario")
    p.add_argument("--set", dest="overrides", metavar="KEY=VALUE", action="append", default=[],
                   help="override a scenario value, e.g. --set bearing.length=0.0175 (repeatable)")


def scenario_from_args(args: argparse.Namespace):
    from plant.scenario import ScenarioError, resolve_scenario

    try:
        return resolve_scenario(args.scenario, args.overrides)
    except ScenarioError as exc:
        raise UserError(str(exc)) from None


def output_dir(path: str | Path, option: str = "--plot") -> Path:
    """A folder to write into, created if missing; refused (before any work) if it is a file."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UserError(f"{option} {str(p)!r} is a file, not a folder")
    if not p.parent.is_dir():
        raise UserError(f"{option} {str(p)!r}: folder {str(p.parent)!r} does not exist")
    return p


def progress_wanted(args: argparse.Namespace) -> bool:
    """Progress on stderr only for a person watching: stderr a terminal, no --json, not in CI."""
    return sys.stderr.isatty() and not getattr(args, "json", False) and not os.environ.get("CI")


def emit_json(obj) -> None:
    json.dump(obj, sys.stdout, indent=2, default=_json_default)
    sys.stdout.write("\n")


def _json_default(o):
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, complex):
        return [o.real, o.imag]
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


def build_parser(extra: dict[str, tuple[str, str]] | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rotor-cosim",
        description="Predict and control oil whirl / oil whip in rotors on fluid-film bearings, "
        "and rehearse the actuator in a CAN co-simulation.",
    )
    parser.add_argument("--version", action="version", version=f"rotor-cosim {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in {**SUBCOMMANDS, **(extra or {})}.items():
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name and module.startswith(exc.name):
                continue  # that part of the tool is not installed in this checkout
            raise
        p = sub.add_parser(name, help=help_text, description=(mod.__doc__ or help_text).strip().splitlines()[0])
        p._negative_number_matcher = NEGATIVE_NUMBER  # "--gamma -8e13" is a value, not an option
        (getattr(mod, "add_arguments", None) or mod.build_parser)(p)
        p.set_defaults(_run=mod.run)
    return parser


def _version() -> str:
    import importlib.metadata as md

    try:
        return md.version("rotor-cosim")
    except md.PackageNotFoundError:
        return "unknown (not installed)"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    command = "COMMAND"
    try:
        args = parser.parse_args(argv)
        command = args.command or command
        run: Callable[[argparse.Namespace], int] | None = getattr(args, "_run", None)
        if run is None:
            parser.print_help()
            return 2
        return int(run(args) or 0)
    except BrokenPipeError:  # e.g. `rotor-cosim cmr | head`: the reader went away
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print(f"rotor-cosim {command}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        if not isinstance(exc, CliError):  # isinstance honours the registered ScenarioError
            raise
        print(f"rotor-cosim {command}: error: {exc}", file=sys.stderr)
        return getattr(exc, "exit_code", CliError.exit_code)


if __name__ == "__main__":
    sys.exit(main())
