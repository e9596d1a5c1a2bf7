"""Stability analysis of a scenario: equilibrium, instability speed, Campbell data with tracked modes.

Layer 3 (model): may import layers 0-3 (jets, reduction core, actuator, model).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plant.equilibrium import Equilibrium, solve_equilibrium
from plant.linear import InstabilityResult, instability_speed
from plant.model import RotorModel, build_model
from plant.scenario import Scenario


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
    """Tracked modes over a speed grid: column k is one physical mode at every speed."""

    speeds_rad_s: np.ndarray  # (n_speeds,)
    eigenvalues: np.ndarray  # (n_speeds, n_modes) complex; column k follows one mode (eigenvector continuity)
    forward: np.ndarray  # (n_speeds, n_modes) bool: forward whirl at bearing 1
    continuity: np.ndarray  # (n_speeds, n_modes) MAC of each mode with its match at the previous speed (1 at the first)
    bearing_length_m: float = float("nan")
    gamma: float = 0.0

    def critical_mode(self, omega_w_rad_s: float) -> int:
        """Column of the mode that loses stability at omega_w: the largest real part just above it on the grid."""
        i = min(int(np.searchsorted(self.speeds_rad_s, omega_w_rad_s)), len(self.speeds_rad_s) - 1)
        return int(np.nanargmax(self.eigenvalues[i].real))


def whirl_direction(model: RotorModel, vec: np.ndarray) -> bool:
    """True when bearing 1's journal orbit in the mode turns like the spin (+y toward +z)."""
    y, z = vec[model.journal_dofs[0]]
    # orbit Re((y, z) e^{i t}): signed area rate ~ Im(conj(y) z) < 0 means y -> z rotation
    return bool(np.imag(np.conj(y) * z) < 0)


def modal_assurance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """MAC matrix |a_i^H b_j|^2 / (|a_i|^2 |b_j|^2) between the columns of two complex mode-shape sets."""
    num = np.abs(a.conj().T @ b) ** 2
    den = np.outer(np.sum(np.abs(a) ** 2, axis=0), np.sum(np.abs(b) ** 2, axis=0))
    return num / den


def track_modes(vals: list[np.ndarray], shapes: list[np.ndarray], n_modes: int) -> tuple[np.ndarray, np.ndarray]:
    """Follow the ``n_modes`` lowest-frequency modes of the first step through the later steps.

    ``vals[i]`` (m_i,) and ``shapes[i]`` (n, m_i) are the candidate eigenvalues and mode shapes at step i. Each
    step's modes are matched one-to-one to the previous step's by maximum total MAC (Hungarian assignment), so a
    mode keeps its column where two frequency curves cross, which sorting by frequency would swap. Returns the
    tracked eigenvalues (n_steps, n_modes) and the indices into each step's candidates (n_steps, n_modes); a mode
    with no candidate left is NaN / -1.
    """
    from scipy.optimize import linear_sum_assignment

    n_steps = len(vals)
    out = np.full((n_steps, n_modes), np.nan + 0j)
    idx = np.full((n_steps, n_modes), -1)
    first = np.argsort(vals[0].imag)[:n_modes]
    idx[0, : len(first)] = first
    out[0, : len(first)] = vals[0][first]
    for i in range(1, n_steps):
        live = np.flatnonzero(idx[i - 1] >= 0)
        mac = modal_assurance(shapes[i - 1][:, idx[i - 1, live]], shapes[i])
        rows, cols = linear_sum_assignment(-mac)
        idx[i, live[rows]] = cols
        out[i, live[rows]] = vals[i][cols]
    return out, idx


def _oscillatory_modes(model: RotorModel, eq: Equilibrium, n_modes: int) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues with positive imaginary part and their displacement mode shapes (n_dof, m)."""
    import scipy.linalg as la
    import scipy.sparse.linalg as spla

    from plant.linear import DENSE_EIG_LIMIT, first_order_pencil, state_matrix

    if model.n_state <= DENSE_EIG_LIMIT:
        vals, vecs = la.eig(state_matrix(model, eq))
    else:
        A, B = first_order_pencil(model, eq)
        k = min(4 * n_modes + 8, model.n_state - 2)  # margin: modes may leave the lowest n_modes as speed grows
        vals, vecs = spla.eigs(A, k=k, M=B, sigma=0.0, which="LM")
    keep = np.flatnonzero(vals.imag > 1e-6)
    return vals[keep], vecs[: model.n_dof, keep]


def campbell(model: RotorModel, speeds_rad_s: np.ndarray, n_modes: int = 12) -> CampbellData:
    """Eigenvalues and whirl direction of the ``n_modes`` lowest oscillatory modes, tracked over a speed grid.

    Modes are followed by eigenvector continuity (MAC of the displacement shapes, see ``track_modes``), so each
    column of the result is one physical mode; the grid should be fine enough that shapes change little per step.
    """
    vals, shapes, x_prev = [], [], None
    for s in speeds_rad_s:
        eq = solve_equilibrium(model, float(s), x_prev)
        x_prev = eq.x
        v, phi = _oscillatory_modes(model, eq, n_modes)
        vals.append(v)
        shapes.append(phi)
    lam, idx = track_modes(vals, shapes, n_modes)
    fwd = np.zeros(lam.shape, dtype=bool)
    cont = np.ones(lam.shape)
    for i in range(len(vals)):
        for k in np.flatnonzero(idx[i] >= 0):
            phi = shapes[i][:, idx[i, k]]
            fwd[i, k] = whirl_direction(model, phi)
            if i and idx[i - 1, k] >= 0:
                cont[i, k] = modal_assurance(shapes[i - 1][:, [idx[i - 1, k]]], phi[:, None])[0, 0]
    return CampbellData(np.asarray(speeds_rad_s), lam, fwd, cont, model.bearing.length, model.gamma)
