"""Stability analysis: equilibrium, instability speed omega_w, whirl frequency, Campbell diagram."""

from __future__ import annotations

import argparse

import numpy as np

from cosim.cli import add_scenario_arguments, emit_json, output_dir, scenario_from_args


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_scenario_arguments(p)
    p.add_argument("--json", action="store_true", help="print the results as one JSON object")
    p.add_argument("--plot", metavar="DIR", help="write campbell.png, stability_map.png and mode_shape.png to DIR")


def format_report(d: dict) -> str:
    lines = [
        f"scenario                 {d['scenario']}  ({d['n_dof']} DOFs)",
        f"instability speed        {d['instability_speed_rpm']:.3f} rpm  ({d['instability_speed_rad_s']:.6f} rad/s)",
        f"whirl frequency at onset {d['whirl_frequency_hz']:.4f} Hz   whirl ratio {d['whirl_ratio']:.4f}",
        f"critical eigenvalue      {d['critical_eigenvalue'][0]:+.3e} {d['critical_eigenvalue'][1]:+.4f}j 1/s",
    ]
    for i, b in enumerate(d["bearings"], 1):
        lines.append(
            f"bearing {i} at onset       eccentricity {b['eccentricity_ratio']:.4f}   "
            f"attitude {b['attitude_angle_deg']:.2f} deg   load {b['load_n']:.3f} N"
        )
    lines.append(
        f"sag                      disk {d['disk_sag_um']:.1f} um   foundation "
        + " / ".join(f"{s:.1f}" for s in d["foundation_sag_um"]) + " um"
    )
    return "\n".join(lines)


def no_instability(scenario, exc) -> dict:
    """The answer when the scan finds no Hopf crossing: say so, with the range searched."""
    import inspect

    from plant.linear import instability_speed
    from plant.operating_point import rad_s_to_rpm

    sig = inspect.signature(instability_speed).parameters
    lo, hi = sig["speed_min_rad_s"].default, sig["speed_max_rad_s"].default
    return {"scenario": scenario.name, "instability": None, "searched_rad_s": [lo, hi],
            "searched_rpm": [rad_s_to_rpm(lo), rad_s_to_rpm(hi)], "detail": str(exc)}


def run(args: argparse.Namespace) -> int:
    from plant.linear import NoInstabilityError
    from plant.stability import analyze_stability, campbell

    scenario = scenario_from_args(args)
    out = output_dir(args.plot) if args.plot else None
    try:
        report = analyze_stability(scenario)
    except NoInstabilityError as exc:
        d = no_instability(scenario, exc)
        if args.json:
            emit_json(d)
        else:
            print(f"no instability: the equilibrium is stable from {d['searched_rpm'][0]:.0f} to "
                  f"{d['searched_rpm'][1]:.0f} rpm (no Hopf crossing in the searched range)")
        return 0
    d = report.to_dict()
    if out is not None:
        from reports.mode_shape_plot import plot_mode_shape
        from reports.stability_plots import plot_campbell, plot_stability_map

        out.mkdir(parents=True, exist_ok=True)
        w = report.instability.speed_rad_s
        data = campbell(report.model, np.linspace(0.2 * w, 2.0 * w, 60))
        d["plots"] = [
            str(plot_campbell(data, w, out / "campbell.png")),
            str(plot_stability_map(data, w, out / "stability_map.png")),
            str(plot_mode_shape(report.model, report.equilibrium, out / "mode_shape.png")),
        ]
    if args.json:
        emit_json(d)
    else:
        print(format_report(d))
        if d.get("plots"):
            print("files written:")
            for p in d["plots"]:
                print(f"  {p}")
    return 0
