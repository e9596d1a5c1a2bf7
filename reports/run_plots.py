"""PNG plots of a co-simulation run: time history, orbit over the CMR reference, control force."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reports._pyplot import pyplot, save_png
from reports.case import titled
from reports.envelope import draw_series, fill_envelope
from reports.orbit import MEASURED_COLOUR, REFERENCE_COLOUR, bearings_figure, orbit_figure


def plot_run(rec, ref, clearance: float, stem: Path, *, case: str = "", keep: list | None = None,
             clearances=None) -> list[str]:
    """``<stem>-time.png``, ``<stem>-orbit.png``, ``<stem>-force.png``, ``<stem>-bearings.png`` (every
    bearing's orbit); ``case`` (see reports.case) goes in titles; ``clearances``: each bearing's c_r
    (default: ``clearance`` for all)."""
    plt = pyplot()
    c = clearance
    cycle = ref.cycle if ref is not None else None
    out = []

    def save(fig, suffix: str) -> None:
        out.append(save_png(fig, Path(f"{stem}-{suffix}.png"), keep=keep))

    period = 1.0 / cycle.frequency_hz if cycle is not None else None
    fig, ax = plt.subplots(figsize=(8, 3.8), layout="constrained")
    eps = np.hypot(*rec.relative1) / c
    fill_envelope(ax, rec.t, eps, period_s=period, color=MEASURED_COLOUR, label="measured (FMU)")
    if cycle is not None:
        ax.axhline(cycle.eccentricity_max(0), color=REFERENCE_COLOUR, lw=1, ls="--",
                   label=f"CMR reference ε_max = {cycle.eccentricity_max(0):.3f}")
    ax.set_xlabel("simulated time (s)")
    ax.set_ylabel("eccentricity ratio ε, bearing 1 (-)")
    ax.set_xlim(rec.t[0], rec.t[-1])
    fig.legend(loc="outside lower center", ncols=2, fontsize=8, frameon=False)
    ax.set_title(titled("Bearing 1 eccentricity", case), fontsize=10)
    save(fig, "time")

    k0 = max(0, rec.n - int(0.2 * rec.n))
    kind = "" if cycle is None else (" (stable)" if cycle.stable else " (unstable)")
    fig = orbit_figure(rec.relative1[:, k0:], None if cycle is None else cycle.relative[0], c,
                       titled("Bearing 1 orbit (journal minus foundation)", case),
                       reference_label="CMR reference" + kind)
    save(fig, "orbit")

    save(force_figure(plt, rec.t, rec.force, period, case, "control force (N)"), "force")

    cs = [clearance] * rec.n_bearings if clearances is None else clearances
    refs = None if cycle is None else cycle.relative
    fig = bearings_figure(rec.relative[:, :, k0:], refs, cs, titled(f"Orbits at the {rec.n_bearings} bearings", case),
                          reference_label="CMR reference" + kind)
    save(fig, "bearings")
    return out


def force_figure(plt, t: np.ndarray, force: np.ndarray, period_s: float | None, case: str, ylabel: str,
                 envelope=None):
    """Each actuator's force over time as envelopes (run and replay draw the same figure).

    ``envelope``: the forces as a computed envelope (cosim.log.digest.Envelope) instead of ``t``, ``force``.
    """
    fig, ax = plt.subplots(figsize=(8, 3.4), layout="constrained")
    for k in range(len(force) if envelope is None else envelope.lo.shape[0]):  # actuator k on bus slot k
        style = {"alpha": 0.6} if k == 0 else {"fill": False}
        if envelope is None:
            fill_envelope(ax, t, force[k], period_s=period_s, color=f"C{k}", label=f"actuator {k + 1}", **style)
        else:
            draw_series(ax, envelope, k, period_s=period_s, color=f"C{k}", label=f"actuator {k + 1}", **style)
    if envelope is not None:
        t, force = envelope.t, np.concatenate([envelope.lo, envelope.hi], axis=1)
    if not np.any(force):
        ax.text(0.5, 0.62, "no control force in this run (γ = 0 or the actuator off)", transform=ax.transAxes,
                ha="center", va="bottom", fontsize=9)
    ax.set_xlabel("simulated time (s)")
    ax.set_ylabel(ylabel)
    ax.set_xlim(t[0], t[-1])
    fig.legend(loc="outside lower center", ncols=2, fontsize=8, frameon=False)
    ax.set_title(titled("Actuator force", case), fontsize=10)
    return fig
