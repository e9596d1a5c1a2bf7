"""PNG plot of a transient: bearing-1 time history and orbit (paper Figs. 4-5 style)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reports._pyplot import pyplot as _pyplot


def plot_transient(model, tr, eq, path: Path) -> Path:
    plt = _pyplot()
    c = model.bearing.clearance
    r = tr.relative_bearing(model, 0) / c
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    ax1.plot(tr.t, np.hypot(*r), lw=0.6)
    ax1.set_xlabel("time (s)")
    ax1.set_ylabel("eccentricity ratio, bearing 1")
    th = np.linspace(0, 2 * np.pi, 200)
    ax2.plot(np.cos(th), np.sin(th), "k-", lw=0.8)
    ax2.plot(r[0], r[1], lw=0.4)
    ax2.plot(*(np.array(eq.bearings[0].journal_displacement_m) / c), "r+")
    ax2.set_aspect("equal")
    ax2.set_xlabel("y / c_r")
    ax2.set_ylabel("z / c_r")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
