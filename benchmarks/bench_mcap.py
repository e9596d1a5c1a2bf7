"""Benchmark: what the run log costs the loop per sample, and the log's bytes per simulated second (issue 26).

Run:  .venv/bin/python benchmarks/bench_mcap.py [--repeats 5] [--seconds 10] [--rate 5000]
      .venv/bin/python benchmarks/bench_mcap.py --hour LOG.mcap   (write a one-hour synthetic log, then time
      `rotor-cosim replay --info` and `--plot` on it, each with its peak RSS)

Each repeat writes ``--seconds`` of a synthetic 5 kHz run (tests/_synthetic_log.py: the master's five
messages per sample, real CDR encoding) through :class:`cosim.log.writer.RunLog`, timing the five
write calls of every sample as the loop pays them (chunk closing included, wherever it happens). Reports
medians over repeats of: the median, p99, p99.9 and largest per-sample cost, the whole write time per
simulated second, and the file's bytes per simulated second. The synthetic payloads compress a little
worse than a real run's (random CAN bytes); a real run's size is measured with `rotor-cosim run`.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tests._synthetic_log import synthetic_log  # noqa: E402


def one(path: Path, seconds: float, rate: float) -> dict:
    t0 = time.perf_counter()
    log, costs = synthetic_log(path, seconds, rate)
    wall = time.perf_counter() - t0
    costs.sort()
    n = len(costs)
    size = path.stat().st_size
    return {"median_us": costs[n // 2] * 1e6, "p99_us": costs[int(n * 0.99)] * 1e6,
            "p999_us": costs[int(n * 0.999)] * 1e6, "max_us": costs[-1] * 1e6,
            "write_s_per_sim_s": sum(costs) / seconds, "wall_s": wall, "bytes_per_sim_s": size / seconds}


def _peak_rss_run(cmd: list[str]) -> tuple[int, float, int]:
    """(exit code, wall s, peak RSS in kB) of ``cmd`` in a fresh child (its own getrusage, via a wrapper)."""
    wrapper = ("import resource, subprocess, sys, time; t = time.perf_counter(); "
               "r = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL); "
               "print(r.returncode, time.perf_counter() - t, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")
    out = subprocess.run([sys.executable, "-c", wrapper, *cmd], capture_output=True, text=True, check=True).stdout
    code, wall, rss = out.split()
    return int(code), float(wall), int(rss)


def hour(path: Path) -> None:
    """A one-hour synthetic log, then replay --info and --plot on it: wall time and peak RSS of each."""
    if not path.exists():
        t0 = time.perf_counter()
        synthetic_log(path, 3600.0, 5000.0)
        print(f"wrote {path}: {path.stat().st_size / 1e9:.2f} GB in {time.perf_counter() - t0:.0f} s", flush=True)
    exe = str(Path(sys.executable).parent / "rotor-cosim")
    with tempfile.TemporaryDirectory() as out:
        for mode in (["--info"], ["--plot", out]):
            code, wall, rss = _peak_rss_run([exe, "replay", str(path), *mode])
            print(f"replay {mode[0]}: exit {code}, {wall:.1f} s, peak RSS {rss / 1024:.0f} MB", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=5000.0)
    ap.add_argument("--hour", metavar="LOG.mcap", help="write (if missing) and replay a one-hour log")
    args = ap.parse_args()
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f} "
          "(1-min average at start)")
    if args.hour:
        hour(Path(args.hour))
        return
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for i in range(args.repeats):
            rows.append(one(Path(d) / f"bench-{i}.mcap", args.seconds, args.rate))
            print("  " + ", ".join(f"{k} {v:.4g}" for k, v in rows[-1].items()), flush=True)
    print(f"median of {args.repeats} runs of {args.seconds:g} s at {args.rate:g} Hz:")
    for k in rows[0]:
        print(f"  {k:<20} {statistics.median(r[k] for r in rows):.4g}")
    print(f"load {os.getloadavg()[0]:.2f} (1-min average at end)")


if __name__ == "__main__":
    main()
