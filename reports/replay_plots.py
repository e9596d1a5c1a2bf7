"""Figures of a replayed MCAP log: envelope, orbit over the reference, spectrum, force, timing histogram.

The data come read (:func:`cosim.replay.figure_data`); this module reads no file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reports._pyplot import pyplot, save_png
from reports.case import case_label, titled
from reports.envelope import fill_envelope
from reports.orbit import MEASURED_COLOUR, REFERENCE_COLOUR, bearings_figure, orbit_figure
from reports.run_plots import force_figure

PSD_DECADES = 7  # the spectrum shows this many decades below its peak


def plot_log(data, out_dir: str | Path, *, keep: list | None = None) -> list[str]:
    """Time history, orbit over the reference orbit, spectrum (whirl frequency), control force, timing histogram.

    ``data``: a :class:`cosim.replay.LogFigureData` (the log's /plant columns, cycle times, metadata,
    clearances, reference orbit and whirl frequency).
    """
    from scipy.signal import welch

    plt = pyplot()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = Path(data.name)
    stem = path.stem
    cols, cyc = data.columns, data.cycle_wall_s
    cs = data.clearances
    c = float(cs[0])
    ref = data.reference
    has_ref = ref is not None and len(ref["orbit_y"]) > 0
    f_whirl, f_source = data.whirl_frequency_hz, data.whirl_frequency_source
    period = 1.0 / f_whirl if f_whirl else None
    case = case_label(**data.case)
    out = []

    def save(fig, name):
        out.append(save_png(fig, out_dir / f"{stem}-{name}.png", keep=keep))

    n = len(cols.t)
    fig, ax = plt.subplots(figsize=(8, 3.8), layout="constrained")
    fill_envelope(ax, cols.t, np.hypot(*cols.relative1) / c, period_s=period, color=MEASURED_COLOUR,
                  label="measured (log /plant)")
    if has_ref:
        e_ref = float(ref["eccentricity_max_bearing1"])
        ax.axhline(e_ref, color=REFERENCE_COLOUR, lw=1, ls="--", label=f"CMR reference ε_max = {e_ref:.3f}")
    ax.set_xlabel("simulated time (s)")
    ax.set_ylabel("eccentricity ratio ε, bearing 1 (-)")
    ax.set_xlim(cols.t[0], cols.t[-1])
    fig.legend(loc="outside lower center", ncols=2, fontsize=8, frameon=False)
    ax.set_title(titled(f"Bearing 1 eccentricity: {path.name}", case), fontsize=10)
    save(fig, "time")

    k0 = max(0, n - n // 5)
    ref_orbit = np.array([ref["orbit_y"], ref["orbit_z"]]) if has_ref else None
    save(orbit_figure(cols.relative1[:, k0:], ref_orbit, c, titled(f"Bearing 1 orbit: {path.name}", case)), "orbit")

    fs = 1.0 / (cols.t[1] - cols.t[0])
    f, p = welch((cols.relative1[0] - cols.relative1[0].mean()) * 1e6, fs=fs, nperseg=min(n, 1 << 14))
    spin_hz = cols.speed_rad_s / (2 * np.pi)
    fig, ax = plt.subplots(figsize=(8, 3.8), layout="constrained")
    ax.semilogy(f, p, color=MEASURED_COLOUR, lw=0.9, label="measured r_y (Welch)")
    ax.set_xlim(0, min(fs / 2, 2.5 * spin_hz))
    shown = p[f <= ax.get_xlim()[1]]
    top = float(shown.max()) if shown.size else 1.0
    ax.set_ylim(top * 10.0 ** -PSD_DECADES, top * 3)
    if f_whirl:
        ax.axvline(f_whirl, color=REFERENCE_COLOUR, lw=0.9, label=f"whirl {f_whirl:.3f} Hz ({f_source})")
    ax.axvline(spin_hz, color="k", ls=":", lw=0.9, label=f"1x = {spin_hz:.2f} Hz")
    ax.axvline(0.5 * spin_hz, color="0.4", ls="--", lw=0.8, label=f"0.5x = {0.5 * spin_hz:.2f} Hz")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("PSD of r_y (µm²/Hz)")
    fig.legend(loc="outside right upper", fontsize=8, frameon=False)
    ax.set_title(titled("Spectrum of bearing 1's horizontal motion", case), fontsize=10)
    save(fig, "spectrum")

    save(force_figure(plt, cols.t, cols.force, period, case, "commanded control force (N)"), "force")

    if len(cyc):
        us = cyc * 1e6
        fig, ax = plt.subplots(figsize=(7, 3.6), layout="constrained")
        ax.hist(us, bins=np.logspace(np.log10(max(us.min(), 1)), np.log10(us.max() + 1), 80), color="tab:blue")
        ax.axvline(np.median(us), color="k", lw=0.9, label=f"median {np.median(us):.0f} µs")
        ax.axvline(1e6 / fs, color="tab:red", ls="--", lw=0.9, label=f"real-time budget {1e6 / fs:.0f} µs")
        ax.set_xscale("log")
        ax.set_xlabel("controller cycle wall time (µs)")
        ax.set_ylabel("cycles (count)")
        fig.legend(loc="outside right upper", fontsize=8, frameon=False)
        ax.set_title(titled("Co-simulation cycle time", case), fontsize=10)
        save(fig, "timing")
    save(bearings_figure(cols.relative[:, :, k0:], None, cs,
                         titled(f"Orbits at the {cols.n_bearings} bearings: {path.name}", case)), "bearings")
    return out
