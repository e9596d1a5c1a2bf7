"""Actuator design chart: the whirl/whip boundary over a scenario key and gamma, with the force it costs."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from cosim.cli import add_scenario_arguments, emit_json, scenario_from_args
from cosim.errors import UserError

DEFAULT_ORDER = 7  # the chart's order P: (P + 1) / 2 reductions per key value; see README "design"
DEFAULT_GAMMA_RANGE = "-1e14:1e13"


def _floats(text: str, n: int, option: str, example: str) -> list[float]:
    parts = text.split(":")
    try:
        vals = [float(v) for v in parts]
    except ValueError:
        vals = []
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise UserError(f"{option}{text!r}: expected {example}" if option.endswith("=")
                        else f"{option} {text!r}: expected {example}")
    return vals


def parse_vary(text: str, scenario=None) -> tuple[str, np.ndarray]:
    """'bearing.length=0.0175:0.0200:0.00025' -> (key, inclusive grid); the key must be one of ``scenario``'s."""
    from plant.design import DesignError, check_key, inclusive_range

    key, sep, rng = text.partition("=")
    if not sep:
        raise UserError(f"--vary {text!r}: expected KEY=START:STOP:STEP, e.g. bearing.length=0.0175:0.0200:0.00025")
    key = key.strip()
    try:
        check_key(key, scenario)
        a, b, c = _floats(rng, 3, f"--vary {key}=", "START:STOP:STEP, e.g. 0.0175:0.0200:0.00025")
        return key, inclusive_range(a, b, c, f"--vary {key}")
    except DesignError as exc:
        raise UserError(str(exc)) from None


def parse_gamma_range(text: str, points: int) -> np.ndarray:
    lo, hi = _floats(text, 2, "--gamma-range", "LOW:HIGH in N/m^3, e.g. --gamma-range=-2e13:1e13")
    if not hi > lo:
        raise UserError(f"--gamma-range {text!r}: empty range (need HIGH > LOW)")
    if not 2 <= points <= 1000:
        raise UserError(f"--gamma-points {points}: must be in [2, 1000]")
    return np.linspace(lo, hi, points)


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_scenario_arguments(p)
    p.add_argument("--vary", required=True, metavar="KEY=START:STOP:STEP",
                   help="the design parameter and its grid (SI units, STOP inclusive), e.g. "
                   "bearing.length=0.0175:0.0200:0.00025")
    p.add_argument("--gamma-range", default=DEFAULT_GAMMA_RANGE, metavar="LOW:HIGH",
                   help=f"control coefficient range, N/m^3 (default {DEFAULT_GAMMA_RANGE}); write it with '='")
    p.add_argument("--gamma-points", type=int, default=100, help="gamma values in the range (default 100)")
    p.add_argument("--speed-offset-rpm", type=float, default=5.0,
                   help="speed past omega_w where amplitude and force are evaluated, rpm (default 5)")
    p.add_argument("--target-rms", type=float, metavar="A",
                   help="design target: stable cycle RMS <= A (fraction of c_r)")
    p.add_argument("--force-limit", type=float, metavar="F",
                   help="actuator force limit, N (checked against the design)")
    add_actuator_arguments(p)
    p.add_argument("--order", type=int, default=DEFAULT_ORDER,
                   help=f"CMR order P at the speed offset, odd, >= 5 (default {DEFAULT_ORDER}; cmr uses 11)")
    p.add_argument("--json", action="store_true", help="print the chart as one JSON object (with the full grid)")
    p.add_argument("--plot", metavar="DIR", help="write design_map.png and hopf_curve.png to DIR")


def add_actuator_arguments(p: argparse.ArgumentParser) -> None:
    """--sample-rate and --delay-samples: the digital actuator in the reduction (design and cmr)."""
    p.add_argument("--sample-rate", type=float, metavar="HZ",
                   help="digital actuator: sample rate, Hz (zero-order hold in the reduction; default: continuous)")
    p.add_argument("--delay-samples", type=int, metavar="N",
                   help="digital actuator: N samples of delay (needs --sample-rate)")


def actuator_from_args(args: argparse.Namespace):
    """The SampledActuator of --sample-rate/--delay-samples (None: continuous); bad values: UserError."""
    from plant.sampled_control import SampledActuator

    if args.delay_samples is not None and args.sample_rate is None:
        raise UserError("--delay-samples needs --sample-rate (the delay is counted in samples)")
    if args.sample_rate is None:
        return None
    try:
        return SampledActuator(args.sample_rate, args.delay_samples or 0)
    except ValueError as exc:
        raise UserError(f"--sample-rate/--delay-samples: {exc}") from None


def run(args: argparse.Namespace) -> int:
    from plant.design import DesignError, DesignRequest, design_map

    base = scenario_from_args(args)
    key, values = parse_vary(args.vary, base)
    gammas = parse_gamma_range(args.gamma_range, args.gamma_points)
    actuator = actuator_from_args(args)
    try:
        request = DesignRequest(key, values, gammas, speed_offset_rpm=args.speed_offset_rpm,
                                target_rms=args.target_rms, force_limit_n=args.force_limit, actuator=actuator,
                                order=args.order)
        from plant.design import scenario_at

        for v in (values[0], values[-1]):
            scenario_at(base, key, v)  # the range's ends must be valid scenarios before any work
        chart = design_map(base, request)
    except DesignError as exc:
        raise UserError(str(exc)) from None
    d = chart.to_dict(include_grid=args.json)
    if args.plot:
        from reports.design_plots import plot_design_map, plot_hopf_curve

        out = Path(args.plot)
        out.mkdir(parents=True, exist_ok=True)
        d["plots"] = [str(plot_design_map(chart, out / "design_map.png")),
                      str(plot_hopf_curve(chart, out / "hopf_curve.png"))]
    if args.json:
        emit_json(d)
    else:
        print(format_report(d))
    return 0


def format_report(d: dict) -> str:
    key = d["key"]
    act = d["actuator"]
    lines = [
        f"design chart        {key} x gamma [{d['gamma_range'][0]:.3g}, {d['gamma_range'][1]:.3g}] N/m^3 "
        f"({len(d['hopf_curve'])} x {d['gamma_points']}), order P = {d['order']}, "
        f"amplitude and force at +{d['speed_offset_rpm']:g} rpm",
        "actuator            continuous" if act is None else
        f"actuator            sampled at {act['sample_rate_hz']:g} Hz, {act['delay_samples']} samples delay "
        f"(lag {act['lag_s'] * 1e3:.3f} ms)",
    ]
    b = d["bautin"]
    if b is None:
        lines.append("Bautin point        none in the range (c1 at gamma = 0 keeps its sign)")
    else:
        lines.append(f"Bautin point        {key} = {b[key]:.10g}: c1 = 0 at gamma = 0, "
                     f"omega_w = {b['omega_w_rpm']:.4f} rpm, d1 = {b['d1']:+.4g} 1/s ({b['fold_born']})")
    lines.append(f"  {key:>22}  omega_w(rpm)  f_w(Hz)  ratio   c1(0)(1/s)  dc1/dgamma   gamma_c1=0(N/m^3)")
    for r in d["hopf_curve"]:
        g = r["gamma_type_change"]
        lines.append(f"  {r[key]:22.6g}  {r['omega_w_rpm']:12.4f}  {r['whirl_frequency_hz']:7.4f}  "
                     f"{r['whirl_ratio']:.4f}  {r['c1_gamma0']:+10.4f}  {r['c1_per_gamma']:+.4e}  "
                     f"{'none' if g is None else f'{g:+.4e}'}")
    if d["designs"]:
        lim = d["force_limit_n"]
        lines.append(f"design              weakest gamma with RMS <= {d['target_rms']} c_r "
                     f"at +{d['speed_offset_rpm']:g} rpm" + ("" if lim is None else f", force limit {lim:g} N"))
        for r in d["designs"]:
            if r["gamma"] is None:
                lines.append(f"  {r[key]:22.6g}  none in the gamma range")
            else:
                ok = "" if r["within_force_limit"] is None else ("  within limit" if r["within_force_limit"]
                                                                  else "  EXCEEDS the force limit")
                lines.append(f"  {r[key]:22.6g}  gamma = {r['gamma']:+.4e}  RMS {r['amplitude_rms_bearing1']:.4f}"
                             f"  peak force {r['peak_control_force_n']:.4g} N{ok}")
    t = d["timing_s"]
    lines.append(f"timing              {t['total']:.2f} s (Hopf curve {t['hopf_curve']:.2f}, reductions "
                 f"{t['reductions']:.2f}, grid {t['grid']:.2f}, Bautin {t['bautin']:.2f})")
    for p in d.get("plots", []):
        lines.append(f"wrote {p}")
    return "\n".join(lines)
