"""Everything a run needs before its loop, computed once: operating point, reference, start state and FMU.

:func:`prepare_run` serves the run over the bus, the in-process run (sweeps) and the rehearsal, so all
three start from the same numbers.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.run.loop import SlotMap
from cosim.run.reference import Reference, reference_cycle
from cosim.run.setup import RunConfig
from plant.model import RotorModel, build_model
from plant.operating_point import OperatingPoint
from plant.scenario import Scenario


def fmu_for(scenario: Scenario, op: OperatingPoint, cache_dir: Path) -> Path:
    """The plant FMU for this scenario at the operating point's speed, rebuilt only when missing or stale.

    Safe with any number of processes building the same FMU: each builds under a unique temporary
    name and renames it into place atomically (the last rename wins; all are identical).
    """
    from fmu_export.build import GENERATOR, build_fmu, shell_source

    speed = op.speed_rad_s
    key = hashlib.sha256(json.dumps({"scenario": scenario.to_dict(), "speed": round(speed, 9),
                                     "generator": GENERATOR}, sort_keys=True).encode()
                         + shell_source().read_bytes()).hexdigest()[:16]
    path = cache_dir / f"rotor-{key}.fmu"
    if not path.exists():
        cache_dir.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f"rotor-{key}.", suffix=".fmu", dir=cache_dir)
        os.close(fd)
        tmp = Path(tmp_name)
        try:
            build_fmu(scenario, tmp, speed_rad_s=speed)
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
    return path


@dataclass(frozen=True)
class RunPlan:
    """Everything a run needs before its loop, computed once."""

    scenario: Scenario
    model: RotorModel
    op: OperatingPoint
    reference: Reference
    start_state: np.ndarray
    start_description: str
    fmu_path: Path

    @property
    def r_e(self) -> np.ndarray:
        """Bearing 1's equilibrium relative displacement (y, z), m: the summary's amplitude centre."""
        return self.op.relative_offset_m[0]


def run_reference(op: OperatingPoint, cfg: RunConfig) -> Reference:
    """The run's reference: the CMR with the run's own ZOH + N-sample delay (unless cfg.reference_delay is off),
    or where the series is out of its depth the full model's orbit with that delay and the force limits
    (cosim.run.reference).

    Each actuator takes its bus slot's gamma and force limit (one value when they agree); the delay is slot 1's.
    """
    n = max(op.model.n_actuators, 1)
    return reference_cycle(op, cfg.cmr_gamma(op.model.n_actuators), order=cfg.reference_order,
                           actuator=cfg.reference_actuator, force_limit_n=cfg.law.force_limits_n[:n],
                           exact=cfg.exact_reference)


def prepare_run(scenario: Scenario, cfg: RunConfig, *, omega_w_rad_s: float | None = None,
                op: OperatingPoint | None = None, fmu_cache: Path | None = None) -> RunPlan:
    """Model, operating point, reference cycle, start state and FMU of a run (cfg validated first)."""
    from plant.transient import start_state_at

    if op is None:
        model = build_model(scenario)
        op = cfg.operating_point(model, omega_w_rad_s)
    model = op.model
    SlotMap(model.n_bearings, model.actuator_bearings)  # more actuators than the bus's slots: ValueError
    ref = run_reference(op, cfg)
    if cfg.start_state is not None:
        w0, desc = np.asarray(cfg.start_state, dtype=float), "given state"
    else:
        amp = cfg.start_amplitude
        # on the reference cycle's family; a collocated cycle has no family but its own, and is started on only when
        # it is stable (a run on an unstable cycle leaves it in a direction rounding decides)
        family = ref.cycle is not None and (ref.source == "series" or ref.cycle.stable)
        if amp is None:
            amp = ref.cycle.amplitude_rms(0) if family else 0.03
        if family and amp > 0.0:
            w0, desc = ref.start_state(amp, op.equilibrium.state), f"cycle at RMS {amp:.4g} c_r" + (
                "" if ref.source == "series" else f" ({ref.source})")
        else:
            w0, _ = start_state_at(op, "perturbed", amp, gamma=cfg.cmr_gamma(model.n_actuators))
            desc = f"perturbed at RMS {amp:.4g} c_r"
    fmu_path = fmu_for(scenario, op, fmu_cache or cfg.log_dir / ".fmu-cache")
    return RunPlan(scenario, model, op, ref, w0, desc, fmu_path)
