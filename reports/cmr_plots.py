"""PNG plots of the CMR predictions: branch (Fig. 3 style) and bearing orbits.

Only valid predictions are drawn as cycles (:attr:`plant.rotor_cmr.PredictedCycle.valid`); invalid roots of
the amplitude equation (outside the series radius, through the wall, far from the whirl frequency, not
converged in the order) are shown as grey dots on the branch plot, clipped to the bearing, and labelled so.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from plant.cmr_study import CMRStudy
from reports._pyplot import pyplot as _pyplot

MAX_ORBITS = 10


def _order_label(study: CMRStudy) -> str:
    return f"P={study.order}" if study.convergence is None else "adaptive P"


def plot_branch(study: CMRStudy, path: Path, ax=None, label: str | None = None) -> Path:
    plt = _pyplot()
    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(6.5, 4.5))
    prefix = f"{label} " if label else ""
    for stable, style in ((True, "o"), (False, "x")):
        pts = [(off, c.eccentricity_max(0)) for off, c in study.branch if c.stable == stable and c.valid]
        if pts:
            x, y = zip(*pts, strict=True)
            kind = "stable" if stable else "unstable"
            ax.plot(x, y, style, ms=4, label=f"{prefix}{kind} (CMR {_order_label(study)})")
    bad = [(off, min(c.eccentricity_max(0), 1.0)) for off, c in study.branch if not c.valid]
    if bad:
        x, y = zip(*bad, strict=True)
        ax.plot(x, y, ".", color="0.6", ms=4, label=f"{prefix}invalid root (not a prediction)")
    eps_e = np.hypot(*study.at_onset.cycle(0.0).r_e[0]) / study.at_onset.model.bearing.clearance
    ax.axhline(eps_e, color="k", lw=0.6)
    if study.fold:
        ok = study.fold.get("valid", True)
        ax.plot(study.fold["speed_offset_rpm"], study.fold["eccentricity_max_bearing1"], "*", ms=10,
                color="k" if ok else "0.6", label="fold" if ok else "fold (not valid: outside radius/unconverged)")
    ax.set_xlabel("speed offset from omega_w (rpm)")
    ax.set_ylabel("max eccentricity ratio, bearing 1")
    ax.legend(fontsize=8)
    if own:
        ax.set_title(f"Predicted limit cycles, gamma = {study.gamma:g} N/m^3")
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)
    return path


def orbits_to_draw(study: CMRStudy, limit: int = MAX_ORBITS) -> list[tuple[float, object]]:
    """Up to ``limit`` valid cycles, stable and unstable alike: each kind gets a share in proportion to
    its count (at least one if it exists), evenly spread over the offsets."""
    groups = [[(off, c) for off, c in study.branch if c.valid and c.stable == s] for s in (True, False)]
    total = sum(len(g) for g in groups)
    chosen = []
    for g in groups:
        if not g:
            continue
        k = min(len(g), max(1, round(limit * len(g) / total)))
        idx = np.unique(np.linspace(0, len(g) - 1, k).round().astype(int))
        chosen.extend(g[i] for i in idx)
    return chosen


def plot_orbits(study: CMRStudy, path: Path) -> Path:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 6.0))
    c = study.at_onset.model.bearing.clearance
    t = np.linspace(0, 2 * np.pi, 200)
    ax.plot(np.cos(t), np.sin(t), "k-", lw=0.8, label="clearance")
    chosen = orbits_to_draw(study)
    colours = plt.get_cmap("tab10")
    for k, (off, cyc) in enumerate(chosen):
        r = cyc.relative[0] / c
        ax.plot(r[0], r[1], "-" if cyc.stable else "--", lw=1.2, color=colours(k % 10),
                label=f"{off:+.2f} rpm, {'stable' if cyc.stable else 'unstable'}, RMS {cyc.amplitude_rms(0):.3f}")
    if not chosen:
        ax.text(0.0, 0.0, "no valid predicted cycle", ha="center")
    ax.set_aspect("equal")
    ax.set_xlabel("y / c_r")
    ax.set_ylabel("z / c_r")
    ax.set_title(f"Bearing 1 orbits (CMR), gamma = {study.gamma:g} N/m^3\nsolid: stable, dashed: unstable")
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
