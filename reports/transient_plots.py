"""PNG plot of a transient: bearing-1 time history and orbit (paper Figs. 4-5 style)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reports._pyplot import pyplot, save_png
from reports.case import case_label, titled
from reports.envelope import fill_envelope


def plot_transient(model, tr, eq, path: Path, *, gamma: float | None = None, omega_w_rad_s: float | None = None,
                   keep: list | None = None) -> Path:
    """Eccentricity over time (min-max band), the orbit in the clearance circle, and a zoom on the orbit.

    ``gamma`` is the control coefficient the transient ran with (default: the model's), for the title.
    """
    plt = pyplot()
    c = model.bearing.clearance
    r = tr.relative_bearing(model, 0) / c
    r_e = np.array(eq.bearings[0].journal_displacement_m) / c
    case = case_label(bearing_length_m=model.bearing.length, speed_rad_s=eq.speed_rad_s,
                      omega_w_rad_s=omega_w_rad_s, gamma=model.gamma if gamma is None else gamma)
    fig, (ax1, ax2, ax3) = plt.subplots(1, 3, figsize=(13, 4.4), layout="constrained",
                                        gridspec_kw={"width_ratios": [1.6, 1, 1]})
    fill_envelope(ax1, tr.t, np.hypot(*r), color="tab:blue")
    ax1.set_xlabel("time (s)")
    ax1.set_ylabel("eccentricity ratio ε, bearing 1 (-)")
    ax1.set_xlim(tr.t[0], tr.t[-1])
    if tr.contact is not None:
        ax1.axhline(1.0, color="k", lw=0.8)
        ax1.set_title("the journal reached the wall: run stopped", fontsize=9)
    th = np.linspace(0, 2 * np.pi, 300)
    lo, hi = np.minimum(r.min(axis=1), r_e), np.maximum(r.max(axis=1), r_e)
    centre, half = 0.5 * (lo + hi), 0.5 * max(float(np.max(hi - lo)), 1e-3) * 1.15
    for ax in (ax2, ax3):
        ax.plot(np.cos(th), np.sin(th), "k-", lw=0.8, label="bearing clearance")
        ax.plot(r[0], r[1], lw=0.4, color="tab:blue", label="orbit")
        ax.plot(*r_e, "r+", ms=10, mew=1.5, label="equilibrium")
        ax.set_aspect("equal")
        ax.set_xlabel("y / c_r (horizontal, -)")
        ax.set_ylabel("z / c_r (vertical, -)")
    ax2.set_xlim(-1.05, 1.05)
    ax2.set_ylim(-1.05, 1.05)
    ax2.add_patch(plt.Rectangle(tuple(centre - half), 2 * half, 2 * half, fill=False, ec="tab:orange", lw=1.2))
    ax2.set_title(f"orbit in the clearance (c_r = {c * 1e6:.0f} µm)", fontsize=9)
    ax3.set_xlim(centre[0] - half, centre[0] + half)
    ax3.set_ylim(centre[1] - half, centre[1] + half)
    ax3.set_title("zoom (orange box)", fontsize=9)
    fig.legend(*ax3.get_legend_handles_labels(), loc="outside lower center", ncols=3, fontsize=8, frameon=False)
    fig.suptitle(titled("Transient, bearing 1", case), fontsize=10)
    return Path(save_png(fig, path, keep=keep))
