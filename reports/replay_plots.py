"""Figures of a replayed MCAP log: envelope, orbit over the reference, spectrum, force, timing histogram."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cosim.replay import plant_and_timing, reference_orbit
from cosim.runlog import read_metadata


def plot_log(path: str | Path, out_dir: str | Path) -> list[str]:
    """Time history, orbit over the reference orbit, spectrum (whirl frequency), control force, timing histogram."""
    from scipy.signal import welch

    from reports._pyplot import pyplot as _pyplot

    plt = _pyplot()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = Path(path).stem
    cols, cyc = plant_and_timing(path)
    meta = read_metadata(path)
    c = float(meta.get("scenario", {}).get("bearing.radial_clearance", "9e-05"))
    ref = reference_orbit(path)
    out = []

    def save(fig, name):
        p = out_dir / f"{stem}-{name}.png"
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        out.append(str(p))

    n = len(cols.t)
    bins = max(1, n // 2000)  # min/max envelope keeps the plot honest at any length
    m = (n // bins) * bins
    eps = np.hypot(*cols.relative1[:, :m]) / c
    tb = cols.t[:m].reshape(-1, bins)[:, 0]
    fig, ax = plt.subplots(figsize=(8, 3.6))
    ax.fill_between(tb, eps.reshape(-1, bins).min(1), eps.reshape(-1, bins).max(1), lw=0, alpha=0.6)
    ax.set_xlabel("simulated time (s)")
    ax.set_ylabel("eccentricity ratio, bearing 1")
    save(fig, "time")

    fig, ax = plt.subplots(figsize=(5, 5))
    th = np.linspace(0, 2 * np.pi, 200)
    ax.plot(np.cos(th), np.sin(th), "k-", lw=0.8)
    k0 = max(0, n - n // 5)
    ax.plot(cols.relative1[0, k0:] / c, cols.relative1[1, k0:] / c, lw=0.5, label="measured, last 20 %")
    if ref is not None and len(ref["orbit_y"]):
        ax.plot(np.append(ref["orbit_y"], ref["orbit_y"][0]) / c, np.append(ref["orbit_z"], ref["orbit_z"][0]) / c,
                "r--", label="CMR reference")
    ax.set_aspect("equal")
    ax.legend(fontsize=7)
    save(fig, "orbit")

    fs = 1.0 / (cols.t[1] - cols.t[0])
    f, p = welch(cols.relative1[0] - cols.relative1[0].mean(), fs=fs, nperseg=min(n, 1 << 16))
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.semilogy(f, p)
    ax.set_xlim(0, min(fs / 2, 4 * cols.speed_rad_s / (2 * np.pi)))
    peak = f[1:][np.argmax(p[1:])]
    ax.axvline(peak, color="r", lw=0.8, label=f"whirl {peak:.2f} Hz")
    ax.axvline(cols.speed_rad_s / (2 * np.pi), color="k", ls=":", lw=0.8, label="1x")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("PSD of r_y")
    ax.legend(fontsize=8)
    save(fig, "spectrum")

    fig, ax = plt.subplots(figsize=(8, 3.2))
    fb = cols.force[:, :m].reshape(2, -1, bins)
    for i in range(2):
        ax.fill_between(tb, fb[i].min(1), fb[i].max(1), lw=0, alpha=0.5, label=f"actuator {i + 1}")
    ax.set_xlabel("simulated time (s)")
    ax.set_ylabel("control force (N)")
    ax.legend(fontsize=8)
    save(fig, "force")

    if len(cyc):
        fig, ax = plt.subplots(figsize=(6, 3.4))
        ax.hist(cyc * 1e6, bins=np.logspace(np.log10(max(cyc.min() * 1e6, 1)), np.log10(cyc.max() * 1e6 + 1), 80))
        ax.set_xscale("log")
        ax.set_xlabel("controller cycle wall time (us)")
        ax.set_ylabel("cycles")
        save(fig, "timing")
    return out
