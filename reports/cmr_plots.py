"""PNG plots of the CMR predictions: branch (Fig. 3 style) and bearing orbits."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from plant.rotor_cmr import CMRStudy
from reports._pyplot import pyplot as _pyplot


def plot_branch(study: CMRStudy, path: Path, ax=None, label: str | None = None) -> Path:
    plt = _pyplot()
    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for stable, style in ((True, "o"), (False, "x")):
        pts = [(off, c.eccentricity_max(0)) for off, c in study.branch if c.stable == stable]
        if pts:
            x, y = zip(*pts, strict=True)
            kind = "stable" if stable else "unstable"
            ax.plot(x, y, style, ms=4, label=f"{label + ' ' if label else ''}{kind} (CMR P={study.order})")
    eps_e = np.hypot(*study.at_onset.cycle(0.0).r_e[0]) / study.at_onset.model.bearing.clearance
    ax.axhline(eps_e, color="k", lw=0.6)
    if study.fold:
        ax.plot(study.fold["speed_offset_rpm"], study.fold["eccentricity_max_bearing1"], "k*", ms=10, label="fold")
    ax.set_xlabel("speed offset from omega_w (rpm)")
    ax.set_ylabel("max eccentricity ratio, bearing 1")
    ax.legend(fontsize=8)
    if own:
        ax.set_title(f"Predicted limit cycles, gamma = {study.gamma:g} N/m^3")
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)
    return path


def plot_orbits(study: CMRStudy, path: Path) -> Path:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    c = study.at_onset.model.bearing.clearance
    t = np.linspace(0, 2 * np.pi, 200)
    ax.plot(np.cos(t), np.sin(t), "k-", lw=0.8, label="clearance")
    for off, cyc in study.branch[:: max(1, len(study.branch) // 8)]:
        r = cyc.relative[0] / c
        ax.plot(r[0], r[1], "-" if cyc.stable else "--", lw=1, label=f"{off:+.1f} rpm")
    ax.set_aspect("equal")
    ax.set_xlabel("y / c_r")
    ax.set_ylabel("z / c_r")
    ax.set_title("Bearing 1 orbits (CMR)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
