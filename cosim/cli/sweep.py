"""Actuator sizing sweep: grids or Latin hypercubes of lock-step co-simulations, local or on Dask."""

from __future__ import annotations

import argparse

from cosim.cli import emit_json, output_dir, progress_wanted
from cosim.errors import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("sweep_file", metavar="SWEEP.toml", help="axes and sampling (see `cosim/sweep.py`)")
    p.add_argument("--workers", type=int, help="local worker processes (default: the CPU count)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on this Dask distributed scheduler")
    p.add_argument("--out", default="logs/sweep", help="output folder (default logs/sweep); its cache resumes runs")
    p.add_argument("--json", action="store_true", help="print the recommendation and the table as JSON")


def draw(res, target_amplitude: float) -> None:
    """The sweep's figures (reports.sweep_plots) into its output folder; their paths go to ``res.plots``."""
    from reports.sweep_plots import plot_sweep

    res.plots = plot_sweep(res.rows, target_amplitude, res.out_dir, scenario=res.scenario)


def run(args: argparse.Namespace) -> int:
    from cosim.sweep import Quiet, load_sweep, run_sweep

    if args.workers is not None and not 1 <= args.workers <= 256:
        raise UserError(f"--workers {args.workers} must be in [1, 256]")
    spec = load_sweep(args.sweep_file)  # SweepError is a UserError: one line, exit 2
    out = output_dir(args.out, "--out")
    res = run_sweep(spec, out, workers=args.workers, scheduler=args.scheduler,
                    progress=None if progress_wanted(args) else Quiet())
    draw(res, spec.target_amplitude)
    if args.json:
        emit_json({"recommendation": res.recommendation, "rows": res.rows, "table": str(res.table_csv),
                   "plots": res.plots, "cached": res.cached})
        return 0
    print(f"{len(res.rows)} points ({res.cached} from cache) -> {res.table_csv}"
          + (f", {res.table_parquet}" if res.table_parquet else ""))
    for r in res.rows:
        amp = r.get("amplitude_rms_bearing1")
        print(f"  gamma {r.get('gamma', float('nan')):>10.3g}  F_max {r.get('force_limit', 1.0):>6.3g} N  "
              f"delay {r.get('delay_samples', 0):>2}  dOmega {r.get('speed_offset_rpm', 5.0):+5.1f} rpm  -> "
              f"{r.get('outcome'):<8} RMS {'n/a' if amp is None else format(amp, '.4f')}  "
              f"peak {r.get('control_force_peak_n', float('nan')):.3g} N"
              + (f"  ({r['outcome_detail']})" if r.get("outcome") == "undetermined" else "")
              + (f"  failed: {r['error']}" if r.get("error") else ""))
    rec = res.recommendation
    for label in ("without_delay", "with_delay"):
        v = rec.get(label)
        if v is None:
            continue
        if v.get("force_limit_n") is None:
            print(f"recommendation ({label.replace('_', ' ')}): {v['note']}")
        else:
            print(f"recommendation ({label.replace('_', ' ')}): F_max = {v['force_limit_n']:g} N with gamma in "
                  f"[{v['gamma_range'][0]:.3g}, {v['gamma_range'][1]:.3g}] N/m^3 keeps RMS <= "
                  f"{rec['target_amplitude_rms_bearing1']} c_r at {v['speeds_rpm']} rpm "
                  f"(peak {v['peak_force_n']:.3g} N)")
    failed = [r for r in res.rows if r.get("outcome") == "error"]
    if failed:
        print(f"{len(failed)} point(s) failed; first reason: {failed[0]['error']}")
    print("files written:")
    for p in [res.table_csv, *([res.table_parquet] if res.table_parquet else []), res.out_dir / "recommendation.json",
              *res.plots]:
        print(f"  {p}")
    return 0
