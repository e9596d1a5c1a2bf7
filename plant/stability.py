"""Stability analysis of a scenario: equilibrium, instability speed, Campbell data (issue 2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plant.equilibrium import Equilibrium, solve_equilibrium
from plant.linear import InstabilityResult, eigenvalues, instability_speed
from plant.model import RotorModel, build_model
from plant.scenario import Scenario

RPM_PER_RAD_S = 30.0 / np.pi


@dataclass(frozen=True)
class StabilityReport:
    scenario: Scenario
    model: RotorModel
    instability: InstabilityResult

    @property
    def equilibrium(self) -> Equilibrium:
        return self.instability.equilibrium

    def to_dict(self) -> dict:
        inst = self.instability
        eq = self.equilibrium
        lam = inst.critical_eigenvalue
        m = self.model.masses
        return {
            "scenario": self.scenario.name,
            "instability_speed_rad_s": inst.speed_rad_s,
            "instability_speed_rpm": inst.speed_rpm,
            "whirl_frequency_hz": inst.whirl_frequency_hz,
            "whirl_ratio": inst.whirl_ratio,
            "critical_eigenvalue": [lam.real, lam.imag],
            "bearings": [
                {
                    "eccentricity_ratio": b.eccentricity_ratio,
                    "attitude_angle_deg": b.attitude_angle_deg,
                    "load_n": b.load_n,
                    "journal_displacement_um": [1e6 * b.journal_displacement_m[0], 1e6 * b.journal_displacement_m[1]],
                }
                for b in eq.bearings
            ],
            "disk_sag_um": 1e6 * eq.disk_sag_m,
            "foundation_sag_um": [1e6 * s for s in eq.foundation_sag_m],
            "masses_kg": {
                "shaft": m.shaft_kg, "disk": m.disk_kg, "journal_each": m.journal_kg,
                "foundation_each": m.foundation_kg, "rotor_total": m.rotor_kg,
                "journals": list(m.journals_kg), "foundations": list(m.foundations_kg),
            },
            "n_dof": self.model.n_dof,
        }


def analyze_stability(scenario: Scenario) -> StabilityReport:
    """Assemble the model, locate omega_w and describe the equilibrium there."""
    model = build_model(scenario)
    return StabilityReport(scenario, model, instability_speed(model))


@dataclass(frozen=True)
class CampbellData:
    speeds_rad_s: np.ndarray  # (n_speeds,)
    eigenvalues: np.ndarray  # (n_speeds, n_modes) complex, sorted by frequency per speed
    forward: np.ndarray  # (n_speeds, n_modes) bool: forward whirl at bearing 1


def whirl_direction(model: RotorModel, vec: np.ndarray) -> bool:
    """True when bearing 1's journal orbit in the mode turns like the spin (+y toward +z)."""
    y, z = vec[model.journal_dofs[0]]
    # orbit Re((y, z) e^{i t}): signed area rate ~ Im(conj(y) z) < 0 means y -> z rotation
    return bool(np.imag(np.conj(y) * z) < 0)


def campbell(model: RotorModel, speeds_rad_s: np.ndarray, n_modes: int = 12) -> CampbellData:
    """Eigenvalues (and whirl direction) of the n_modes lowest oscillatory modes over a speed grid."""
    import scipy.linalg as la

    from plant.linear import DENSE_EIG_LIMIT, state_matrix

    out = np.full((len(speeds_rad_s), n_modes), np.nan + 0j)
    fwd = np.zeros((len(speeds_rad_s), n_modes), dtype=bool)
    x_prev = None
    for i, s in enumerate(speeds_rad_s):
        eq = solve_equilibrium(model, float(s), x_prev)
        x_prev = eq.x
        if model.n_state <= DENSE_EIG_LIMIT:
            vals, vecs = la.eig(state_matrix(model, eq))
        else:
            vals = eigenvalues(model, eq, k=2 * n_modes + 4)
            vecs = None
        keep = np.flatnonzero(vals.imag > 1e-6)
        keep = keep[np.argsort(vals[keep].imag)][:n_modes]
        out[i, : len(keep)] = vals[keep]
        if vecs is not None:
            fwd[i, : len(keep)] = [whirl_direction(model, vecs[:, k]) for k in keep]
    return CampbellData(np.asarray(speeds_rad_s), out, fwd)
