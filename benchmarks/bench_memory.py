"""Benchmark: a run's memory against its duration (issue 26, "flat memory").

Run:  .venv/bin/python benchmarks/bench_memory.py [--durations 10,600] [--curve 3600] [--every 30]

For each duration, `rotor-cosim run --duration D --no-plots --json --log X` (lock-step, 5 kHz, the controller as
a process over the embedded bus, the MCAP log written) and the peak RSS of its master process
(``getrusage(RUSAGE_CHILDREN).ru_maxrss`` of a fresh parent per run; the controller process is smaller). With
``--curve D`` one more run of D seconds, whose master's resident set (``/proc/PID/status`` VmRSS) is sampled
every ``--every`` s of wall time: the curve must stay flat. Memory does not depend on the machine's load, the
wall times printed do.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PEAK = """
import json, resource, subprocess, sys
p = subprocess.run(sys.argv[1:], capture_output=True, text=True)
s = json.loads(p.stdout)
print(json.dumps({"peak_rss_mb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024,
                  "cycles_per_s": s["timing"]["cycles_per_s"], "simulated_s": s["simulated_s"],
                  "log_bytes_per_simulated_s": s.get("log_bytes_per_simulated_s"), "outcome": s["outcome"]}))
"""


def cli(duration: float, log: Path) -> list[str]:
    return [sys.executable, "-m", "cosim.cli", "run", "--duration", repr(duration), "--no-plots", "--json", "--log",
            str(log)]


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", default="10,600")
    ap.add_argument("--curve", type=float, default=0.0, help="also sample the RSS of a run this long (s)")
    ap.add_argument("--every", type=float, default=30.0)
    args = ap.parse_args()
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    with tempfile.TemporaryDirectory(prefix="bench-mem-") as tmp:
        for d in (float(x) for x in args.durations.split(",") if x):
            t0 = time.perf_counter()
            p = subprocess.run([sys.executable, "-c", PEAK, *cli(d, Path(tmp) / f"m{d:g}.mcap")], cwd=ROOT, env=env,
                               capture_output=True, text=True, check=True)
            row = json.loads(p.stdout)
            print(json.dumps({"duration_s": d, **row, "wall_s": round(time.perf_counter() - t0, 1),
                              "load": os.getloadavg()}), flush=True)
        if args.curve:
            proc = subprocess.Popen(cli(args.curve, Path(tmp) / "curve.mcap"), cwd=ROOT, env=env,
                                    stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
            t0 = time.perf_counter()
            curve = []
            while proc.poll() is None:
                time.sleep(args.every)
                mb = rss_mb(proc.pid)
                if mb is not None:
                    curve.append((round(time.perf_counter() - t0), round(mb, 1)))
                    print(json.dumps({"wall_s": curve[-1][0], "rss_mb": curve[-1][1]}), flush=True)
            s = json.loads(proc.stdout.read())
            print(json.dumps({"curve_duration_s": args.curve, "samples": len(curve),
                              "rss_first_mb": curve[0][1] if curve else None,
                              "rss_max_mb": max((c[1] for c in curve), default=None),
                              "cycles_per_s": s["timing"]["cycles_per_s"], "outcome": s["outcome"],
                              "log_bytes_per_simulated_s": s.get("log_bytes_per_simulated_s")}), flush=True)


if __name__ == "__main__":
    main()
