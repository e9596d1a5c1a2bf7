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


def bearings_figure(measured: np.ndarray, references: np.ndarray | None, clearances_m, title: str, *,
                    reference_label: str = "CMR reference"):
    """One panel per bearing: its relative orbit in units of its own c_r (zoomed on the orbit).

    ``measured``: (n_bearings, 2, n) relative displacements, m; ``references``: (n_bearings, 2, m) closed
    cycles or None.
    """
    plt = pyplot()
    nb = measured.shape[0]
    cols = min(nb, 4)
    rows = -(-nb // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols + 0.6, 3.3 * rows + 0.8), layout="constrained",
                             squeeze=False)
    for k, ax in enumerate(axes.ravel()):
        if k >= nb:
            ax.set_visible(False)
            continue
        c = float(clearances_m[k])
        m = measured[k] / c
        ax.plot(m[0], m[1], color=MEASURED_COLOUR, lw=0.6)
        pts = [m]
        if references is not None and references[k].size:
            r = np.column_stack([references[k], references[k][:, :1]]) / c
            ax.plot(r[0], r[1], "--", color=REFERENCE_COLOUR, lw=1.2)
            pts.append(r)
        p = np.concatenate(pts, axis=1)
        lo, hi = p.min(axis=1), p.max(axis=1)
        centre, half = 0.5 * (lo + hi), 0.5 * max(float(np.max(hi - lo)), 1e-3) * 1.15
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_aspect("equal")
        ax.set_title(f"bearing {k + 1} (c_r = {c * 1e6:.0f} µm)", fontsize=9)
        ax.set_xlabel("y / c_r (horizontal, -)")
        ax.set_ylabel("z / c_r (vertical, -)")
    handles = [plt.Line2D([], [], color=MEASURED_COLOUR, lw=0.8, label="measured, last 20 %")]
    if references is not None:
        handles.append(plt.Line2D([], [], color=REFERENCE_COLOUR, ls="--", lw=1.2, label=reference_label))
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=8, frameon=False)
    fig.suptitle(title, fontsize=10)
    return fig
