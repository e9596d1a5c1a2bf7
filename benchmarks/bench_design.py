"""Benchmark and validation of the design chart and of the sampled actuator in the reduction.

Run:  .venv/bin/python benchmarks/bench_design.py --map [--values 100] [--gammas 100] [--order 7] [--repeats 3]
      .venv/bin/python benchmarks/bench_design.py --lockstep [--duration 20] [--order 19]
      .venv/bin/python benchmarks/bench_design.py --reference [--repeats 3]

--map times the chart (bearing.length 17.5 .. 20 mm) against a baseline measured in the same run: one
reduce_rotor at P = 11 on the default model (what a `cmr` reduction costs), so that the ratio survives
the machine's load. --lockstep runs the default job (20 mm, +5 rpm, gamma = -8e13) in lock-step at
1, 2, 5 and 10 kHz with delays 0-10 samples, started on the delayed reduction's predicted cycle, and
compares the settled amplitude with the prediction (extrapolated to t -> inf with the cycle's own
attraction rate from the amplitude equation, and as measured at the end).
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks._timing import median_time
from controller.law import ControlLaw

QUIET_BASELINE_S = 0.054  # one reduce_rotor(P = 11) on the default model, quiet machine (RESULTS.md)


def bench_map(args) -> None:
    from plant.design import DesignRequest, design_map
    from plant.linear import instability_speed
    from plant.model import build_model
    from plant.rotor_cmr import reduce_rotor
    from plant.scenario import resolve_scenario

    base = resolve_scenario(None, [])
    model = build_model(base)
    w = instability_speed(model).speed_rad_s
    baseline = median_time(lambda: reduce_rotor(model, w, order=11, gamma=0.0), 5)
    c0 = time.process_time()
    reduce_rotor(model, w, order=11, gamma=0.0)
    baseline_cpu = time.process_time() - c0
    req = DesignRequest("bearing.length", np.linspace(0.0175, 0.0200, args.values),
                        np.linspace(-2e13, 1e13, args.gammas), order=args.order, target_rms=0.05, force_limit_n=0.05)
    parts = []

    def run():
        parts.append(design_map(base, req).timing_s)

    c0 = time.process_time()
    total = median_time(run, args.repeats)
    cpu = (time.process_time() - c0) / args.repeats
    print(f"{os.cpu_count()} CPUs, load {os.getloadavg()}; baseline reduce_rotor(P=11) {baseline:.4f} s wall "
          f"(median of 5), {baseline_cpu:.4f} s CPU")
    print(f"| map | order P | wall (median of {args.repeats}) | CPU per map | CPU in baseline reductions | "
          f"Hopf curve | "
          f"reductions | grid | Bautin |")
    print("|---|---|---|---|---|---|---|---|---|")
    med = {k: statistics.median(p[k] for p in parts) for k in parts[0]}
    print(f"| {args.values} x {args.gammas} | {args.order} | {total:.2f} s | {cpu:.2f} s | {cpu / baseline_cpu:.0f} | "
          f"{med['hopf_curve']:.2f} s | {med['reductions']:.2f} s | {med['grid']:.2f} s | {med['bautin']:.2f} s |")
    print(f"{args.values} x {args.gammas} map: {total:.2f} s wall = {total / baseline:.0f} baseline reductions "
          f"(wall), {cpu / baseline_cpu:.0f} (CPU); at the quiet machine's baseline of {QUIET_BASELINE_S} s "
          f"(RESULTS.md) that is {total / baseline * QUIET_BASELINE_S:.1f} s; load after {os.getloadavg()}")


def bench_reference(args) -> None:
    """What the run's reference adds to its start-up: CPU of the delayed, adaptive-order reference
    (cosim.run.run_reference) per sample rate, against the former continuous P = 11 one and against
    the rest of the operating point (omega_w scan + equilibrium), all measured in this run."""
    from cosim.run.plan import run_reference
    from cosim.run.reference import reference_cycle
    from cosim.run.setup import RunConfig
    from plant.model import build_model
    from plant.operating_point import OperatingPoint
    from plant.scenario import resolve_scenario

    model = build_model(resolve_scenario(None, []))
    c0 = time.process_time()
    op0 = RunConfig().operating_point(model)
    op_cpu = time.process_time() - c0

    def fresh() -> OperatingPoint:  # no memoized reductions
        return OperatingPoint(model, op0.omega_w_rad_s, op0.speed_rad_s, op0.equilibrium)

    def cpu(fn) -> float:
        times = []
        for _ in range(args.repeats):
            c = time.process_time()
            fn()
            times.append(time.process_time() - c)
        return statistics.median(times)

    base = cpu(lambda: reference_cycle(fresh(), -8e13, order=11))
    print(f"{os.cpu_count()} CPUs, load {os.getloadavg()}; default job (+5 rpm, gamma = -8e13); CPU medians of "
          f"{args.repeats}")
    print(f"operating point (omega_w scan + equilibrium): {op_cpu:.2f} s CPU; former reference (continuous, "
          f"P = 11): {base:.3f} s CPU")
    print("| f_s | N | reference order P | converged | est. error | RMS/c_r | CPU | x former reference |")
    print("|---|---|---|---|---|---|---|---|")
    for fs, n in ((1000.0, 0), (2000.0, 0), (5000.0, 0), (5000.0, 2)):
        cfg = RunConfig(law=ControlLaw.uniform(-8e13, delay_samples=n, sample_rate_hz=fs))
        ref = run_reference(fresh(), cfg)
        t = cpu(lambda cfg=cfg: run_reference(fresh(), cfg))
        rms = "none" if ref.cycle is None else f"{ref.cycle.amplitude_rms(0):.5f}"
        err = "" if ref.error_rms is None else f"{ref.error_rms:.1e} c_r"
        print(f"| {fs:g} Hz | {n} | {ref.order} | {ref.converged} | {err} | {rms} | {t:.2f} s | {t / base:.0f} |",
              flush=True)
    print(f"load after {os.getloadavg()}")


def bench_lockstep(args) -> None:
    from cosim.run.executor import run_inprocess
    from cosim.run.setup import RunConfig
    from plant.linear import instability_speed
    from plant.model import build_model
    from plant.rotor_cmr import RPM, critical_pair
    from plant.sampled_control import SampledActuator
    from plant.scenario import resolve_scenario

    sc = resolve_scenario(None, [])
    model = build_model(sc)
    w = instability_speed(model).speed_rad_s
    speed = w + 5.0 / RPM
    gamma = -8e13
    cp = critical_pair(model, speed)
    tmp = Path(tempfile.mkdtemp(prefix="bench-design-"))
    cases = [(10000.0, 0), (5000.0, 0), (5000.0, 2), (2000.0, 0), (1000.0, 0),
             (5000.0, 5), (2000.0, 1), (1000.0, 1), (5000.0, 10), (2000.0, 10), (1000.0, 10)]
    print(f"{os.cpu_count()} CPUs, load {os.getloadavg()}; default job, +5 rpm, gamma = {gamma:g}, "
          f"prediction at P = {args.order}, runs of {args.duration} s")
    print("| f_s | N | lag | predicted RMS/c_r | measured at end | growth 1/s | settled (extrapolated) | "
          "difference | predicted peak force | measured peak force | outcome |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for fs, n in cases:
        act = SampledActuator(fs, n)
        red = cp.reduction(gamma, args.order, act)
        stable = [c for c in red.cycles() if c.stable]
        cyc = min(stable, key=lambda c: c.a) if stable else None
        if cyc is not None:
            w0 = cyc.state_at(0, model, red)
            s = cyc.a**2
            rate = abs(2 * s * np.polynomial.Polynomial(red.param.amplitude_coefficients).deriv()(s))
            start = {"start_state": tuple(w0)}
        else:
            start, rate = {"start_amplitude": 0.0335}, None
        dur = args.duration if cyc is not None else min(args.duration, 10.0)
        cfg = RunConfig(name="bench-design", duration_s=dur, log_dir=tmp, plots=False, **start,
                        law=ControlLaw.uniform(gamma, delay_samples=n, sample_rate_hz=fs))
        t0 = time.perf_counter()
        out, _ = run_inprocess(sc, cfg, fmu_cache=str(tmp / "fmu"), omega_w_rad_s=w)
        wall = time.perf_counter() - t0
        a, g = out["amplitude_rms_bearing1"], out["growth_rate_per_s"]
        settled = a * (1 + g / rate) if (cyc is not None and a is not None and g is not None
                                         and out["outcome"] == "limit cycle (whirl)") else None
        pred = "whip (no stable cycle)" if cyc is None else f"{cyc.amplitude_rms(0):.5f}" + (
            " (beyond the series radius)" if cyc.within_series_radius is False else "")
        diff = "" if settled is None else f"{settled / cyc.amplitude_rms(0) - 1:+.2%}"
        print(f"| {fs:g} Hz | {n} | {act.lag_s * 1e3:.2f} ms | {pred} | {'' if a is None else f'{a:.5f}'} | "
              f"{'' if g is None else f'{g:+.2e}'} | {'' if settled is None else f'{settled:.5f}'} | {diff} | "
              f"{'' if cyc is None else f'{cyc.peak_control_force_n():.4f} N'} | {out['control_force_peak_n']:.4f} N | "
              f"{out['outcome']} |", flush=True)
        _ = wall


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--map", action="store_true")
    ap.add_argument("--lockstep", action="store_true")
    ap.add_argument("--reference", action="store_true", help="what the run's reference adds to its start-up")
    ap.add_argument("--values", type=int, default=100)
    ap.add_argument("--gammas", type=int, default=100)
    ap.add_argument("--order", type=int, default=None)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration", type=float, default=20.0)
    args = ap.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    if args.map:
        args.order = args.order or 7
        bench_map(args)
    if args.reference:
        bench_reference(args)
    if args.lockstep:
        args.order = args.order or 19
        bench_lockstep(args)


if __name__ == "__main__":
    main()
