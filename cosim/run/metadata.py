"""What a run's log records about itself: the run's metadata record, the scenario and the DBC as attachments.

The law goes in as one JSON record (``run.law``, :meth:`controller.law.ControlLaw.to_dict`), read back by
:func:`cosim.replay.log_law`; the other values are text, as MCAP metadata are.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

from cosim.run.plan import RunPlan
from cosim.run.provenance import git_revision, versions
from cosim.run.setup import RunConfig
from plant.operating_point import rad_s_to_rpm
from plant.scenario import Scenario


def flatten(d: dict, prefix: str = "") -> dict[str, str]:
    """A nested dict as one level of dotted keys with repr() values."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = repr(v)
    return out


def run_metadata(scenario: Scenario, cfg: RunConfig, plan: RunPlan, fmu_guid: str) -> dict[str, dict[str, str]]:
    """The log's metadata records: run, scenario, versions, reference."""
    op, model = plan.op, plan.model
    speed, r_e = op.speed_rad_s, plan.r_e
    run = {k: str(v) for k, v in asdict(cfg).items() if k not in ("faults", "start_state", "speed_rpm", "law")}
    run.update({
        "law": json.dumps(cfg.law.to_dict()), "sample_rate_hz": repr(cfg.sample_rate_hz),
        "total_delay_samples": str(cfg.total_delay_samples),
        **{f"fault_{k}": str(v) for k, v in asdict(cfg.faults).items()},
        "name": cfg.name, "speed_rad_s": repr(speed), "speed_rpm": repr(rad_s_to_rpm(speed)),
        "instability_speed_rad_s": repr(op.omega_w_rad_s), "start": plan.start_description,
        "equilibrium_relative_y_m": repr(float(r_e[0])), "equilibrium_relative_z_m": repr(float(r_e[1])),
        "n_bearings": str(model.n_bearings), "n_actuators": str(model.n_actuators),
        "actuator_bearings": " ".join(str(b + 1) for b in model.actuator_bearings),
        "equilibrium_relative_m": " ".join(repr(float(v)) for v in op.relative_offset_m.ravel()),
        "radial_clearance_m": " ".join(repr(float(b.radial_clearance)) for b in model.layout.bearings),
        "git_revision": git_revision(), "fmu_guid": fmu_guid, "fmu_path": str(plan.fmu_path),
    })
    return {"run": run, "scenario": flatten(scenario.to_dict()), "versions": versions(),
            "reference": plan.reference.metadata()}


def run_attachments(scenario: Scenario) -> dict[str, tuple[str, bytes]]:
    """The scenario (JSON) and the bus contract's DBC, so a log explains itself."""
    import buscontract

    dbc = (Path(buscontract.__file__).parent / "rotor.dbc").read_bytes()
    return {"scenario.json": ("application/json", json.dumps(scenario.to_dict(), indent=2).encode()),
            "rotor.dbc": ("text/plain", dbc)}
