"""PNG of the critical whirl mode's shape along the shaft at the instability speed."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from plant.equilibrium import Equilibrium
from plant.fem import DOF_PER_NODE
from plant.linear import critical_mode
from plant.model import RotorModel
from plant.units import rad_s_to_rpm
from reports._pyplot import pyplot as _pyplot


@dataclass(frozen=True)
class ModeShape:
    """The critical mode phi (scaled as plant.linear.critical_mode: bearing 1 relative RMS = c_r1)."""

    eigenvalue: complex
    node_x: np.ndarray  # (n_nodes,) m
    shaft: np.ndarray  # (n_nodes, 2 [y, z]) complex nodal displacement
    foundation: np.ndarray  # (n_bearings, 2) complex foundation displacement (0 on rigid ground)
    bearing_x: np.ndarray  # (n_bearings,) m
    disk_x: np.ndarray  # (n_disks,) m
    clearance: float  # bearing 1's c_r, m

    def orbit_rms(self, z: np.ndarray) -> np.ndarray:
        """RMS radius of the orbit 2 Re(z e^{i t}) per row, in units of c_r1."""
        return np.sqrt(2.0) * np.linalg.norm(z, axis=-1) / self.clearance


def mode_shape(model: RotorModel, eq: Equilibrium) -> ModeShape:
    lam, phi = critical_mode(model, eq)
    x = phi[: model.n_dof]
    idx = DOF_PER_NODE * np.arange(model.n_nodes)
    shaft = np.stack([x[idx], x[idx + 1]], axis=1)
    fd = model.foundation_dofs
    found = np.where(fd < 0, 0.0, x[np.maximum(fd, 0)])
    return ModeShape(lam, model.node_x.copy(), shaft, found, model.node_x[list(model.bearing_nodes)],
                     model.node_x[list(model.disk_nodes)], model.bearing.clearance)


def plot_mode_shape(model: RotorModel, eq: Equilibrium, path: Path, *, n_phases: int = 8) -> Path:
    """Orbit size along the shaft (top) and the deflected shape u_y at ``n_phases`` phases (bottom)."""
    ms = mode_shape(model, eq)
    plt = _pyplot()
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    x_mm = 1e3 * ms.node_x
    ax1.plot(x_mm, ms.orbit_rms(ms.shaft), "b.-", label="shaft (absolute)")
    live = ~model.grounded
    ax1.plot(1e3 * ms.bearing_x[live], ms.orbit_rms(ms.foundation[live]), "rs", label="foundation")
    for i, xb in enumerate(ms.bearing_x):
        for ax in (ax1, ax2):
            ax.axvline(1e3 * xb, color="k", lw=0.8, ls="--", label="bearing" if (i == 0 and ax is ax1) else None)
    for i, xd in enumerate(ms.disk_x):
        for ax in (ax1, ax2):
            ax.axvline(1e3 * xd, color="g", lw=2, alpha=0.4, label="disk" if (i == 0 and ax is ax1) else None)
    ax1.set_ylabel("orbit RMS radius / c_r (bearing 1)")
    ax1.set_ylim(bottom=0)
    ax1.legend(fontsize=8)
    f_hz = ms.eigenvalue.imag / (2 * np.pi)
    ax1.set_title(f"critical mode at the instability speed {rad_s_to_rpm(eq.speed_rad_s):.1f} rpm "
                  f"(whirl {f_hz:.2f} Hz)")
    for k in range(n_phases):
        t = 2 * np.pi * k / n_phases
        ax2.plot(x_mm, 2 * np.real(ms.shaft[:, 0] * np.exp(1j * t)) / ms.clearance, lw=0.8)
    ax2.axhline(0, color="k", lw=0.5)
    ax2.set_ylabel("u_y / c_r over one whirl period")
    ax2.set_xlabel("axial position x (mm)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
