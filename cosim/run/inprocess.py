"""In-process lock-step co-simulation: the same controller code and the same DBC quantization, no bus.

Sweeps run thousands of points, so each point skips the processes and the bus. The one lock-step
loop (:func:`cosim.run.loop.run_lockstep`) drives the controller core through
:class:`cosim.run.loop.InProcessExchange`, where every measurement and command still goes through the
DBC codec's encode/decode, so the numbers are those of the separate-process run, bit for bit
(tests/test_sweep.py shows it).
"""

from __future__ import annotations

import time
from pathlib import Path

from cosim.run.exchange import InProcessExchange
from cosim.run.loop import LoopOptions, run_lockstep
from cosim.run.plan import prepare_run
from cosim.run.report import summarize
from cosim.run.setup import RunConfig
from plant.scenario import Scenario


def run_inprocess(scenario: Scenario, cfg: RunConfig, *, fmu_cache: str | None = None,
                  omega_w_rad_s: float | None = None) -> tuple[dict, object]:
    """One lock-step run with the controller core in this process; returns (summary, record).

    ``omega_w_rad_s``: the scenario's instability speed when the caller already has it (a sweep computes
    it once per scenario); it skips the scan, which is most of a point's setup.
    """
    from cosim.run.plant_fmu import PlantFMU

    t_setup = time.perf_counter()
    plan = prepare_run(scenario, cfg, omega_w_rad_s=omega_w_rad_s, fmu_cache=Path(fmu_cache) if fmu_cache else None)
    exchange = InProcessExchange(cfg.law_params(), cfg.sample_rate_hz)
    n = plan.model.n_dof
    plant = PlantFMU(plan.fmu_path, instance_name="sweep")
    setup_s = time.perf_counter() - t_setup
    opts = LoopOptions(sample_rate_hz=cfg.sample_rate_hz, mode="lockstep", handle_signals=False)
    try:
        plant.initialize(plan.op.speed_rad_s, plan.start_state[:n], plan.start_state[n:], gamma=0.0)
        rec = run_lockstep(plant, exchange, None, speed_rad_s=plan.op.speed_rad_s, duration_s=cfg.duration_s,
                           opts=opts)
    finally:
        plant.close()
    rec = rec.trimmed()
    out = summarize(plan, rec, cfg, {}, None, None, setup_s)
    out["controller_mode"] = "in-process"
    return out, rec
