"""Stability analysis: equilibrium, instability speed omega_w, whirl frequency, Campbell diagram."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from cosim.cli import add_scenario_arguments, emit_json, scenario_from_args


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


def run(args: argparse.Namespace) -> int:
    from plant.stability import analyze_stability, campbell

    scenario = scenario_from_args(args)
    report = analyze_stability(scenario)
    d = report.to_dict()
    if args.plot:
        from reports.mode_shape_plot import plot_mode_shape
        from reports.stability_plots import plot_campbell, plot_stability_map

        out = Path(args.plot)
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
        for p in d.get("plots", []):
            print(f"wrote {p}")
    return 0
