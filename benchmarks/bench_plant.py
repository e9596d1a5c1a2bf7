"""Benchmark: model assembly + instability speed (issue 2) and CMR cost vs order and mesh size (issue 3).

Run:  .venv/bin/python benchmarks/bench_plant.py [--repeats 5]
Prints medians over repeats, and ratios against a baseline measured in the same run.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
from _timing import median_time  # benchmarks/_timing.py, beside this script

from plant.linear import instability_speed
from plant.model import build_model
from plant.rotor_cmr import reduce_rotor
from plant.scenario import apply_overrides, load_scenario


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--big", action="store_true", help="include the 128-element CMR at orders 11 and 15")
    ap.add_argument("--huge", action="store_true", help="also time the 2,500-element (10,008 DOF) model once")
    args = ap.parse_args()
    print(f"python {platform.python_version()}, {platform.machine()}, numpy {np.__version__}")
    base = load_scenario()

    def assemble_and_locate(elements: int):
        m = build_model(apply_overrides(base, [f"mesh.elements={elements}"]))
        return instability_speed(m)

    print("\n## Assembly + instability speed (median of", args.repeats, "runs)")
    print("| elements | DOFs | time (s) | ratio to 8 elements |")
    t8 = median_time(lambda: assemble_and_locate(8), args.repeats)
    for el in (8, 32, 128):
        t = t8 if el == 8 else median_time(lambda el=el: assemble_and_locate(el), max(1, args.repeats // 2))
        print(f"| {el} | {4 * (el + 1) + 4} | {t:.3f} | {t / t8:.1f} |")

    print("\n## CMR reduction at omega_w (median of", args.repeats, "runs)")
    print("| elements | order P | time (s) | ratio to (8, P=5) |")
    models = {}
    for el in (8, 32, 128):
        m = build_model(apply_overrides(base, [f"mesh.elements={el}"]))
        models[el] = (m, instability_speed(m).speed_rad_s)
    m8, w8 = models[8]
    t_ref = median_time(lambda: reduce_rotor(m8, w8, order=5), args.repeats)
    grid = [(8, 3), (8, 5), (8, 7), (8, 11), (8, 15), (32, 5), (32, 11), (128, 5)]
    if args.big:
        grid += [(128, 11), (128, 15)]
    for el, order in grid:
        m, w = models[el]
        t = median_time(lambda m=m, w=w, order=order: reduce_rotor(m, w, order=order), args.repeats)
        print(f"| {el} | {order} | {t:.3f} | {t / t_ref:.1f} |")
    if args.huge:
        huge_model(base)


def huge_model(base) -> None:
    """One timing of each step on a 2,500-element (10,008 DOF) model."""
    print("\n## 2,500 elements, one run each")
    t0 = time.perf_counter()
    m = build_model(apply_overrides(base, ["mesh.elements=2500"]))
    print(f"| assembly ({m.n_dof} DOFs) | {time.perf_counter() - t0:.2f} s |")
    t0 = time.perf_counter()
    w = instability_speed(m).speed_rad_s
    print(f"| instability speed | {time.perf_counter() - t0:.2f} s |")
    for order in (5, 11):
        t0 = time.perf_counter()
        red = reduce_rotor(m, w, order=order)
        print(f"| CMR P={order} | {time.perf_counter() - t0:.2f} s | c1 = {red.normal_form()['c1']:.6f} |")


if __name__ == "__main__":
    main()
