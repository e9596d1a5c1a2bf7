"""Center Manifold Reduction: Hopf normal form, whirl/whip classification, predicted limit cycles."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from cosim.cli import UserError, add_scenario_arguments, emit_json, scenario_from_args

DEFAULT_ORDER = 11  # see README "CMR convergence": the 17.5 mm fold is within 4 % of its P=25 value


def parse_offsets(text: str) -> np.ndarray:
    """'-10:10:1' (start:stop:step, inclusive) or '-5,-1,1,5' -> array of rpm offsets."""
    try:
        if ":" in text:
            a, b, c = (float(v) for v in text.split(":"))
            if c <= 0 or b < a:
                raise ValueError
            return np.arange(a, b + 0.5 * c, c)
        return np.array([float(v) for v in text.split(",") if v.strip()])
    except ValueError:
        raise UserError(
            f"--speed-offsets-rpm {text!r}: expected START:STOP:STEP (STEP > 0) or a comma list, e.g. -10:10:1"
        ) from None


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_scenario_arguments(p)
    p.add_argument("--order", type=int, default=DEFAULT_ORDER,
                   help=f"odd expansion order P in [3, 41] (default {DEFAULT_ORDER})")
    p.add_argument("--gamma", type=float,
                   help="control coefficient gamma, N/m^3 (default: the scenario's control.gamma)")
    p.add_argument("--speed-offsets-rpm", default="-10:10:1", help="speeds around omega_w, rpm (default -10:10:1)")
    p.add_argument("--design-target", type=float, metavar="RMS",
                   help="also find the gamma that keeps the stable cycle RMS (fraction of c_r) below this target")
    p.add_argument("--design-offset-rpm", type=float, default=5.0, help="speed offset for --design-target (default 5)")
    p.add_argument("--json", action="store_true", help="print the results as one JSON object")
    p.add_argument("--plot", metavar="DIR", help="write cmr_branch.png and cmr_orbits.png to DIR")


def run(args: argparse.Namespace) -> int:
    from plant.cmr import CMRError, check_order
    from plant.model import build_model
    from plant.rotor_cmr import cmr_study, gamma_for_target_amplitude, gamma_for_type_change

    try:
        check_order(args.order)
    except CMRError as exc:
        raise UserError(f"--order: {exc}") from None
    offsets = parse_offsets(args.speed_offsets_rpm)
    model = build_model(scenario_from_args(args))
    study = cmr_study(model, order=args.order, gamma=args.gamma, offsets_rpm=offsets)
    d = study.to_dict()
    w = study.instability_speed_rad_s
    try:
        d["control"] = {"gamma_type_change": gamma_for_type_change(model, w, order=min(args.order, 5))}
        if args.design_target is not None:
            d["control"]["design"] = gamma_for_target_amplitude(
                model, w, args.design_offset_rpm, args.design_target, order=args.order
            )
    except CMRError as exc:
        raise UserError(str(exc)) from None
    if args.plot:
        from reports.cmr_plots import plot_branch, plot_orbits

        out = Path(args.plot)
        out.mkdir(parents=True, exist_ok=True)
        d["plots"] = [str(plot_branch(study, out / "cmr_branch.png")), str(plot_orbits(study, out / "cmr_orbits.png"))]
    if args.json:
        emit_json(d)
    else:
        print(format_report(d))
    return 0


def format_report(d: dict) -> str:
    nf = d["normal_form"]
    kind = "oil whirl (stable cycles)" if d["classification"] == "supercritical" else "oil whip (unstable cycles)"
    lines = [
        f"instability speed   {d['instability_speed_rpm']:.3f} rpm ({d['instability_speed_rad_s']:.6f} rad/s), "
        f"gamma = {d['gamma']:g} N/m^3, order P = {d['order']}",
        f"normal form         b1 = {nf['b1']:+.3e}  b2 = {nf['b2']:.4f}  c1 = {nf['c1']:+.5g}  c2 = {nf['c2']:+.5g}"
        + (f"  d1 = {nf['d1']:+.5g}  d2 = {nf['d2']:+.5g}" if "d1" in nf else "")
        + "  (1/s; amplitude in c_r RMS)",
        f"bifurcation         {d['classification']}: {kind}",
    ]
    f = d["fold"]
    lines.append(
        "fold of cycles      none" if f is None
        else f"fold of cycles      at {f['speed_offset_rpm']:+.3f} rpm, "
        f"amplitude {f['amplitude_rms_bearing1']:.4f} c_r RMS"
    )
    if "control" in d:
        lines.append(f"control             c1 changes sign at gamma = {d['control']['gamma_type_change']:.4g} N/m^3")
        des = d["control"].get("design")
        if des and des["cycle"]:
            lines.append(
                f"design              gamma = {des['gamma']:.4g} N/m^3 keeps RMS <= "
                f"{des['target_amplitude_rms_bearing1']}"
                f" at {des['speed_offset_rpm']:+g} rpm; peak actuator force {des['peak_control_force_n']:.4g} N"
            )
    if d.get("series_radius_amplitude"):
        lines.append(
            f"series radius       a < {d['series_radius_amplitude']:.4f} (ratio test); '*' marks cycles beyond it"
        )
    lines.append("  dOmega(rpm)  RMS/c_r   eps_max   f(Hz)     stable")
    for b in d["branch"]:
        mark = "*" if b["within_series_radius"] is False else ""
        lines.append(
            f"  {b['speed_offset_rpm']:+9.2f}  {b['amplitude_rms_bearing1']:.5f}  {b['eccentricity_max_bearing1']:.5f}"
            f"  {b['frequency_hz']:.4f}  {'yes' if b['stable'] else 'no'}{mark}"
        )
    for p in d.get("plots", []):
        lines.append(f"wrote {p}")
    return "\n".join(lines)
