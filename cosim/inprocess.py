"""In-process lock-step co-simulation: the same controller code and the same DBC quantization, no bus.

Sweeps run thousands of points, so each point skips the processes and the hub. The controller
core is called directly, and every measurement and command still goes through the DBC codec's
encode/decode, so the numbers are those of the separate-process run, bit for bit
(tests/test_sweep.py shows it).
"""

from __future__ import annotations

import time

import numpy as np

from cosim.master import RunRecord
from cosim.reference import reference_cycle
from cosim.run import RPM, RunConfig, _start_state, fmu_for, summarize
from plant.linear import instability_speed
from plant.model import build_model
from plant.scenario import Scenario


def run_inprocess(scenario: Scenario, cfg: RunConfig, *, fmu_cache: str | None = None,
                  omega_w_rad_s: float | None = None) -> dict:
    """One lock-step run with the controller core in this process; returns the same summary as run_cosim.

    ``omega_w_rad_s``: the scenario's instability speed when the caller already has it (a sweep computes
    it once per scenario); it skips the scan, which is most of a point's setup.
    """
    from buscontract.codec import Codec
    from buscontract.messages import Measurement
    from controller.core import ControllerCore, CoreConfig, Mode
    from controller.law import LawParams
    from cosim.plant_fmu import PlantError, PlantFMU

    cfg.validate()
    t_setup = time.perf_counter()
    model = build_model(scenario)
    omega_w = instability_speed(model).speed_rad_s if omega_w_rad_s is None else float(omega_w_rad_s)
    speed = cfg.speed_rpm / RPM if cfg.speed_rpm is not None else omega_w + cfg.speed_offset_rpm / RPM
    ref = reference_cycle(model, speed, cfg.gamma, order=cfg.reference_order)
    w0, _ = _start_state(model, speed, cfg, ref)
    from pathlib import Path

    fmu_path = fmu_for(scenario, speed, Path(fmu_cache) if fmu_cache else cfg.log_dir / ".fmu-cache")
    codec = Codec()
    meas_spec, cmd_spec = codec.spec_for_id(0x100), codec.spec_for_id(0x110)
    core = ControllerCore(CoreConfig(LawParams(cfg.gamma, cfg.force_limit_n, cfg.delay_samples), Mode.LOCKSTEP,
                                     cfg.sample_rate_hz))
    dt = 1.0 / cfg.sample_rate_hz
    n_steps = int(round(cfg.duration_s * cfg.sample_rate_hz))
    rec = RunRecord.allocate(n_steps)
    n = model.n_dof
    plant = PlantFMU(fmu_path, instance_name="sweep")
    setup_s = time.perf_counter() - t_setup
    try:
        sample = plant.initialize(speed, w0[:n], w0[n:], gamma=0.0)
        t0 = time.perf_counter()
        for k in range(n_steps):
            t = k * dt
            c0 = time.perf_counter()
            u = (float(sample.foundation[0]), float(sample.foundation[2]))
            m = codec.decode(meas_spec, codec.encode_measurement(Measurement(k % (1 << 32), u, speed), k & 0xFF))
            cmd = core.on_measurement(m, t)
            cmd = codec.decode(cmd_spec, codec.encode_command(cmd, k & 0xFF))
            f0 = time.perf_counter()
            try:
                sample = plant.step(t, dt, cmd.force)
            except PlantError as exc:
                rec.end_reason, rec.end_detail = "contact" if plant.contact() else "plant_error", str(exc)
                break
            f1 = time.perf_counter()
            raw = sample.raw
            i = rec.n
            rec.t[i] = t + dt
            rec.relative1[:, i] = raw[0:2] - raw[4:6]
            rec.u_yf[:, i] = raw[4], raw[6]
            rec.force[:, i] = cmd.force
            rec.saturated[:, i] = cmd.saturated
            rec.failsafe[i] = cmd.failsafe
            rec.eccentricity[:, i] = raw[16:18]
            rec.fmu_wall_s[i] = f1 - f0
            rec.bus_wall_s[i] = f0 - c0
            rec.cycle_wall_s[i] = time.perf_counter() - c0
            rec.n += 1
        rec.wall_s = time.perf_counter() - t0
    finally:
        plant.close()
    rec.deadline_misses = int(np.sum(rec.cycle_wall_s[: rec.n] > dt))
    out = summarize(model, rec.trimmed(), ref, speed, omega_w, cfg, {}, None, None, setup_s)
    out["controller_mode"] = "in-process"
    return out, rec.trimmed()
