"""Figures of a replayed MCAP log: envelope, orbit over the reference, spectrum, force, timing histogram.

The data come read (:func:`cosim.replay.figure_data`); this module reads no file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reports._pyplot import pyplot, save_png
from reports.case import case_label, titled
from reports.orbit import MEASURED_COLOUR, REFERENCE_COLOUR, bearings_figure, orbit_figure
from reports.run_plots import eccentricity_figure, force_figure, tail_label

PSD_DECADES = 7  # the spectrum shows this many decades below its peak


def plot_log(data, out_dir: str | Path, *, keep: list | None = None) -> list[str]:
    """Time history, orbit over the reference orbit, spectrum (whirl frequency), control force, timing histogram,
    every bearing's orbit.

    ``data``: a :class:`cosim.replay.LogFigureData`: the run's digest rebuilt from the log (envelope bins of the
    whole log, its last samples for orbits and spectrum), the cycle-time histogram, metadata, clearances,
    reference orbit and whirl frequency. Its size does not grow with the log's length.
    """
    from scipy.signal import welch

    plt = pyplot()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = Path(data.name)
    stem = path.stem
    pl = data.plant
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

    save(eccentricity_figure(plt, pl, c, period, titled(f"Bearing 1 eccentricity: {path.name}", case),
                             "measured (log /plant)", float(ref["eccentricity_max_bearing1"]) if has_ref else None),
         "time")
    ref_orbit = np.array([ref["orbit_y"], ref["orbit_z"]]) if has_ref else None
    save(orbit_figure(pl.tail_relative[0], ref_orbit, c, titled(f"Bearing 1 orbit: {path.name}", case),
                      measured_label=f"measured, {tail_label(pl)}"), "orbit")

    fs = data.sample_rate_hz
    ry = pl.relative[0, 0]
    n = len(ry)
    f, p = welch((ry - ry.mean()) * 1e6, fs=fs, nperseg=min(n, 1 << 14))
    spin_hz = data.speed_rad_s / (2 * np.pi)
    fig, ax = plt.subplots(figsize=(8, 3.8), layout="constrained")
    span = "" if pl.whole else f", last {n / fs:.1f} s"
    ax.semilogy(f, p, color=MEASURED_COLOUR, lw=0.9, label=f"measured r_y (Welch{span})")
    ax.set_xlim(0, min(fs / 2, 2.5 * spin_hz))
    in_view = p[f <= ax.get_xlim()[1]]
    top = float(in_view.max()) if in_view.size else 1.0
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

    save(force_figure(plt, pl, period, case, "commanded control force (N)"), "force")

    if data.cycle_median_s is not None:
        fig, ax = plt.subplots(figsize=(7, 3.6), layout="constrained")
        counts, edges = data.cycle_counts, data.cycle_edges
        used = np.flatnonzero(counts)
        lo, hi = int(used[0]), int(used[-1]) + 1
        group = 5  # 20 bins per decade
        lo -= lo % group
        k = -(-(hi - lo) // group)
        grouped = np.add.reduceat(np.r_[counts, np.zeros(group, counts.dtype)][lo:lo + k * group],
                                  np.arange(0, k * group, group))
        e = edges[lo: lo + k * group + 1: group] * 1e6
        ax.stairs(grouped[: len(e) - 1], e, fill=True, color="tab:blue")
        ax.axvline(data.cycle_median_s * 1e6, color="k", lw=0.9, label=f"median {data.cycle_median_s * 1e6:.0f} µs")
        ax.axvline(1e6 / fs, color="tab:red", ls="--", lw=0.9, label=f"real-time budget {1e6 / fs:.0f} µs")
        ax.set_xscale("log")
        ax.set_xlabel("controller cycle wall time (µs)")
        ax.set_ylabel("cycles (count)")
        fig.legend(loc="outside right upper", fontsize=8, frameon=False)
        ax.set_title(titled("Co-simulation cycle time", case), fontsize=10)
        save(fig, "timing")
    save(bearings_figure(pl.tail_relative, None, cs,
                         titled(f"Orbits at the {pl.n_bearings} bearings: {path.name}", case)), "bearings")
    return out
