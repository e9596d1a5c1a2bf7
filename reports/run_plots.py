"""PNG plots of a co-simulation run: time history, orbit over the CMR reference, control force."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reports._pyplot import pyplot, save_png
from reports.case import titled
from reports.envelope import fill_bins, fill_envelope
from reports.orbit import MEASURED_COLOUR, REFERENCE_COLOUR, bearings_figure, orbit_figure


def eccentricity_figure(plt, data, clearance: float, period_s: float | None, title: str, label: str,
                        reference_eps: float | None = None):
    """Bearing 1's eccentricity ratio over time: the trace of a short record, the envelope bins of a long one
    (``data``: cosim.run.digest.FigureData)."""
    fig, ax = plt.subplots(figsize=(8, 3.8), layout="constrained")
    if data.whole:
        fill_envelope(ax, data.t, np.hypot(*data.relative[0]) / clearance, period_s=period_s, color=MEASURED_COLOUR,
                      label=label)
        span = (data.t[0], data.t[-1])
    else:
        fill_bins(ax, data.bin_t0, data.bin_t1, data.bin_lo[:, 0], data.bin_hi[:, 0], period_s=period_s,
                  color=MEASURED_COLOUR, label=label)
        span = (data.bin_t0[0], data.bin_t1[-1])
    if reference_eps is not None:
        ax.axhline(reference_eps, color=REFERENCE_COLOUR, lw=1, ls="--",
                   label=f"CMR reference ε_max = {reference_eps:.3f}")
    ax.set_xlabel("simulated time (s)")
    ax.set_ylabel("eccentricity ratio ε, bearing 1 (-)")
    ax.set_xlim(*span)
    fig.legend(loc="outside lower center", ncols=2, fontsize=8, frameon=False)
    ax.set_title(title, fontsize=10)
    return fig


def tail_label(data) -> str:
    """What the orbit figures show of the record: its last fifth, or (a long one) its last seconds."""
    return "last 20 %" if data.whole else f"last {data.tail_t[-1] - data.tail_t[0]:.3g} s"


def force_figure(plt, data, period_s: float | None, case: str, ylabel: str):
    """Each actuator's force over time, as envelopes (run and replay draw the same figure; ``data``:
    cosim.run.digest.FigureData, columns 1.. of its envelope bins)."""
    fig, ax = plt.subplots(figsize=(8, 3.4), layout="constrained")
    slots = data.force.shape[0]
    for k in range(slots):  # actuator k on bus slot k
        style = {"alpha": 0.6} if k == 0 else {"fill": False}
        if data.whole:
            fill_envelope(ax, data.t, data.force[k], period_s=period_s, color=f"C{k}", label=f"actuator {k + 1}",
                          **style)
        else:
            fill_bins(ax, data.bin_t0, data.bin_t1, data.bin_lo[:, 1 + k], data.bin_hi[:, 1 + k], period_s=period_s,
                      color=f"C{k}", label=f"actuator {k + 1}", **style)
    if not (np.any(data.force) or np.any(data.bin_lo[:, 1:]) or np.any(data.bin_hi[:, 1:])):
        ax.text(0.5, 0.62, "no control force in this run (γ = 0 or the actuator off)", transform=ax.transAxes,
                ha="center", va="bottom", fontsize=9)
    ax.set_xlabel("simulated time (s)")
    ax.set_ylabel(ylabel)
    ax.set_xlim(*((data.t[0], data.t[-1]) if data.whole else (data.bin_t0[0], data.bin_t1[-1])))
    fig.legend(loc="outside lower center", ncols=2, fontsize=8, frameon=False)
    ax.set_title(titled("Actuator force", case), fontsize=10)
    return fig


def plot_run(data, ref, clearance: float, stem: Path, *, case: str = "", keep: list | None = None,
             clearances=None) -> list[str]:
    """``<stem>-time.png``, ``<stem>-orbit.png``, ``<stem>-force.png``, ``<stem>-bearings.png`` (every
    bearing's orbit) of a run's figure data (cosim.run.digest.FigureData: the whole record of a short run, the
    envelope bins and the last samples of a long one); ``case`` (see reports.case) goes in titles;
    ``clearances``: each bearing's c_r (default: ``clearance`` for all)."""
    plt = pyplot()
    cycle = ref.cycle if ref is not None else None
    out = []

    def save(fig, suffix: str) -> None:
        out.append(save_png(fig, Path(f"{stem}-{suffix}.png"), keep=keep))

    period = 1.0 / cycle.frequency_hz if cycle is not None else None
    save(eccentricity_figure(plt, data, clearance, period, titled("Bearing 1 eccentricity", case), "measured (FMU)",
                             None if cycle is None else cycle.eccentricity_max(0)), "time")
    kind = "" if cycle is None else (" (stable)" if cycle.stable else " (unstable)")
    save(orbit_figure(data.tail_relative[0], None if cycle is None else cycle.relative[0], clearance,
                      titled("Bearing 1 orbit (journal minus foundation)", case),
                      reference_label="CMR reference" + kind, measured_label=f"measured, {tail_label(data)}"),
         "orbit")
    save(force_figure(plt, data, period, case, "control force (N)"), "force")
    cs = [clearance] * data.n_bearings if clearances is None else clearances
    refs = None if cycle is None else cycle.relative
    save(bearings_figure(data.tail_relative, refs, cs, titled(f"Orbits at the {data.n_bearings} bearings", case),
                         reference_label="CMR reference" + kind), "bearings")
    return out
