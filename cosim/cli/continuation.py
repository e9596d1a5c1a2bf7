"""Numerical continuation of the limit cycles born at omega_w (collocation + Floquet), seeded from the CMR."""

from __future__ import annotations

import argparse
from pathlib import Path

from cosim.cli import add_scenario_arguments, emit_json, scenario_from_args
from cosim.errors import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_scenario_arguments(p)
    p.add_argument("--gamma", type=float, help="control coefficient, N/m^3 (default: scenario control.gamma)")
    p.add_argument("--max-cycles", type=int, default=100, help="continuation steps (default 100)")
    p.add_argument("--range-rpm", default="-20:20", help="speed-offset window LOW:HIGH, rpm (default -20:20)")
    p.add_argument("--seed-offset-rpm", type=float, help="where to seed from the CMR (default +/-1 rpm)")
    p.add_argument("--ntst", type=int, default=60,
                   help="collocation intervals (default 60; a seed that fails is retried at twice this)")
    p.add_argument("--wall", type=float, default=0.9, help="stop when a journal's eccentricity reaches this")
    p.add_argument("--json", action="store_true", help="print the branch as JSON")
    p.add_argument("--plot", metavar="DIR", help="write continuation.png (continuation over the CMR) to DIR")


def run(args: argparse.Namespace) -> int:
    from plant.linear import instability_speed
    from plant.model import build_model
    from plant.rotor_continuation import continue_rotor_cycles, continue_rotor_equilibria

    try:
        lo, hi = (float(v) for v in args.range_rpm.split(":"))
        if not lo < hi:
            raise ValueError
    except ValueError:
        raise UserError(f"--range-rpm {args.range_rpm!r}: expected LOW:HIGH with LOW < HIGH, e.g. -20:20") from None
    if not 1 <= args.max_cycles <= 5000:
        raise UserError(f"--max-cycles {args.max_cycles} must be in [1, 5000]")
    if not 8 <= args.ntst <= 400:
        raise UserError(f"--ntst {args.ntst} must be in [8, 400]")
    if not 0.0 < args.wall <= 1.0:
        raise UserError(f"--wall {args.wall} must be in (0, 1]")
    if args.seed_offset_rpm is not None and not lo <= args.seed_offset_rpm <= hi:
        raise UserError(f"--seed-offset-rpm {args.seed_offset_rpm} must lie in --range-rpm [{lo:g}, {hi:g}]")
    model = build_model(scenario_from_args(args))
    w = instability_speed(model).speed_rad_s
    try:
        br = continue_rotor_cycles(model, gamma=args.gamma, omega_w=w, seed_offset_rpm=args.seed_offset_rpm,
                                   p_range_rpm=(lo, hi), max_steps=args.max_cycles, wall=args.wall, ntst=args.ntst)
        # the Hopf point as located by continuing the equilibrium (an independent check on omega_w)
        eqc = continue_rotor_equilibria(model, omega_w=w, gamma=args.gamma, range_rpm=(lo, hi))
    except (ValueError, RuntimeError) as exc:  # ContinuationError, CMRError, bad options
        raise UserError(str(exc)) from None
    d = {"instability_speed_rad_s": w, **br.to_dict()}
    d["equilibrium_branch"] = {k: eqc[k] for k in ("points", "status", "status_message", "range_rpm", "hopf_points",
                                                   "folds")}
    if eqc["hopf_points"]:
        hopf = [{"type": "hopf", "speed_offset_rpm": h["speed_offset_rpm"], "amplitude_rms_bearing1": 0.0}
                for h in eqc["hopf_points"]]
        d["special_points"] = hopf + [sp for sp in d["special_points"] if sp["type"] != "hopf"]
    if args.plot:
        from reports.continuation_plots import plot_continuation

        out = Path(args.plot)
        out.mkdir(parents=True, exist_ok=True)
        d["plots"] = [str(plot_continuation(model, w, br, out / "continuation.png", gamma=args.gamma))]
    if args.json:
        emit_json(d)
        return 0
    print(f"{len(br.points)} cycles; instability speed {w * 30 / 3.141592653589793:.3f} rpm; "
          f"seeded at {br.seed_offset_rpm:+g} rpm, NTST {br.ntst}"
          + (f" after {len(br.attempts)} failed attempt(s)" if br.attempts else ""))
    print("  dOmega(rpm)  RMS/c_r   eps_max   period(s)   stable  max|mu|")
    for pt in br.points[:: max(1, len(br.points) // 25)]:
        print(f"  {pt['speed_offset_rpm']:+9.3f}  {pt['amplitude_rms_bearing1']:.5f}  "
              f"{pt['eccentricity_max_bearing1']:.5f}  {pt['period_s']:.7f}  {'yes' if pt['stable'] else 'no ':>3}"
              f"    {pt['floquet_max_abs']:.5f}")
    for sp in d["special_points"]:
        where = "equilibrium" if sp["type"] == "hopf" else "cycles"
        located = "" if sp.get("located", True) else ", not located"
        print(f"special point  {sp['type']:<16} at {sp['speed_offset_rpm']:+.5f} rpm, "
              f"RMS {sp['amplitude_rms_bearing1']:.5f} c_r ({where}{located})")
    if not any(sp["type"] == "hopf" for sp in d["special_points"]):
        print(f"no Hopf point on the equilibrium branch over [{lo:g}, {hi:g}] rpm")
    print(f"end: {br.message}")
    for p in d.get("plots", []):
        print(f"wrote {p}")
    return 0
