"""Benchmark: lock-step co-simulation throughput and the share of each part (issue 7); replay speed (issue 8).

Run:  .venv/bin/python benchmarks/bench_cosim.py [--repeats 3] [--cycles 20000] [--replay-minutes 10]

Throughput counts controller cycles per second with the FMU, the embedded bus, the controller process
and MCAP logging all included. Medians over repeats; the in-process controller run (no bus, no log)
is the baseline measured in the same run. The bus directory is a fresh one under /dev/shm unless
$ROTORBUS_DIR names one. The busy-poll row uses the run's policy (``busy_poll_budget_us``): 200 us
when the master and the controller each have a CPU, else 0.

``--frame-paths python,compiled`` (the default) runs the process rows on both frame paths of the bus
(``$ROTORBUS_FRAME_PATH``, inherited by the controller process), interleaved within each repeat, so the
two are measured under the same load. ``--rt-priority P`` adds rows with this process (the master) under
SCHED_FIFO P, which the controller process it starts inherits, where the OS grants it: both then preempt
the machine's other (normal) jobs, as if each had a CPU, and sleep whenever they wait.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from controller.law import ControlLaw
from cosim.run.executor import run_cosim, run_inprocess
from cosim.run.setup import RunConfig
from plant.scenario import apply_overrides, load_scenario


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cycles", type=int, default=20000)
    ap.add_argument("--replay-minutes", type=float, default=0.0, help="also record and replay a log this long")
    ap.add_argument("--frame-paths", default="python,compiled",
                    help="comma-separated frame paths of the bus to measure (python, compiled)")
    ap.add_argument("--rt-priority", type=int, default=0,
                    help="also run the process rows under SCHED_FIFO at this priority (0: not)")
    args = ap.parse_args()
    from buscontract.realtime import realtime_grant

    variants = [(p, None) for p in args.frame_paths.split(",") if p]
    variants += [(p, args.rt_priority) for p, _ in list(variants)] if args.rt_priority else []
    paths = [p if prio is None else f"{p}, SCHED_FIFO {prio}" for p, prio in variants]
    if "ROTORBUS_DIR" not in os.environ:
        os.environ["ROTORBUS_DIR"] = tempfile.mkdtemp(prefix="rotorbus-bench-",
                                                      dir="/dev/shm" if os.path.isdir("/dev/shm") else None)
    print(f"python {platform.python_version()}, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f} "
          f"(1-min average at start)")
    sc = apply_overrides(load_scenario(), ["bearing.length=0.0175"])
    tmp = Path(tempfile.mkdtemp(prefix="bench-cosim-"))
    rate = 5000.0
    cfg = RunConfig(name="bench", speed_offset_rpm=2.0, duration_s=args.cycles / rate, log_dir=tmp, plots=False,
                    law=ControlLaw.uniform(-8e13, sample_rate_hz=rate))
    run_cosim(sc, RunConfig(**{**cfg.__dict__, "duration_s": 0.05}))  # build/cache the FMU
    full = {p: [] for p in paths}
    sleeping = {p: [] for p in paths}
    shares = {p: [] for p in paths}
    base = []
    grants = {}
    for _ in range(args.repeats):
        for path, (frame_path, prio) in zip(paths, variants, strict=True):
            os.environ["ROTORBUS_FRAME_PATH"] = frame_path
            grant = realtime_grant(prio)
            grants[path] = grant.to_dict()
            try:
                s = run_cosim(sc, cfg)
                sleeping[path].append(
                    run_cosim(sc, RunConfig(**{**cfg.__dict__, "busy_poll_us": 0.0}))["timing"]["cycles_per_s"])
            finally:
                grant.restore()
            t = s["timing"]
            full[path].append(t["cycles_per_s"])
            shares[path].append((t["fmu_median_us"], t["bus_median_us"], t["cycle_median_us"], t["log_median_us"],
                                 t["cycle_p99_us"]))
        s2, _ = run_inprocess(sc, cfg, fmu_cache=str(tmp / ".fmu-cache"))
        base.append(s2["timing"]["cycles_per_s"])
    os.environ.pop("ROTORBUS_FRAME_PATH", None)
    from buscontract.affinity import busy_poll_budget_us

    granted = busy_poll_budget_us(cfg.busy_poll_us, spinners=2)
    b = statistics.median(base)
    print(f"\n## Lock-step throughput, {args.cycles} cycles at {rate:g} Hz, median of {args.repeats}")
    print("| setup | frame path | cycles/s | ratio to in-process |")
    print("|---|---|---|---|")
    print(f"| in-process controller, no bus, no log (baseline) | - | {b:.0f} | 1.00 |")
    for path in paths:
        slp, ful = statistics.median(sleeping[path]), statistics.median(full[path])
        print(f"| controller process + rotorbus + MCAP log, busy-poll 0 (both ends sleep in recv) | {path} | "
              f"{slp:.0f} | {slp / b:.2f} |")
        print(f"| controller process + rotorbus + MCAP log, the default: busy-poll {cfg.busy_poll_us:g} us asked, "
              f"{granted:g} us granted now by the CPU/load rule | {path} | {ful:.0f} | {ful / b:.2f} |")
    print(f"\nPer-run cycles/s: in-process {[round(x) for x in base]}")
    for path in paths:
        print(f"- {path}: default {[round(x) for x in full[path]]}, busy-poll 0 {[round(x) for x in sleeping[path]]}")
    for path in paths:
        fmu_us, bus_us, cyc_us, log_us, p99_us = (statistics.median(x[i] for x in shares[path]) for i in range(5))
        per_cycle_us = 1e6 / statistics.median(full[path])
        print(f"\n{path}: median cycle {cyc_us:.0f} us (mean {per_cycle_us:.0f} us = 1 / throughput): "
              f"FMU step {fmu_us:.0f} us ({100 * fmu_us / cyc_us:.0f} %), "
              f"exchange with the controller process {bus_us:.0f} us ({100 * bus_us / cyc_us:.0f} %), "
              f"of which MCAP logging of the previous sample {log_us:.0f} us (overlapped with the controller's "
              f"work); mean minus median (scheduler outliers) {per_cycle_us - cyc_us:.0f} us; cycle p99 "
              f"{p99_us:.0f} us ({p99_us / cyc_us:.1f}x the median)")
    for path, (_, prio) in zip(paths, variants, strict=True):
        if prio is not None:
            g = grants[path]
            print(f"\n{path}: {'granted' if g['fifo_granted'] else 'NOT granted: ' + '; '.join(g['notes'])}")
    print(f"1-min load average at the end {os.getloadavg()[0]:.2f}")
    if args.replay_minutes > 0:
        replay_bench(sc, tmp, args.replay_minutes)


def replay_bench(sc, tmp: Path, minutes: float) -> None:
    rate = 1000.0
    cfg = RunConfig(name="long", speed_offset_rpm=2.0, duration_s=60 * minutes, log_dir=tmp, plots=False,
                    law=ControlLaw.uniform(-8e13, sample_rate_hz=rate))
    t0 = time.perf_counter()
    s = run_cosim(sc, cfg)
    rec = time.perf_counter() - t0
    log = s["log_path"]
    size = Path(log).stat().st_size / 1e6
    print(f"\n## Replay of a {minutes:g}-minute log at {rate:g} Hz ({size:.0f} MB): recorded in {rec:.1f} s")
    print("| mode | time (s) | faster than recording |")
    print("|---|---|---|")
    for mode in (["--info"], ["--plot", str(tmp / "plots")]):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "cosim.cli", "replay", log, *mode], check=True, capture_output=True)
        dt = time.perf_counter() - t0
        print(f"| {' '.join(mode[:1])} | {dt:.2f} | {rec / dt:.1f}x |")


if __name__ == "__main__":
    main()
