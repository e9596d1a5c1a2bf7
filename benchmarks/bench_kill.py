"""Benchmark: kill -9 of a run at a random moment, N times; every log must stay readable (issue 26).

Run:  .venv/bin/python benchmarks/bench_kill.py [--kills 20] [--seed 1]

Each time `rotor-cosim run --duration 60 --bus rotorbus:CH --no-plots --log X` starts, and a random 0-10 s
after its first measurement its master process gets SIGKILL (its controller child follows by the parent-death
signal). A listener on the same rotorbus channel -- another process, which the kill does not touch -- keeps the
highest SampleIndex of the measurements it saw, i.e. how far the run got. Then `rotor-cosim replay X --info
--json` must read the log, and the loss is the simulated time reached minus the time the log keeps. Prints one
JSON line per kill and a summary line.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RATE = 5000.0

LISTENER = """
import signal, sys
from buscontract.codec import Codec
from buscontract.rotorbus import RotorBus
codec, top, stop = Codec(), -1, []
signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
with RotorBus(sys.argv[1]) as bus:
    print("ready", flush=True)
    while not stop:
        msg = bus.recv(0.05)
        if msg is not None and msg.arbitration_id == codec.measurement.frame_id:
            try:
                k = codec.decode(codec.measurement, msg.data).sample_index
            except Exception:
                continue
            if top < 0:
                print("running", flush=True)
            top = max(top, k)
print(top, flush=True)
"""


def one(k: int, delay_s: float, tmp: Path, env: dict) -> dict:
    channel = f"kill-{os.getpid()}-{k}"
    log = tmp / f"k{k}.mcap"
    listener = subprocess.Popen([sys.executable, "-c", LISTENER, channel], stdout=subprocess.PIPE, text=True, env=env)
    assert listener.stdout.readline().strip() == "ready"
    run = subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", "--duration", "60", "--bus",
                            f"rotorbus:{channel}", "--no-plots", "--log", str(log)], cwd=ROOT, env=env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    assert listener.stdout.readline().strip() == "running"  # the loop has started: the log exists
    time.sleep(delay_s)
    run.send_signal(signal.SIGKILL)
    run.wait()
    time.sleep(0.5)
    listener.send_signal(signal.SIGTERM)
    top = int(listener.communicate(timeout=30)[0].strip().splitlines()[-1])
    reached = (top + 1) / RATE if top >= 0 else 0.0
    info = subprocess.run([sys.executable, "-m", "cosim.cli", "replay", str(log), "--info", "--json"], cwd=ROOT,
                          env=env, capture_output=True, text=True)
    row = {"kill": k, "after_s": round(delay_s, 2), "reached_s": reached, "replay_exit": info.returncode}
    if info.returncode == 0:
        d = json.loads(info.stdout)
        row.update(kept_s=d["simulated_s"], complete=d["complete"], lost_s=round(reached - d["simulated_s"], 4),
                   messages=d["messages"])
    else:
        row["error"] = (info.stderr.strip().splitlines() or ["?"])[-1]
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kills", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    rng = random.Random(args.seed)
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-kill-") as tmp:
        for k in range(args.kills):
            row = one(k, rng.uniform(0.0, 10.0), Path(tmp), env)
            rows.append(row)
            print(json.dumps(row), flush=True)
    readable = [r for r in rows if r["replay_exit"] == 0]
    lost = [r["lost_s"] for r in readable if r["reached_s"] > 0]
    print(json.dumps({"kills": len(rows), "readable": len(readable), "max_lost_s": max(lost, default=None),
                      "median_lost_s": sorted(lost)[len(lost) // 2] if lost else None,
                      "load": os.getloadavg()}), flush=True)


if __name__ == "__main__":
    main()
