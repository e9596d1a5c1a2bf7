"""PNG plots of a co-simulation run: time history, orbit over the CMR reference, control force."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reports._pyplot import pyplot as _pyplot


def plot_run(rec, ref, clearance: float, stem: Path) -> list[str]:
    plt = _pyplot()
    c = clearance
    out = []

    def save(fig, suffix: str) -> None:
        p = Path(f"{stem}-{suffix}.png")
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        out.append(str(p))

    fig, ax = plt.subplots(figsize=(8, 3.8))
    ax.plot(rec.t, np.hypot(*rec.relative1) / c, lw=0.5, label="measured (FMU)")
    if ref.cycle is not None:
        ax.axhline(ref.cycle.eccentricity_max(0), color="r", lw=0.8, ls="--", label="CMR reference eps_max")
    ax.set_xlabel("simulated time (s)")
    ax.set_ylabel("eccentricity ratio, bearing 1")
    ax.legend(fontsize=8)
    save(fig, "time")

    fig, ax = plt.subplots(figsize=(5, 5))
    th = np.linspace(0, 2 * np.pi, 200)
    ax.plot(np.cos(th), np.sin(th), "k-", lw=0.8, label="clearance")
    k0 = max(0, rec.n - int(0.2 * rec.n))
    ax.plot(rec.relative1[0, k0:] / c, rec.relative1[1, k0:] / c, lw=0.6, label="measured, last 20 %")
    if ref.cycle is not None:
        rel = ref.cycle.relative[0] / c
        ax.plot(np.append(rel[0], rel[0, 0]), np.append(rel[1], rel[1, 0]), "r--", lw=1.2,
                label=f"CMR reference ({'stable' if ref.cycle.stable else 'unstable'})")
    ax.set_aspect("equal")
    ax.set_xlabel("y / c_r")
    ax.set_ylabel("z / c_r")
    ax.legend(fontsize=7)
    save(fig, "orbit")

    fig, ax = plt.subplots(figsize=(8, 3.2))
    ax.plot(rec.t, rec.force[0], lw=0.5, label="actuator 1")
    ax.plot(rec.t, rec.force[1], lw=0.5, label="actuator 2")
    ax.set_xlabel("simulated time (s)")
    ax.set_ylabel("control force (N)")
    ax.legend(fontsize=8)
    save(fig, "force")
    return out
