"""Sweep plots: amplitude vs gamma per force limit, required force vs target amplitude, margin vs delay."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reports._pyplot import pyplot as _pyplot


def _save(fig, path: Path) -> str:
    """Write ``fig`` as a PNG and close it; returns the path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)


def plot_sweep(rows: list[dict], target: float, out: Path) -> list[str]:
    plt = _pyplot()
    ok = [r for r in rows if r.get("outcome") != "error" and r.get("amplitude_rms_bearing1") is not None]
    paths = []
    if not ok:
        return paths

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for f in sorted({r.get("force_limit", 1.0) for r in ok}):
        sel = sorted((r for r in ok if r.get("force_limit", 1.0) == f and r.get("delay_samples", 0) == 0),
                     key=lambda r: r.get("gamma", 0))
        if sel:
            ax.plot([-r.get("gamma", 0) for r in sel], [r["amplitude_rms_bearing1"] for r in sel], "o-", ms=4,
                    label=f"F_max = {f:g} N")
    ax.axhline(target, color="k", ls="--", lw=0.8, label="target")
    ax.set_xscale("symlog", linthresh=1e12)
    ax.set_xlabel("-gamma (N/m^3)")
    ax.set_ylabel("measured RMS / c_r (bearing 1)")
    ax.legend(fontsize=8)
    paths.append(_save(fig, out / "amplitude_vs_gamma.png"))

    good = [r for r in ok if r["outcome"] in ("whirl", "decay")]
    if good:
        targets = np.linspace(min(r["amplitude_rms_bearing1"] for r in good), max(r["amplitude_rms_bearing1"]
                                                                                   for r in good), 30)
        need = [min((r["control_force_peak_n"] for r in good if r["amplitude_rms_bearing1"] <= a), default=np.nan)
                for a in targets]
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.plot(targets, need, "-")
        ax.set_xlabel("target RMS / c_r")
        ax.set_ylabel("smallest peak actuator force (N)")
        paths.append(_save(fig, out / "force_vs_target.png"))

    delays = sorted({r.get("delay_samples", 0) for r in ok})
    if len(delays) > 1:
        fig, ax = plt.subplots(figsize=(6, 4))
        for g in sorted({r.get("gamma") for r in ok}):
            sel = sorted((r for r in ok if r.get("gamma") == g), key=lambda r: r.get("delay_samples", 0))
            ax.plot([r.get("delay_samples", 0) for r in sel], [r["growth_rate_per_s"] for r in sel], "o-", ms=4,
                    label=f"gamma = {g:g}")
        ax.axhline(0, color="k", lw=0.6)
        ax.set_xlabel("sampling delay (samples)")
        ax.set_ylabel("measured growth rate (1/s); > 0 = margin lost")
        ax.legend(fontsize=7)
        paths.append(_save(fig, out / "margin_vs_delay.png"))
    return paths
