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


MARKERS = {"hopf": ("ks", "Hopf point"), "fold": ("k*", "fold of cycles"), "period_doubling": ("kD", "period doubling"),
           "neimark_sacker": ("k^", "Neimark-Sacker")}


def plot_continuation(model, omega_w, branch, path: Path, *, gamma=None, ax=None, label="", equilibria=None,
                      cmr: bool = True, keep: list | None = None) -> Path:
    """The continued cycles (max eccentricity of bearing 1 over speed) over the CMR's, with the equilibrium and
    the Hopf point the branch starts from, and every special point at its own located coordinates (never
    interpolated: a branch that turns back at a fold has two eccentricities at one speed).

    ``equilibria``: :func:`plant.rotor_continuation.continue_rotor_equilibria`'s result (the equilibrium curve
    and the Hopf point; None: not drawn); ``cmr``: draw the CMR's cycles (P = 11) over it; ``keep``: receives the
    figure instead of it being closed (tests)."""
    plt = _pyplot()
    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(6.5, 4.5))
    p = np.array([q["speed_offset_rpm"] for q in branch.points])
    e = np.array([q["eccentricity_max_bearing1"] for q in branch.points])
    st = np.array([q["stable"] for q in branch.points])
    ax.plot(np.where(st, p, np.nan), np.where(st, e, np.nan), "b-", lw=1.5, label=f"{label}continuation, stable")
    ax.plot(np.where(~st, p, np.nan), np.where(~st, e, np.nan), "r--", lw=1.5, label=f"{label}continuation, unstable")
    for mk in marked_points(branch, equilibria):
        style, name = MARKERS[mk["type"]]
        ax.plot(mk["speed_offset_rpm"], mk["eccentricity"], style, ms=9 if mk["type"] == "fold" else 6,
                label=f"{label}{name}")
    if equilibria is not None and equilibria.get("eccentricity_bearing1"):
        pe, ee, se = equilibrium_curve(equilibria)
        near = (pe >= min(p.min(initial=0.0), 0.0) - 5.0) & (pe <= max(p.max(initial=0.0), 0.0) + 5.0)
        ax.plot(np.where(se & near, pe, np.nan), np.where(se & near, ee, np.nan), "k-", lw=1,
                label=f"{label}equilibrium, stable")
        ax.plot(np.where(~se & near, pe, np.nan), np.where(~se & near, ee, np.nan), "k:", lw=1,
                label=f"{label}equilibrium, unstable")
    if len(p) and cmr:
        offs = np.linspace(max(p.min(), -20), min(p.max(), 20), 15)
        pts = cmr_curve(model, omega_w, offs, gamma=gamma)
        if pts:
            ax.plot([q[0] for q in pts if q[3]], [q[1] for q in pts if q[3]], "bo", ms=4, mfc="none",
                    label=f"{label}CMR P=11, stable")
            ax.plot([q[0] for q in pts if not q[3]], [q[1] for q in pts if not q[3]], "rx", ms=4,
                    label=f"{label}CMR P=11, unstable")
    ax.set_xlabel("speed offset from omega_w (rpm)")
    ax.set_ylabel("max eccentricity ratio, bearing 1")
    ax.legend(fontsize=7)
    if own:
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        if keep is None:
            plt.close(fig)
        else:
            keep.append(fig)
    return path


def equilibrium_curve(equilibria: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The equilibrium's (speed offset, eccentricity, stable) in speed order with its Hopf points in it, each
    counted on both sides (the stable and the unstable part meet there)."""
    pts = list(zip(equilibria["speed_offset_rpm"], equilibria["eccentricity_bearing1"], equilibria["stable"],
                   strict=True))
    for h in equilibria.get("hopf_points", []):
        if "eccentricity_bearing1" in h:
            pts += [(h["speed_offset_rpm"], h["eccentricity_bearing1"], True),
                    (h["speed_offset_rpm"], h["eccentricity_bearing1"], False)]
    pts.sort(key=lambda q: q[0])
    return (np.array([q[0] for q in pts]), np.array([q[1] for q in pts]), np.array([q[2] for q in pts], dtype=bool))


def marked_points(branch, equilibria=None) -> list[dict]:
    """Every point the figure marks, at its own computed coordinates: the Hopf point (the equilibrium's
    eccentricity where the equilibrium continuation located it) and the branch's located folds, period
    doublings and Neimark-Sacker points (the eccentricity of the cycle located there)."""
    out = []
    for h in ([] if equilibria is None else equilibria.get("hopf_points", [])):
        if "eccentricity_bearing1" in h:
            out.append({"type": "hopf", "speed_offset_rpm": h["speed_offset_rpm"],
                        "eccentricity": h["eccentricity_bearing1"]})
    for sp in branch.special_points:
        if sp["type"] in MARKERS and "eccentricity_max_bearing1" in sp:
            out.append({"type": sp["type"], "speed_offset_rpm": sp["speed_offset_rpm"],
                        "eccentricity": sp["eccentricity_max_bearing1"]})
    return out
