"""Transient simulation of the full nonlinear model (stiff scipy integrator): whirl, whip or decay."""

from __future__ import annotations

import argparse

from cosim.cli import add_scenario_arguments, emit_json, output_dir, scenario_from_args
from cosim.errors import UserError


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
    from cosim.run.reference import reference_cycle
    from plant.model import build_model
    from plant.operating_point import OperatingPoint, rpm_to_rad_s
    from plant.transient import simulate_transient, start_state_at

    if not 0 < args.duration <= 1e4:
        raise UserError(f"--duration {args.duration!r} must be in (0, 10000] s")
    if not 0 <= args.amplitude < 1:
        raise UserError(f"--amplitude {args.amplitude!r} must be in [0, 1) (fraction of c_r)")
    if not 1e-12 <= args.rtol <= 1e-2:
        raise UserError(f"--rtol {args.rtol!r} must be in [1e-12, 1e-2]")
    if args.speed_rpm is not None and not args.speed_rpm > 0:
        raise UserError(f"--speed-rpm {args.speed_rpm:g} must be positive")
    plot_dir = output_dir(args.plot) if args.plot else None
    model = build_model(scenario_from_args(args))
    try:
        if args.speed_rpm is not None:
            op = OperatingPoint.at(model, speed_rad_s=rpm_to_rad_s(args.speed_rpm))
        else:
            op = OperatingPoint.at(model, speed_offset_rad_s=rpm_to_rad_s(args.speed_offset_rpm))
    except ValueError as exc:
        raise UserError(str(exc)) from None
    gamma = model.gamma if args.gamma is None else args.gamma
    w0, eq = start_state_at(op, args.start, args.amplitude, gamma=gamma)
    tr = simulate_transient(model, op.speed_rad_s, w0, args.duration, gamma=gamma, rtol=args.rtol)
    ref = reference_cycle(op, gamma).summary_dict() if args.start == "cycle" else None
    d = summarize(op, tr, gamma, args, ref)
    if plot_dir is not None:
        from reports.transient_plots import plot_transient

        plot_dir.mkdir(parents=True, exist_ok=True)
        d["plots"] = [str(plot_transient(model, tr, eq, plot_dir / "transient.png", gamma=gamma,
                                         omega_w_rad_s=op.omega_w_rad_s))]
    if args.json:
        emit_json(d)
    else:
        print(format_report(d))
    return 0


def summarize(op, tr, gamma, args, reference: dict | None) -> dict:
    """The transient's summary: the same figures and outcome test as a run's (cosim.run.summary)."""
    from cosim.run.summary import motion_summary
    from plant.operating_point import rad_s_to_rpm

    model = op.model
    r = tr.relative_bearing(model, 0)
    c = model.bearing.clearance
    m = motion_summary(tr.t, r, op.relative_offset_m[0], c, contact=tr.contact is not None, reference=reference)
    d = {
        "speed_rad_s": op.speed_rad_s,
        "speed_offset_rpm": rad_s_to_rpm(op.speed_offset_rad_s),
        "gamma": gamma,
        "duration_s": float(tr.t[-1]),
        "start": args.start,
        "start_amplitude_rms_bearing1": args.amplitude,
        "contact": None if tr.contact is None else {
            "bearing": tr.contact.bearing_index + 1, "eccentricity_ratio": tr.contact.eccentricity,
            "time_s": float(tr.t[-1])},
        "eccentricity_max_bearing1": m["eccentricity_max_bearing1"],
        "rhs_evaluations": tr.nfev,
        "outcome": m["outcome"],
        "outcome_kind": m["outcome_kind"],
        "outcome_reason": m["outcome_reason"],
    }
    if m["amplitude_rms_bearing1"] is None:
        d["steady"] = None
        d["note"] = "fewer than two whole periods in the record: simulate longer"
    else:
        d["steady"] = {k: m[k] for k in ("amplitude_rms_bearing1", "frequency_hz", "growth_rate_per_s",
                                         "growth_rate_ci95_per_s", "periods")}
        d["steady"]["eccentricity_max_bearing1"] = m["eccentricity_max_bearing1"]
    return d


def format_report(d: dict) -> str:
    from plant.operating_point import rad_s_to_rpm

    lines = [
        f"speed          {rad_s_to_rpm(d['speed_rad_s']):.3f} rpm ({d['speed_offset_rpm']:+.3f} rpm from omega_w), "
        f"gamma = {d['gamma']:g} N/m^3",
        f"start          {d['start']} at RMS {d['start_amplitude_rms_bearing1']:g} c_r; "
        f"simulated {d['duration_s']:.3f} s ({d['rhs_evaluations']} rhs evaluations)",
        f"outcome        {d['outcome']}  ({d['outcome_reason']})",
    ]
    if d["contact"]:
        lines.append(f"contact        journal {d['contact']['bearing']} reached eps = "
                     f"{d['contact']['eccentricity_ratio']:.3f} at t = {d['contact']['time_s']:.4f} s")
    st = d["steady"]
    if st:
        lines.append(
            f"last {st['periods']} periods RMS {st['amplitude_rms_bearing1']:.5f} c_r, eps_max "
            f"{st['eccentricity_max_bearing1']:.4f}, f = {st['frequency_hz']:.4f} Hz, "
            f"growth {st['growth_rate_per_s']:+.3g} 1/s"
        )
    if d.get("plots"):
        lines.append("files written:")
        lines += [f"  {p}" for p in d["plots"]]
    return "\n".join(lines)
