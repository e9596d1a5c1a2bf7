"""Sweep plots: amplitude vs gamma, peak force vs amplitude reached, growth rate vs sampling delay.

Lines join only points that differ in the plotted axis: the points are grouped by every other swept axis.
Outcomes have their own markers (whirl, whip, decay, contact), so a line never hides what a point did.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reports._pyplot import pyplot, save_png
from reports.case import case_label, titled

# the run-level axes a sweep can vary (cosim.sweep.RUN_AXES); scenario axes are the keys with a dot
RUN_AXIS_KEYS = ("gamma", "force_limit", "sample_rate", "delay_samples", "speed_offset_rpm")
AXIS_LABELS = {"gamma": "γ", "force_limit": "F_max", "sample_rate": "f_s", "delay_samples": "delay",
               "speed_offset_rpm": "dΩ"}
AXIS_UNITS = {"gamma": " N/m³", "force_limit": " N", "sample_rate": " Hz", "delay_samples": " samples",
              "speed_offset_rpm": " rpm"}
OUTCOME_MARKERS = {"whirl": ("o", "limit cycle (whirl)"), "decay": ("v", "decay"),
                   "whip": ("^", "growing (whip)"), "contact": ("X", "wall contact")}
COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:gray",
           "tab:olive", "tab:cyan")


def axis_keys(rows: list[dict]) -> list[str]:
    """The swept axes present in the rows: run axes, then scenario parameters ('section.key')."""
    keys = [k for k in RUN_AXIS_KEYS if any(k in r for r in rows)]
    return keys + sorted({k for r in rows for k in r if "." in k})


def _value(r: dict, k: str):
    v = r.get(k)
    return v if v is not None else float("nan")


def _describe(k: str, v) -> str:
    if "." in k:
        return f"{k} = {v:g}" if isinstance(v, float | int) else f"{k} = {v}"
    return f"{AXIS_LABELS.get(k, k)} = {v:g}{AXIS_UNITS.get(k, '')}"


def groups(rows: list[dict], along: str, keys: list[str]) -> list[tuple[str, list[dict]]]:
    """Rows grouped by every axis but ``along`` (only axes that vary get into the label), sorted along it."""
    others = [k for k in keys if k != along and len({repr(r.get(k)) for r in rows}) > 1]
    out: dict[tuple, list[dict]] = {}
    for r in rows:
        out.setdefault(tuple(repr(r.get(k)) for k in others), []).append(r)

    def order(item):  # numbers in numeric order (|gamma| ascending), anything else after, by text
        rs = item[1]
        return tuple((0, abs(v), "") if isinstance(v, int | float) else (1, 0, repr(v)) for v in
                     (rs[0].get(k) for k in others))

    result = []
    for _, rs in sorted(out.items(), key=order):
        rs = sorted(rs, key=lambda r: _value(r, along))
        label = ", ".join(_describe(k, rs[0].get(k)) for k in others) or "all points"
        result.append((label, rs))
    return result


def _mark_outcomes(ax, xs, ys, outcomes, colour, group: int = 0) -> None:
    """Markers by outcome; later groups get smaller markers, so coinciding points of two groups both show."""
    ms = max(3.5, 8.0 - 1.5 * group)
    for key, (marker, _) in OUTCOME_MARKERS.items():
        sel = [i for i, o in enumerate(outcomes) if o == key]
        if sel:
            ax.plot(np.asarray(xs)[sel], np.asarray(ys)[sel], marker, color=colour, ms=ms, ls="", mec="k", mew=0.4,
                    zorder=3 + group)
    other = [i for i, o in enumerate(outcomes) if o not in OUTCOME_MARKERS]
    if other:
        ax.plot(np.asarray(xs)[other], np.asarray(ys)[other], "s", color=colour, ms=5, ls="", mfc="none", zorder=3)


def _outcome_handles(plt, outcomes) -> list:
    present = set(outcomes)
    hs = [plt.Line2D([], [], marker=m, color="0.6", mec="k", mew=0.4, ls="", label=lab)
          for k, (m, lab) in OUTCOME_MARKERS.items() if k in present]
    if present - set(OUTCOME_MARKERS):
        hs.append(plt.Line2D([], [], marker="s", color="0.6", mfc="none", ls="", label="other outcome"))
    return hs


def _log_axis(ax, which: str, values) -> None:
    """Log scale with a label at every decade and at the swept values (readable even over one decade)."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator

    v = np.unique(np.asarray([x for x in values if x > 0 and np.isfinite(x)], dtype=float))
    axis = ax.xaxis if which == "x" else ax.yaxis
    (ax.set_xscale if which == "x" else ax.set_yscale)("log")
    if 0 < len(v) <= 8:
        axis.set_major_locator(FixedLocator(v))
        axis.set_minor_locator(NullLocator())
    axis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:.3g}"))


def _finish(fig, ax, plt, outcomes, title: str) -> None:
    h, lab = ax.get_legend_handles_labels()
    hs = h + _outcome_handles(plt, outcomes)
    fig.legend(handles=hs, labels=lab + [x.get_label() for x in hs[len(h):]], loc="outside right upper",
               fontsize=7, frameon=False)
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="major", lw=0.3, alpha=0.6)


def fixed_case(rows: list[dict], keys: list[str], scenario=None) -> str:
    """The part of the case every point shares: L_b (from ``scenario`` unless swept) and the one-valued axes."""
    parts = []
    if scenario is not None and "bearing.length" not in keys:
        parts.append(case_label(bearing_length_m=scenario.bearing.length))
    parts += [_describe(k, rows[0].get(k)) for k in keys if len({repr(r.get(k)) for r in rows}) == 1]
    return ", ".join(parts)


def plot_sweep(rows: list[dict], target: float, out: Path, *, scenario=None, keep: list | None = None) -> list[str]:
    """``amplitude_vs_gamma.png``, ``force_vs_target.png``, and ``margin_vs_delay.png`` when delay is swept.

    ``scenario`` (the sweep's base Scenario) names L_b in the titles.
    """
    plt = pyplot()
    out = Path(out)
    ok = [r for r in rows if r.get("outcome") != "error" and r.get("amplitude_rms_bearing1") is not None]
    paths: list[str] = []
    if not ok:
        return paths
    keys = axis_keys(ok)
    n_err = len(rows) - len(ok)
    note = f" ({n_err} failed point{'s' if n_err != 1 else ''} not shown)" if n_err else ""
    case = fixed_case(ok, keys, scenario)

    fig, ax = plt.subplots(figsize=(8.5, 4.6), layout="constrained")
    for i, (label, rs) in enumerate(groups(ok, "gamma", keys)):
        col = COLOURS[i % len(COLOURS)]
        xs = [abs(_value(r, "gamma")) for r in rs]
        ys = [r["amplitude_rms_bearing1"] for r in rs]
        ax.plot(xs, ys, "-", color=col, lw=1, label=label)
        _mark_outcomes(ax, xs, ys, [r["outcome"] for r in rs], col, i)
    ax.axhline(target, color="k", ls="--", lw=0.8, label=f"target RMS {target:g} c_r")
    _log_axis(ax, "x", [abs(_value(r, "gamma")) for r in ok])
    amps = [r["amplitude_rms_bearing1"] for r in ok] + [target]
    if max(amps) / max(min(amps), 1e-12) > 20:
        _log_axis(ax, "y", [])
    ax.set_xlabel("|γ| (N/m³), γ < 0")
    ax.set_ylabel("measured RMS / c_r, bearing 1 (-)")
    _finish(fig, ax, plt, [r["outcome"] for r in ok],
            titled(f"Sweep: steady amplitude against the actuator's γ{note}", case))
    paths.append(save_png(fig, out / "amplitude_vs_gamma.png", keep=keep))

    held = [r for r in ok if r.get("outcome") in ("whirl", "decay")]
    if held:
        fig, ax = plt.subplots(figsize=(8.5, 4.6), layout="constrained")
        for i, (label, rs) in enumerate(groups(held, "gamma", keys)):
            col = COLOURS[i % len(COLOURS)]
            xs = [r["amplitude_rms_bearing1"] for r in rs]
            ys = [r["control_force_peak_n"] for r in rs]
            ax.plot(xs, ys, "-", color=col, lw=0.8, alpha=0.7, label=label)
            _mark_outcomes(ax, xs, ys, [r["outcome"] for r in rs], col, i)
        for a, f, g in sorted({(r["amplitude_rms_bearing1"], r["control_force_peak_n"], r.get("gamma")) for r in held
                               if r.get("gamma") is not None}):
            ax.annotate(f"γ = {g:.2g}", (a, f), xytext=(6, 4), textcoords="offset points", fontsize=7)
        front = _front(held)
        ax.step([a for a, _ in front], [f for _, f in front], where="post", color="k", lw=1.4,
                label="smallest peak force reaching that RMS")
        ax.axvline(target, color="k", ls="--", lw=0.8, label=f"target RMS {target:g} c_r")
        forces = [r["control_force_peak_n"] for r in held]
        if min(forces) > 0 and max(forces) / min(forces) > 20:
            _log_axis(ax, "y", [])
        ax.set_xlabel("measured RMS / c_r, bearing 1 (-): the target to meet")
        ax.set_ylabel("peak actuator force (N)")
        _finish(fig, ax, plt, [r["outcome"] for r in held],
                titled("Sweep: peak actuator force against the amplitude held (whirl, decay)", case))
        paths.append(save_png(fig, out / "force_vs_target.png", keep=keep))

    if len({r.get("delay_samples", 0) for r in ok}) > 1:
        fig, ax = plt.subplots(figsize=(8.5, 4.6), layout="constrained")
        for i, (label, rs) in enumerate(groups(ok, "delay_samples", keys)):
            col = COLOURS[i % len(COLOURS)]
            xs = [r.get("delay_samples", 0) for r in rs]
            ys = [r["growth_rate_per_s"] for r in rs]
            ax.plot(xs, ys, "-", color=col, lw=1, label=label)
            _mark_outcomes(ax, xs, ys, [r["outcome"] for r in rs], col, i)
        ax.axhline(0, color="k", lw=0.6)
        from matplotlib.ticker import FixedLocator

        ax.xaxis.set_major_locator(FixedLocator(sorted({r.get("delay_samples", 0) for r in ok})))
        ax.set_xlabel("controller sampling delay (samples)")
        ax.set_ylabel("measured growth rate (1/s); > 0: margin lost")
        _finish(fig, ax, plt, [r["outcome"] for r in ok],
                titled(f"Sweep: growth rate against the sampling delay{note}", case))
        paths.append(save_png(fig, out / "margin_vs_delay.png", keep=keep))
    return paths


def _front(rows: list[dict]) -> list[tuple[float, float]]:
    """(RMS, smallest peak force among points with at most that RMS), at each point's RMS in increasing order."""
    pts = sorted((r["amplitude_rms_bearing1"], r["control_force_peak_n"]) for r in rows)
    out, best = [], np.inf
    for a, f in pts:
        best = min(best, f)
        out.append((a, best))
    return out
