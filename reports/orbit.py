"""The orbit figure shared by run and replay: a zoom on the orbit beside the whole clearance circle for context."""

from __future__ import annotations

import numpy as np

from reports._pyplot import pyplot

MEASURED_COLOUR = "tab:blue"
REFERENCE_COLOUR = "tab:red"


def orbit_figure(measured: np.ndarray, reference: np.ndarray | None, clearance_m: float, title: str, *,
                 measured_label: str = "measured, last 20 %", reference_label: str = "CMR reference"):
    """Figure of bearing 1's relative orbit in units of c_r: zoomed (right) and inside the clearance (left).

    ``measured`` and ``reference`` are (2, n) relative displacements in m; the reference is a closed cycle.
    """
    plt = pyplot()
    c = clearance_m
    m = measured / c
    curves = [m]
    ref = None
    if reference is not None and reference.size:
        ref = np.column_stack([reference, reference[:, :1]]) / c
        curves.append(ref)
    pts = np.concatenate(curves, axis=1)
    lo, hi = pts.min(axis=1), pts.max(axis=1)
    centre = 0.5 * (lo + hi)
    half = 0.5 * max(float(np.max(hi - lo)), 1e-3) * 1.15  # square window with a margin
    fig, (ax_ctx, ax) = plt.subplots(1, 2, figsize=(9, 4.8), layout="constrained",
                                     gridspec_kw={"width_ratios": [1, 1.7]})
    th = np.linspace(0, 2 * np.pi, 300)
    for a in (ax_ctx, ax):
        a.plot(np.cos(th), np.sin(th), "k-", lw=0.8)
        a.plot(m[0], m[1], color=MEASURED_COLOUR, lw=0.6)
        if ref is not None:
            a.plot(ref[0], ref[1], "--", color=REFERENCE_COLOUR, lw=1.4)
        a.set_aspect("equal")
        a.set_xlabel("y / c_r (horizontal, -)")
        a.set_ylabel("z / c_r (vertical, -)")
    ax_ctx.add_patch(plt.Rectangle(tuple(centre - half), 2 * half, 2 * half, fill=False, ec="tab:orange", lw=1.2))
    ax_ctx.set_xlim(-1.05, 1.05)
    ax_ctx.set_ylim(-1.05, 1.05)
    ax_ctx.set_title(f"in the clearance circle (c_r = {c * 1e6:.0f} µm)\nbox: the zoom", fontsize=9)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_title("zoom on the orbit", fontsize=9)
    for s in ("top", "right", "bottom", "left"):
        ax.spines[s].set_color("tab:orange")
    handles = [plt.Line2D([], [], color=MEASURED_COLOUR, lw=0.8, label=measured_label),
               plt.Line2D([], [], color="k", lw=0.8, label="bearing clearance")]
    if ref is not None:
        handles.insert(1, plt.Line2D([], [], color=REFERENCE_COLOUR, ls="--", lw=1.4, label=reference_label))
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=8, frameon=False)
    fig.suptitle(title, fontsize=10)
    return fig
