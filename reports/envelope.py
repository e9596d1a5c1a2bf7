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


def draw_series(ax, env, k: int = 0, *, period_s: float | None = None, **kw):
    """Series ``k`` of an envelope record (``t``, ``lo``, ``hi``, ``whole``: cosim.log.digest.Envelope): the samples
    through :func:`fill_envelope` when it holds them, else its band."""
    if env.whole:
        return fill_envelope(ax, env.t, env.lo[k], period_s=period_s, **kw)
    return draw_band(ax, env.t, env.lo[k], env.hi[k], **kw)
