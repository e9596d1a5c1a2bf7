"""Time per step of the rotor's cycle continuation at `rotor-cosim continue`'s defaults, against a baseline
measured in the same run.

The timed call is the CLI's: ``continue_rotor_cycles(model, ntst=60, p_range_rpm=(-20, 20))`` on the 80-state
model.  The baseline is the same continuation with the general collocation solver
(``eliminate_positions=False``: dense LUs of the full 320 x 320 interval blocks); the candidate eliminates
the exact rows q' = v first.  The two alternate ``--repeats`` times, so load changes hit both; the script
prints medians of wall and CPU time per step, their ratio, the folds of both (they must agree), and the
load average before and after.  AUTO-07p takes 2.3 s per step on this model on this machine; the goal is
0.25 s.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_rotor_continuation.py --length 0.0175 --steps 30
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

AUTO_S_PER_STEP = 2.3
GOAL_S_PER_STEP = 0.25


def _load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--length", type=float, default=0.0175, help="bearing length, m (default 0.0175)")
    ap.add_argument("--steps", type=int, default=30, help="continuation steps per run (default 30)")
    ap.add_argument("--ntst", type=int, default=60, help="collocation intervals (default 60, the CLI's)")
    ap.add_argument("--repeats", type=int, default=3, help="runs of each solver, alternating (default 3)")
    ap.add_argument("--no-baseline", action="store_true", help="time only the candidate")
    a = ap.parse_args()

    from plant.linear import instability_speed
    from plant.model import build_model
    from plant.rotor_continuation import continue_rotor_cycles
    from plant.scenario import resolve_scenario

    model = build_model(resolve_scenario(None, [f"bearing.length={a.length}"]))
    w = instability_speed(model).speed_rad_s
    variants = {"positions eliminated": True} if a.no_baseline else {
        "general (baseline)": False, "positions eliminated": True}
    res: dict[str, dict[str, list]] = {k: {"wall": [], "cpu": [], "folds": [], "n": []} for k in variants}
    print(f"L_b = {a.length} m, {model.n_dof * 2} states, NTST {a.ntst}, {a.steps} steps, {a.repeats} repeats; "
          f"load average before: {_load()}; OPENBLAS_NUM_THREADS={os.environ['OPENBLAS_NUM_THREADS']}")
    for _ in range(a.repeats):
        for name, elim in variants.items():
            t0, c0 = time.perf_counter(), time.process_time()
            br = continue_rotor_cycles(model, omega_w=w, max_steps=a.steps, ntst=a.ntst, p_range_rpm=(-20.0, 20.0),
                                       eliminate_positions=elim)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            steps = len(br.points) - 1
            r = res[name]
            r["wall"].append(wall / steps)
            r["cpu"].append(cpu / steps)
            r["n"].append(br.raw.n_linearizations / steps)
            r["folds"] = [sp["speed_offset_rpm"] for sp in br.special_points if sp["type"] == "fold"]
    for name, r in res.items():
        wall, cpu = statistics.median(r["wall"]), statistics.median(r["cpu"])
        print(f"{name:>22}: wall {wall:.3f} s/step (runs {', '.join(f'{v:.3f}' for v in r['wall'])}), "
              f"CPU {cpu:.3f} s/step, {statistics.median(r['n']):.2f} linearizations/step, "
              f"folds {', '.join(f'{f:+.7f}' for f in r['folds'])} rpm; AUTO/this {AUTO_S_PER_STEP / wall:.1f}x, "
              f"goal {GOAL_S_PER_STEP} s/step {'met' if wall <= GOAL_S_PER_STEP else 'not met'}")
    if not a.no_baseline:
        b, c = res["general (baseline)"], res["positions eliminated"]
        fold_diff = max((abs(x - y) for x, y in zip(b["folds"], c["folds"], strict=False)), default=float("nan"))
        print(f"ratio baseline/candidate: wall {statistics.median(b['wall']) / statistics.median(c['wall']):.2f}, "
              f"CPU {statistics.median(b['cpu']) / statistics.median(c['cpu']):.2f}; "
              f"fold difference {fold_diff:.1e} rpm")
    print(f"load average after: {_load()}")


if __name__ == "__main__":
    main()
