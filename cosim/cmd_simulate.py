"""Transient simulation of the full nonlinear model (stiff scipy integrator): whirl, whip or decay."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from cosim.cli import UserError, add_scenario_arguments, emit_json, scenario_from_args

RPM = 30.0 / np.pi
# |d ln(RMS)/dt| below this counts as a cycle. Linear rates near omega_w are ~0.01 1/s, so this is a
# heuristic label; the measured growth rate is always reported beside it.
GROWTH_THRESHOLD = 2e-3


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_scenario_arguments(p)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--speed-offset-rpm", type=float, default=5.0, help="speed relative to omega_w, rpm (default 5)")
    g.add_argument("--speed-rpm", type=float, help="absolute speed, rpm")
    p.add_argument("--duration", type=float, default=2.0, help="simulated time, s (default 2)")
    p.add_argument("--gamma", type=float, help="control coefficient, N/m^3 (default: scenario control.gamma)")
    p.add_argument("--start", choices=["perturbed", "cycle"], default="cycle",
                   help="perturbed: equilibrium + the critical mode at --amplitude; "
                   "cycle: a point on the CMR-predicted cycle of RMS --amplitude (default)")
    p.add_argument("--amplitude", type=float, default=0.05, help="start amplitude, RMS fraction of c_r (default 0.05)")
    p.add_argument("--rtol", type=float, default=1e-6, help="integrator relative tolerance (default 1e-6)")
    p.add_argument("--json", action="store_true", help="print the results as one JSON object")
    p.add_argument("--plot", metavar="DIR", help="write transient.png (time history and orbit) to DIR")


def run(args: argparse.Namespace) -> int:
    from plant.linear import instability_speed
    from plant.model import build_model
    from plant.transient import simulate_transient, start_state

    if not 0 < args.duration <= 1e4:
        raise UserError(f"--duration {args.duration!r} must be in (0, 10000] s")
    if not 0 <= args.amplitude < 1:
        raise UserError(f"--amplitude {args.amplitude!r} must be in [0, 1) (fraction of c_r)")
    if not 1e-12 <= args.rtol <= 1e-2:
        raise UserError(f"--rtol {args.rtol!r} must be in [1e-12, 1e-2]")
    model = build_model(scenario_from_args(args))
    omega_w = instability_speed(model).speed_rad_s
    speed = args.speed_rpm / RPM if args.speed_rpm is not None else omega_w + args.speed_offset_rpm / RPM
    if not speed > 0:
        raise UserError(f"speed {speed * RPM:g} rpm must be positive")
    gamma = model.gamma if args.gamma is None else args.gamma
    w0, eq = start_state(model, speed, args.start, args.amplitude, gamma=gamma)
    tr = simulate_transient(model, speed, w0, args.duration, gamma=gamma, rtol=args.rtol)
    d = summarize(model, tr, eq, speed, omega_w, gamma, args)
    if args.plot:
        from reports.transient_plots import plot_transient

        out = Path(args.plot)
        out.mkdir(parents=True, exist_ok=True)
        d["plots"] = [str(plot_transient(model, tr, eq, out / "transient.png", gamma=gamma, omega_w_rad_s=omega_w))]
    if args.json:
        emit_json(d)
    else:
        print(format_report(d))
    return 0


def summarize(model, tr, eq, speed, omega_w, gamma, args) -> dict:
    from plant.transient import measure_cycle

    r = tr.relative_bearing(model, 0)
    r_e = np.array(eq.bearings[0].journal_displacement_m)
    c = model.bearing.clearance
    d = {
        "speed_rad_s": speed,
        "speed_offset_rpm": (speed - omega_w) * RPM,
        "gamma": gamma,
        "duration_s": float(tr.t[-1]),
        "start": args.start,
        "start_amplitude_rms_bearing1": args.amplitude,
        "contact": None if tr.contact is None else {
            "bearing": tr.contact.bearing_index + 1, "eccentricity_ratio": tr.contact.eccentricity,
            "time_s": float(tr.t[-1])},
        "eccentricity_max_bearing1": float(np.max(np.hypot(*r)) / c),
        "rhs_evaluations": tr.nfev,
    }
    try:
        d["steady"] = measure_cycle(tr.t, r, r_e, c).to_dict()
    except ValueError as exc:
        d["steady"] = None
        d["note"] = str(exc)
    st = d["steady"]
    if tr.contact is not None:
        d["outcome"] = "contact"
    elif st is None:
        d["outcome"] = "undetermined"
    elif st["amplitude_rms_bearing1"] < 1e-4 or st["growth_rate_per_s"] < -GROWTH_THRESHOLD:
        d["outcome"] = "decay"
    elif st["growth_rate_per_s"] > GROWTH_THRESHOLD:
        d["outcome"] = "growing (whip)"
    else:
        d["outcome"] = "limit cycle (whirl)"
    return d


def format_report(d: dict) -> str:
    lines = [
        f"speed          {d['speed_rad_s'] * RPM:.3f} rpm ({d['speed_offset_rpm']:+.3f} rpm from omega_w), "
        f"gamma = {d['gamma']:g} N/m^3",
        f"start          {d['start']} at RMS {d['start_amplitude_rms_bearing1']:g} c_r; "
        f"simulated {d['duration_s']:.3f} s ({d['rhs_evaluations']} rhs evaluations)",
        f"outcome        {d['outcome']}",
    ]
    if d["contact"]:
        lines.append(f"contact        journal {d['contact']['bearing']} reached eps = "
                     f"{d['contact']['eccentricity_ratio']:.3f} at t = {d['contact']['time_s']:.4f} s")
    st = d["steady"]
    if st:
        lines.append(
            f"last {st['periods']} periods RMS {st['amplitude_rms_bearing1']:.5f} c_r, eps_max "
            f"{st['eccentricity_max_bearing1']:.4f}, f = {st['frequency_hz']:.4f} Hz, "
            f"growth {st['growth_rate_per_s']:+.4f} 1/s"
        )
    for p in d.get("plots", []):
        lines.append(f"wrote {p}")
    return "\n".join(lines)
