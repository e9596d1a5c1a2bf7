"""Validation plots: continuation over the CMR prediction (paper Fig. 3 style)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from plant.rotor_cmr import RPM, reduce_rotor
from reports._pyplot import pyplot as _pyplot


def cmr_curve(model, omega_w, offsets, *, gamma=None, order=11):
    pts = []
    x0 = sigma = None
    for off in offsets:
        red = reduce_rotor(model, omega_w + off / RPM, order=order, gamma=gamma, x0=x0, sigma=sigma)
        x0, sigma = red.equilibrium.x, red.param.lam
        pts += [(off, c.eccentricity_max(0), c.amplitude_rms(0), c.stable) for c in red.cycles()]
    return pts


def plot_continuation(model, omega_w, branch, path: Path, *, gamma=None, ax=None, label="") -> Path:
    plt = _pyplot()
    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(6.5, 4.5))
    p = np.array([q["speed_offset_rpm"] for q in branch.points])
    e = np.array([q["eccentricity_max_bearing1"] for q in branch.points])
    st = np.array([q["stable"] for q in branch.points])
    ax.plot(np.where(st, p, np.nan), np.where(st, e, np.nan), "b-", lw=1.5, label=f"{label}continuation, stable")
    ax.plot(np.where(~st, p, np.nan), np.where(~st, e, np.nan), "r--", lw=1.5, label=f"{label}continuation, unstable")
    if len(p):
        offs = np.linspace(max(p.min(), -20), min(p.max(), 20), 15)
        pts = cmr_curve(model, omega_w, offs, gamma=gamma)
        if pts:
            ax.plot([q[0] for q in pts if q[3]], [q[1] for q in pts if q[3]], "bo", ms=4, mfc="none",
                    label=f"{label}CMR P=11, stable")
            ax.plot([q[0] for q in pts if not q[3]], [q[1] for q in pts if not q[3]], "rx", ms=4,
                    label=f"{label}CMR P=11, unstable")
    for sp in branch.special_points:
        if sp["type"] == "fold":
            ax.plot(sp["speed_offset_rpm"], np.interp(sp["speed_offset_rpm"], p, e), "k*", ms=10)
    ax.set_xlabel("speed offset from omega_w (rpm)")
    ax.set_ylabel("max eccentricity ratio, bearing 1")
    ax.legend(fontsize=7)
    if own:
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)
    return path
