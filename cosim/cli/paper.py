"""Regenerate the paper's results (Figs. 3-8) as PNG + CSV/JSON, with a report of the agreement measured."""

from __future__ import annotations

import argparse

from cosim.cli import add_scenario_arguments, emit_json, output_dir, progress_wanted, scenario_from_args
from cosim.errors import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_scenario_arguments(p)
    p.add_argument("--out", default="logs/paper", help="output folder (default logs/paper)")
    p.add_argument("--max-cycles", type=int, default=60, help="continuation steps per bearing length (default 60)")
    p.add_argument("--transient-s", type=float, default=6.0, help="simulated time per transient, s (default 6)")
    p.add_argument("--json", action="store_true", help="print the measured agreement as JSON")


def run(args: argparse.Namespace) -> int:
    from reports.paper import regenerate

    if not 1 <= args.max_cycles <= 2000:
        raise UserError(f"--max-cycles {args.max_cycles} must be in [1, 2000]")
    if not 0.1 <= args.transient_s <= 600:
        raise UserError(f"--transient-s {args.transient_s} must be in [0.1, 600]")
    out = output_dir(args.out, "--out")
    report = regenerate(scenario_from_args(args), out, max_cycles=args.max_cycles, transient_s=args.transient_s,
                        progress=progress_wanted(args))
    if args.json:
        emit_json(report)
    else:
        print((out / "REPORT.md").read_text())
        print("files written:")
        for f in report["files"]:
            print(f"  {f}")
    return 0
