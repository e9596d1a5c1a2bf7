"""Benchmark: real-time rehearsals (issue 25) -- deadline misses, realized latency and the cycle's tail -- and
lock-step throughput of `rotor-cosim run`, both through the command line exactly as a user runs them.

Run:  .venv/bin/python benchmarks/bench_realtime.py [--runs 3] [--seconds 10] [--rate 5000] [--budgets 1,2]
                                                     [--controllers builtin,c] [--load] [--lockstep-runs 3]
                                                     [--no-floor]

Each real-time run is `rotor-cosim run --mode realtime --duration S --sample-rate R --latency-budget L
--no-plots --json`; the C controller (examples/c_controller, built with gcc) runs behind the stdio bridge on a
private rotorbus channel and the run pairs with it (`--external-controller`). ``--load`` repeats the real-time
runs with one core kept busy by another process (a Python busy loop). The lock-step rows are `rotor-cosim run
--duration 4 --no-plots --json` (three runs, median cycles/s) and, as the baseline measured in the same run,
the in-process loop (controller core in this process, no bus, no log). The real-time rows' baseline is the
machine's floor, measured in the same run before them: ``benchmarks/c/rt_floor.c``, a C SCHED_FIFO sleeper
at the sample rate on each CPU with no work at all; a miss the floor would also have had (a wake later than L
periods) is the machine's, not the tool's. The load average is printed with every row: real-time and
throughput figures mean something only on a quiet machine.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CLI = [sys.executable, "-m", "cosim.cli"]


def load() -> str:
    return "load " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def run_json(args: list[str], env: dict | None = None, timeout: float = 900) -> dict:
    p = subprocess.run([*CLI, "run", *args, "--no-plots", "--json"], capture_output=True, text=True, cwd=ROOT,
                       env=env, timeout=timeout)
    if p.returncode != 0:
        raise RuntimeError(p.stderr.strip().splitlines()[-1] if p.stderr.strip() else f"exit {p.returncode}")
    return json.loads(p.stdout)


def c_controller(channel: str, rate: float, env: dict) -> subprocess.Popen:
    """The C example behind the stdio bridge on ``channel``, free (it pairs with the run), in real time; bridge
    and controller under SCHED_FIFO 10 (``chrt``) where the OS grants it, as the built-in controller is."""
    import shutil

    subprocess.run(["make", "-s", "-C", str(ROOT / "examples" / "c_controller")], check=True)
    binary = ROOT / "examples" / "c_controller" / "build" / "rotor_ctrl"
    fifo = ["chrt", "-f", "10"] if shutil.which("chrt") and subprocess.run(
        ["chrt", "-f", "10", "true"], capture_output=True).returncode == 0 else []
    return subprocess.Popen([*fifo, sys.executable, "-m", "cosim.conformance.stdio_bridge", "--bus",
                             f"rotorbus:{channel}",
                             "--", str(binary), "--stdio", "--mode", "realtime", "--gamma", "-8e13", "--force-limit",
                             "1", "--sample-rate", repr(rate), "--heartbeat-timeout", "60"],
                            cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def realtime_row(controller: str, seconds: float, rate: float, budget: int, env: dict, log_dir: Path) -> dict:
    args = ["--mode", "realtime", "--duration", repr(seconds), "--sample-rate", repr(rate), "--latency-budget",
            str(budget), "--log", str(log_dir / f"rt-{controller}-{time.monotonic_ns()}.mcap")]
    proc = None
    if controller == "c":
        channel = f"bench-rt-{os.getpid()}-{time.monotonic_ns() % 10**6}"
        proc = c_controller(channel, rate, env)
        args += ["--bus", f"rotorbus:{channel}", "--external-controller", "--command-timeout", "5"]
    try:
        s = run_json(args, env)
    finally:
        if proc is not None:
            proc.terminate()
            proc.wait(timeout=30)
    t, lat = s["timing"], s["latency"]
    return {"controller": controller, "seconds": seconds, "rate_hz": rate, "budget": budget,
            "misses": t["deadline_misses"], "cycles": t["cycles"], "overruns": t["master_overruns"],
            "latency": lat["counts_by_samples"], "cycle_p50_us": round(t["cycle_median_us"], 1),
            "cycle_p99_us": round(t["cycle_p99_us"], 1), "cycle_max_us": round(t["cycle_max_us"], 1),
            "worst_start_lateness_us": round(t["worst_start_lateness_us"], 1),
            "meaningful": s["result_meaningful"], "outcome": s["outcome"],
            "scheduling": {k: (v.get("policy") if isinstance(v, dict) else v)
                           for k, v in (s.get("scheduling") or {}).items()},
            "law_check_ok": (s.get("law_check") or {}).get("ok"), "load": load()}


def floor_rows(seconds: float, rate: float, build: Path) -> list[dict]:
    """The machine's floor, measured in the same run: ``benchmarks/c/rt_floor.c`` (a C SCHED_FIFO sleeper at the
    sample rate, nothing else) on CPU 0 and CPU 1 at once, for as long as one real-time run."""
    binary = build / "rt_floor"
    subprocess.run(["gcc", "-O2", "-o", str(binary), str(ROOT / "benchmarks" / "c" / "rt_floor.c")], check=True)
    procs = [subprocess.Popen([str(binary), str(cpu), repr(rate), repr(seconds), "10"], stdout=subprocess.PIPE,
                              text=True) for cpu in (0, 1)]
    rows = [json.loads(p.communicate(timeout=seconds + 60)[0]) for p in procs]
    return [{**r, "load": load()} for r in rows]


def lockstep_rows(runs: int, env: dict, log_dir: Path) -> dict:
    from controller.law import ControlLaw
    from cosim.run.executor import run_inprocess
    from cosim.run.setup import RunConfig
    from plant.scenario import resolve_scenario

    rates, base = [], []
    sc = resolve_scenario(None, [])
    for _ in range(runs):
        s = run_json(["--duration", "4", "--log", str(log_dir / f"ls-{time.monotonic_ns()}.mcap")], env)
        rates.append(s["timing"]["cycles_per_s"])
        cfg = RunConfig(name="base", duration_s=4.0, plots=False, log_dir=log_dir,
                        law=ControlLaw.uniform(-8e13, 1.0, 0, 5000.0))
        base.append(run_inprocess(sc, cfg)[0]["timing"]["cycles_per_s"])
    return {"run_cycles_per_s": [round(r) for r in rates], "median": round(statistics.median(rates)),
            "inprocess_baseline_median": round(statistics.median(base)),
            "ratio": round(statistics.median(rates) / statistics.median(base), 3), "load": load()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=5000.0)
    ap.add_argument("--budgets", default="1,2")
    ap.add_argument("--controllers", default="builtin,c")
    ap.add_argument("--load", action="store_true", help="also with one core busy with another job")
    ap.add_argument("--lockstep-runs", type=int, default=3)
    ap.add_argument("--no-floor", dest="floor", action="store_false",
                    help="skip the machine-floor baseline (benchmarks/c/rt_floor.c)")
    args = ap.parse_args()
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    with tempfile.TemporaryDirectory(prefix="bench-rt-") as tmp:
        log_dir = Path(tmp)
        if args.lockstep_runs:
            print(json.dumps({"lockstep": lockstep_rows(args.lockstep_runs, env, log_dir)}), flush=True)
        for loaded in (False, True) if args.load else (False,):
            hog = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if loaded else None
            try:
                time.sleep(1.0 if loaded else 0.0)
                if args.floor:
                    for row in floor_rows(args.seconds, args.rate, log_dir):
                        print(json.dumps({"loaded": loaded, "floor": row}), flush=True)
                for controller in args.controllers.split(","):
                    for budget in (int(b) for b in args.budgets.split(",")):
                        for _ in range(args.runs):
                            try:
                                row = realtime_row(controller, args.seconds, args.rate, budget, env, log_dir)
                            except RuntimeError as exc:
                                row = {"controller": controller, "budget": budget, "error": str(exc)}
                            print(json.dumps({"loaded": loaded, **row}), flush=True)
            finally:
                if hog is not None:
                    hog.kill()
                    hog.wait()


if __name__ == "__main__":
    main()
