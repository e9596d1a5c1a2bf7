"""Min/max envelopes: a dense oscillating trace drawn as the band it fills, honest at any length."""

from __future__ import annotations

import numpy as np

MAX_PERIODS_AS_LINE = 60  # fewer periods than this on the axis: draw the trace itself


def envelope(t: np.ndarray, y: np.ndarray, window_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(window mid-time, min, max) of y over consecutive time windows of ``window_s`` (empty ones skipped).

    Every sample lies inside the band of its window, so no peak is lost, unlike decimation; windows are in time,
    so variable-step output (an implicit integrator's) is fine.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    edges = t[0] + window_s * np.arange(int(np.floor((t[-1] - t[0]) / window_s)) + 1)
    starts = np.unique(np.searchsorted(t, edges, side="left"))
    starts = starts[starts < len(t)]
    if len(starts) > 1 and t[-1] - t[starts[-1]] < 0.9 * window_s:
        starts = starts[:-1]  # a partial last window joins the one before: its min/max would dip at the end
    lo = np.minimum.reduceat(y, starts)
    hi = np.maximum.reduceat(y, starts)
    ends = np.append(starts[1:], len(t)) - 1
    return 0.5 * (t[starts] + t[ends]), lo, hi


def fill_envelope(ax, t, y, *, period_s: float | None = None, max_windows: int = 1500, fill: bool = True,
                  line_below_periods: int = MAX_PERIODS_AS_LINE, **kw):
    """Draw y(t) on ``ax``: the trace itself when it is short, else its min/max band.

    With ``period_s`` (the oscillation's period) and more than ``line_below_periods`` periods, each window is
    one period, so the band's edges are the oscillation's envelope; otherwise windows are sized to give at most
    ``max_windows``. ``fill=False`` draws only the band's two edges (to show one band over another). ``kw`` go to
    matplotlib (``color``, ``label``, ``alpha``...). Returns the artist carrying the label.
    """
    t = np.asarray(t, dtype=float)
    span = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    many_periods = period_s is not None and period_s > 0 and span / period_s > line_below_periods
    if not many_periods and len(t) <= 2 * max_windows:
        kw.pop("alpha", None)
        return ax.plot(t, y, lw=0.7, ls="-" if fill else "--", **kw)[0]
    tm, lo, hi = envelope(t, y, period_s if many_periods else span / max_windows)
    return draw_band(ax, tm, lo, hi, fill=fill, **kw)


def draw_band(ax, tm, lo, hi, *, fill: bool = True, **kw):
    """Draw a min/max band already computed (window mid-times ``tm``); ``fill`` and ``kw`` as in fill_envelope."""
    if fill:
        kw.setdefault("lw", 0.4)
        return ax.fill_between(tm, lo, hi, **kw)
    label = kw.pop("label", None)
    kw.pop("alpha", None)
    (line,) = ax.plot(tm, hi, lw=0.9, ls="--", label=label, **kw)
    ax.plot(tm, lo, lw=0.9, ls="--", **kw)
    return line


def merge_bins(t0: np.ndarray, t1: np.ndarray, lo: np.ndarray, hi: np.ndarray, window_s: float):
    """Envelope bins (start, end, min, max) merged into consecutive windows of at least ``window_s``: (window
    mid-time, min, max). Exact: the min of mins and the max of maxes."""
    if len(t0) == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    group = np.floor((t0 - t0[0]) / window_s).astype(int) if window_s > 0 else np.arange(len(t0))
    starts = np.flatnonzero(np.r_[True, group[1:] != group[:-1]])
    if len(starts) > 1 and t1[-1] - t0[starts[-1]] < 0.9 * window_s:
        starts = starts[:-1]  # a partial last window joins the one before: its min/max would dip at the end
    ends = np.append(starts[1:], len(t0)) - 1
    return 0.5 * (t0[starts] + t1[ends]), np.minimum.reduceat(lo, starts), np.maximum.reduceat(hi, starts)


def fill_bins(ax, t0, t1, lo, hi, *, period_s: float | None = None, max_windows: int = 1500, fill: bool = True,
              **kw):
    """Draw a long run's envelope bins on ``ax`` as :func:`fill_envelope` draws a long trace: one window per
    period when the period is known and there are many, else at most ``max_windows`` windows."""
    span = float(t1[-1] - t0[0]) if len(t0) else 0.0
    many_periods = period_s is not None and period_s > 0 and span / period_s > MAX_PERIODS_AS_LINE
    tm, low, high = merge_bins(np.asarray(t0), np.asarray(t1), np.asarray(lo), np.asarray(hi),
                               period_s if many_periods else span / max_windows)
    if fill:
        kw.setdefault("lw", 0.4)
        return ax.fill_between(tm, low, high, **kw)
    label = kw.pop("label", None)
    kw.pop("alpha", None)
    (line,) = ax.plot(tm, high, lw=0.9, ls="--", label=label, **kw)
    ax.plot(tm, low, lw=0.9, ls="--", **kw)
    return line

