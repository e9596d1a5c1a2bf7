"""A synthetic run log with a lock-step run's channels and message pattern (tests and benchmarks/bench_mcap.py).

Per sample, as the master writes: /plant (28 float64), /controller, /timing and two /can frames
(the 20-byte measurement and command). The motion is a whirl orbit of slowly growing amplitude with
full-precision float noise, so the chunks compress about as a real run's do.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from cosim.log.cdr import encode_f64_block
from cosim.log.schemas import CHANNELS, PLANT
from cosim.log.writer import RunLog

CLEARANCE_M = 9e-05
SPEED_RAD_S = 263.1
WHIRL_HZ = 19.7
BLOCK = 1000  # samples computed at once

METADATA = {"run": {"n_bearings": "2", "n_actuators": "2", "sample_rate_hz": "5000.0", "mode": "lockstep",
                    "speed_rad_s": repr(SPEED_RAD_S), "radial_clearance_m": f"{CLEARANCE_M!r} {CLEARANCE_M!r}",
                    "equilibrium_relative_y_m": "0.0", "equilibrium_relative_z_m": "0.0",
                    "equilibrium_relative_m": "0.0 0.0 0.0 0.0", "name": "synthetic"}}


def plant_rows(k0: int, n: int, rate_hz: float, rng: np.random.Generator) -> np.ndarray:
    """(n, 28) /plant rows of samples k0 .. k0 + n - 1 in PLANT's field order."""
    s = PLANT.float_slices()
    t = (k0 + 1 + np.arange(n)) / rate_hz
    rows = np.zeros((n, max(sl.stop for sl in s.values())))
    amp = 2e-5 * (1.0 + 0.01 * t)
    w = 2 * np.pi * WHIRL_HZ
    y, z = amp * np.cos(w * t), amp * np.sin(w * t)
    noise = 1e-9 * rng.standard_normal((n, 4))
    rows[:, s["t"]] = t[:, None]
    rows[:, s["speed_rad_s"]] = SPEED_RAD_S
    rows[:, s["journal_displacement"]] = np.stack([y, z, 0.8 * y, 0.8 * z], axis=1) + noise
    rows[:, s["foundation_displacement"]] = 0.05 * rows[:, s["journal_displacement"]] + noise * 0.1
    rows[:, s["journal_velocity"]] = w * np.stack([-z, y, -0.8 * z, 0.8 * y], axis=1) + noise
    rows[:, s["foundation_velocity"]] = 0.05 * rows[:, s["journal_velocity"]]
    rows[:, s["eccentricity_ratio"]] = np.stack([np.hypot(y, z), 0.8 * np.hypot(y, z)], axis=1) / CLEARANCE_M
    rows[:, s["bearing_force"]] = -3e6 * rows[:, s["journal_displacement"]]
    rows[:, s["fmu_control_force"]] = np.clip(-8e13 * y[:, None] ** 3, -1, 1)
    rows[:, s["command_force"]] = rows[:, s["fmu_control_force"]]
    return rows


def write_samples(log: RunLog, seconds: float, rate_hz: float = 5000.0, *, seed: int = 0,
                  on_sample: Callable[[int], None] | None = None) -> tuple[int, list[float]]:
    """Write ``seconds`` of samples into an open ``log``; returns (samples, wall time of each sample's writes).

    ``on_sample(k)``: called after sample k is written (outside the timed part).
    """
    rng = np.random.default_rng(seed)
    n_total = int(round(seconds * rate_hz))
    costs: list[float] = []
    clock = time.perf_counter
    for k0 in range(0, n_total, BLOCK):
        n = min(BLOCK, n_total - k0)
        rows = plant_rows(k0, n, rate_hz, rng)
        walls = 1e-4 + 2e-5 * rng.standard_normal((n, 3))
        meas = rng.integers(0, 256, (n, 20), dtype=np.uint8)
        for i in range(n):
            k = k0 + i
            t = rows[i, 0]
            tm = k / rate_hz
            f = rows[i, 26]  # command_force[0]
            payload = encode_f64_block(rows[i])
            mbytes, cbytes = bytes(meas[i]), bytes(meas[i, ::-1])
            c0 = clock()
            log.write("/can", tm, tm, 0x100, False, True, False, 20, mbytes)
            log.write("/can", tm, tm, 0x110, False, True, True, 20, cbytes)
            log.write_raw("/plant", t, payload)
            log.write("/controller", t, t, (f, f), False, False, False, 0, 0)
            log.write("/timing", t, t, walls[i, 0], walls[i, 1], walls[i, 2], 0.7, 0.0, 0)
            costs.append(clock() - c0)
            if on_sample is not None:
                on_sample(k)
    return n_total, costs


def reference_values() -> tuple:
    """A /reference message: one whirl period of the synthetic orbit."""
    th = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    y, z = 2e-5 * np.cos(th), 2e-5 * np.sin(th)
    return (0.0, SPEED_RAD_S, -8e13, 2e-5 / np.sqrt(2), 2e-5 / CLEARANCE_M, WHIRL_HZ, True, y, z, 0.05 * y)


def synthetic_log(path: str | Path, seconds: float, rate_hz: float = 5000.0, *, seed: int = 0,
                  **log_kwargs) -> tuple[RunLog, list[float]]:
    """A complete synthetic run log at ``path``; returns the (closed) RunLog and the per-sample write costs."""
    with RunLog(path, CHANNELS, metadata=METADATA, **log_kwargs) as log:
        log.started("/events", 0.0, 0.0, "run_started", "synthetic")
        log.write("/reference", 0.0, *reference_values())
        n, costs = write_samples(log, seconds, rate_hz, seed=seed)
        t_end = n / rate_hz
        log.write("/events", t_end, t_end, "run_finished", "completed: synthetic")
    return log, costs
