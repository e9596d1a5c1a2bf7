"""Center Manifold Reduction: Hopf normal form, whirl/whip classification, predicted limit cycles."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from cosim.cli import add_scenario_arguments, emit_json, scenario_from_args
from cosim.cli.design import actuator_from_args, add_actuator_arguments
from cosim.errors import UserError

DEFAULT_TIME_BUDGET_S = 60.0  # of the adaptive order (see README "CMR convergence")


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
    p.add_argument("--order", type=int, default=None,
                   help="odd expansion order P in [3, 41] (default: adaptive, raised until the fold and the "
                   "cycles stop moving)")
    p.add_argument("--fold-tol-rpm", type=float, default=1e-3,
                   help="adaptive order: tolerance on the fold's speed, rpm (default 1e-3)")
    p.add_argument("--amplitude-tol", type=float, default=1e-4,
                   help="adaptive order: tolerance on each cycle's RMS amplitude, fraction of c_r (default 1e-4)")
    p.add_argument("--time-budget", type=float, default=DEFAULT_TIME_BUDGET_S, metavar="S",
                   help=f"adaptive order: CPU-time budget, s (default {DEFAULT_TIME_BUDGET_S:g})")
    p.add_argument("--gamma", type=float,
                   help="control coefficient gamma, N/m^3 (default: the scenario's control.gamma)")
    p.add_argument("--speed-offsets-rpm", default="-10:10:1", help="speeds around omega_w, rpm (default -10:10:1)")
    p.add_argument("--design-target", type=float, metavar="RMS",
                   help="also find the gamma that keeps the stable cycle RMS (fraction of c_r) below this target")
    p.add_argument("--design-offset-rpm", type=float, default=5.0, help="speed offset for --design-target (default 5)")
    add_actuator_arguments(p)
    p.add_argument("--json", action="store_true", help="print the results as one JSON object")
    p.add_argument("--plot", metavar="DIR", help="write cmr_branch.png and cmr_orbits.png to DIR")


def run(args: argparse.Namespace) -> int:
    from plant.cmr import CMRError, OrderControl, check_order
    from plant.cmr_study import cmr_study
    from plant.gamma_design import gamma_for_target_amplitude, gamma_for_type_change
    from plant.model import build_model

    try:
        if args.order is not None:
            check_order(args.order)
        control = OrderControl(fold_tol_rpm=args.fold_tol_rpm, amplitude_tol=args.amplitude_tol,
                               time_budget_s=args.time_budget)
    except CMRError as exc:
        raise UserError(f"--order/--fold-tol-rpm/--amplitude-tol/--time-budget: {exc}") from None
    offsets = parse_offsets(args.speed_offsets_rpm)
    actuator = actuator_from_args(args)
    model = build_model(scenario_from_args(args))
    try:
        study = cmr_study(model, order=args.order, gamma=args.gamma, offsets_rpm=offsets, control=control,
                          actuator=actuator)
    except CMRError as exc:
        raise UserError(str(exc)) from None
    d = study.to_dict()
    d["actuator"] = None if actuator is None else actuator.to_dict()
    w = study.instability_speed_rad_s
    try:
        d["control"] = {"gamma_type_change": gamma_for_type_change(model, w, order=min(args.order or 5, 5),
                                                                   actuator=actuator)}
        if args.design_target is not None:
            d["control"]["design"] = gamma_for_target_amplitude(
                model, w, args.design_offset_rpm, args.design_target, order=args.order or 11, actuator=actuator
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


# table marks for PredictedCycle.invalid_reasons: (code, word in the reason, legend)
REASON_CODES = (
    ("r", "series radius", "a/rho >= 1 (outside the series radius rho)"),
    ("w", "bearing wall", "eps_max >= 1 (through the bearing wall)"),
    ("f", "whirl frequency", "f far from the whirl frequency"),
    ("c", "not converged", "est.err > 10 % of the RMS (not converged in the order)"),
)


def _order_line(d: dict) -> str:
    conv = d.get("convergence")
    if not conv:
        return f"order P = {d['order']} (fixed)"
    parts = []
    if conv["fold"]:
        f = conv["fold"]
        parts.append(f"fold at P = {f['order']}, est. error {f['error_rpm']:.1g} rpm")
    orders = conv["cycles"]["orders"]
    if orders:
        parts.append(f"cycles at P = {min(orders)}..{max(orders)}, est. error <= {conv['cycles']['max_error_rms']:.1g}"
                     " c_r")
    state = "converged" if conv["converged"] else "NOT converged within the tolerances/time budget"
    tol = conv["tolerances"]
    return (f"order P adaptive: {'; '.join(parts) or 'no cycles'} ({state}: {tol['fold_rpm']:g} rpm, "
            f"{tol['amplitude_rms']:g} c_r, {tol['time_budget_s']:g} s CPU)")


def format_report(d: dict) -> str:
    nf = d["normal_form"]
    kind = "oil whirl (stable cycles)" if d["classification"] == "supercritical" else "oil whip (unstable cycles)"
    lines = [
        f"instability speed   {d['instability_speed_rpm']:.3f} rpm ({d['instability_speed_rad_s']:.6f} rad/s), "
        f"gamma = {d['gamma']:g} N/m^3",
        f"expansion           {_order_line(d)}",
        "actuator            continuous cubic force" if not d.get("actuator") else
        f"actuator            cubic force through a ZOH + {d['actuator']['delay_samples']}-sample delay at "
        f"{d['actuator']['sample_rate_hz']:g} Hz (lag {d['actuator']['lag_s'] * 1e3:.3g} ms)",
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
        + (f" (P = {f['order']}, est. error {f['error_rpm']:.1g} rpm)" if "error_rpm" in f else "")
        + ("" if f.get("valid", True) else "  * NOT valid: outside the series radius or not converged")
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
    lines.append("  dOmega(rpm)  RMS/c_r   eps_max    f(Hz)  stable    a     a/rho   P   est.err")
    reasons: dict[str, int] = {}
    for b in d["branch"]:
        rho = b.get("series_radius_amplitude")
        ratio = f"{b['normal_form_amplitude'] / rho:6.3f}" if rho else "     -"
        err = b.get("error_rms_estimate")
        codes = "".join(code for code, word, _ in REASON_CODES
                        if any(word in why for why in b.get("invalid_reasons", [])))
        mark = f" *{codes}" if not b.get("valid", True) else ""
        for code in codes:
            reasons[code] = 1
        lines.append(
            f"  {b['speed_offset_rpm']:+9.2f}  {b['amplitude_rms_bearing1']:8.5f} {b['eccentricity_max_bearing1']:8.5f}"
            f" {b['frequency_hz']:8.4f}  {'yes' if b['stable'] else 'no ':>4}  {b['normal_form_amplitude']:.4f} {ratio}"
            f"  {b.get('order') or '':>2}  {'-' if err is None else f'{err:.1e}':>7}{mark}"
        )
    if reasons:
        lines.append("  * not a valid prediction: "
                     + "; ".join(f"{code} {text}" for code, _, text in REASON_CODES if code in reasons))
    for p in d.get("plots", []):
        lines.append(f"wrote {p}")
    return "\n".join(lines)
