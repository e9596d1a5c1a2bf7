"""Bounded digests of a log of any length, in one streamed pass: what ``replay --plot`` draws.

The /plant and /timing channels are read a chunk at a time (:func:`cosim.log.reader.iter_table_batches`)
into a bounded number of points whatever the log's length:

- time histories (bearing 1's eccentricity, each actuator's force): min/max envelopes over at most
  ``MAX_WINDOWS`` windows of at least one whirl period (a short log keeps its samples, drawn as the trace);
- orbits and the spectrum: the last ``TAIL_SAMPLES`` samples (the orbits the last fifth of the log, at
  most ``ORBIT_SAMPLES``);
- the cycle-time histogram: counts in fixed logarithmic bins (100 per decade), its median from them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cosim.log.reader import iter_table_batches, log_statistics
from cosim.log.schemas import TIMING

MAX_WINDOWS = 2000
WHOLE_SAMPLES = 4000  # a series this short is kept sample by sample
TAIL_SAMPLES = 1 << 17  # 26 s at 5 kHz: the spectrum's samples (Welch, 16,384 per segment)
ORBIT_SAMPLES = 25_000  # 5 s at 5 kHz
HIST_EDGES = np.logspace(-7, 1, 801)  # cycle wall time, 0.1 us .. 10 s, 100 bins per decade


@dataclass(frozen=True)
class Envelope:
    """(window mid-time, min, max) of k series (``lo``, ``hi``: (k, windows)); ``whole``: the samples themselves."""

    t: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    whole: bool


class EnvelopeBuilder:
    """Min/max of k series over consecutive windows of ``window_s`` from ``t0``, fed batch by batch."""

    def __init__(self, t0: float, window_s: float, k: int, keep_whole: int = WHOLE_SAMPLES) -> None:
        self.t0, self.w, self.k, self.keep = t0, window_s, k, keep_whole
        self._idx: list[np.ndarray] = []
        self._tf: list[np.ndarray] = []
        self._tl: list[np.ndarray] = []
        self._lo: list[np.ndarray] = []
        self._hi: list[np.ndarray] = []
        self._samples: list[tuple[np.ndarray, np.ndarray]] | None = []
        self._n = 0

    def add(self, t: np.ndarray, y: np.ndarray) -> None:
        """``t`` (n,), ``y`` (k, n), in time order after every earlier batch."""
        if not len(t):
            return
        if self._samples is not None:
            self._n += len(t)
            self._samples.append((t.copy(), y.copy()))
            if self._n > self.keep:
                self._samples = None
        idx = np.floor((t - self.t0) / self.w).astype(np.int64)
        starts = np.flatnonzero(np.r_[True, idx[1:] != idx[:-1]])
        ends = np.r_[starts[1:], len(t)] - 1
        lo, hi = np.minimum.reduceat(y, starts, axis=1), np.maximum.reduceat(y, starts, axis=1)
        win, tf, tl = idx[starts], t[starts], t[ends]
        if self._idx and self._idx[-1][-1] == win[0]:  # the window open at the end of the last batch goes on
            self._lo[-1][:, -1] = np.minimum(self._lo[-1][:, -1], lo[:, 0])
            self._hi[-1][:, -1] = np.maximum(self._hi[-1][:, -1], hi[:, 0])
            self._tl[-1][-1] = tl[0]
            win, tf, tl, lo, hi = win[1:], tf[1:], tl[1:], lo[:, 1:], hi[:, 1:]
        if len(win):
            self._idx.append(win)
            self._tf.append(tf)
            self._tl.append(tl.copy())
            self._lo.append(lo)
            self._hi.append(hi)

    def result(self) -> Envelope:
        if self._samples is not None:
            t = np.concatenate([s[0] for s in self._samples]) if self._samples else np.zeros(0)
            y = np.concatenate([s[1] for s in self._samples], axis=1) if self._samples else np.zeros((self.k, 0))
            return Envelope(t, y, y, True)
        tf, tl = np.concatenate(self._tf), np.concatenate(self._tl)
        lo, hi = np.concatenate(self._lo, axis=1), np.concatenate(self._hi, axis=1)
        if len(tf) > 1 and tl[-1] - tf[-1] < 0.9 * self.w:  # a partial last window joins the one before
            lo[:, -2] = np.minimum(lo[:, -2], lo[:, -1])
            hi[:, -2] = np.maximum(hi[:, -2], hi[:, -1])
            tl[-2] = tl[-1]
            tf, tl, lo, hi = tf[:-1], tl[:-1], lo[:, :-1], hi[:, :-1]
        return Envelope(0.5 * (tf + tl), lo, hi, False)


class Tail:
    """The last ``n`` rows of a few columns, fed batch by batch (bounded: about ``n`` rows plus one batch)."""

    def __init__(self, n: int) -> None:
        self.n = n
        self._parts: list[dict[str, np.ndarray]] = []
        self._rows = 0

    def add(self, cols: dict[str, np.ndarray]) -> None:
        """Columns of equal length along their last axis."""
        k = next(iter(cols.values())).shape[-1]
        if not k:
            return
        self._parts.append({name: np.array(v[..., -self.n:]) for name, v in cols.items()})
        self._rows += min(k, self.n)
        while self._parts and self._rows - self._length(self._parts[0]) >= self.n:
            self._rows -= self._length(self._parts.pop(0))

    @staticmethod
    def _length(part: dict[str, np.ndarray]) -> int:
        return next(iter(part.values())).shape[-1]

    def result(self) -> dict[str, np.ndarray]:
        if not self._parts:
            return {}
        out = {name: np.concatenate([p[name] for p in self._parts], axis=-1) for name in self._parts[0]}
        return {name: v[..., -self.n:] for name, v in out.items()}


@dataclass(frozen=True)
class StreamedPlant:
    """What the figures need of /plant and /timing, of bounded size (see the module docstring)."""

    eccentricity1: Envelope  # bearing 1's |journal - foundation| / c_r (one series)
    force: Envelope  # each actuator's commanded force, N
    t_span: tuple[float, float]  # first and last sample time, s
    samples: int
    sample_rate_hz: float
    tail_t: np.ndarray  # the last samples' times, s
    tail_relative: np.ndarray  # (n_bearings, 2, n) journal-minus-foundation, m
    orbit_samples: int  # how many of the tail's last samples the orbits show
    speed_rad_s: float
    cycle_counts: np.ndarray  # per HIST_EDGES bin
    cycle_min_s: float | None
    cycle_max_s: float | None

    @property
    def cycle_edges(self) -> np.ndarray:
        """The histogram's bin edges, s."""
        return HIST_EDGES

    @property
    def cycle_median_s(self) -> float | None:
        """The median cycle time from the histogram (to its 2.3 % bins), None without /timing."""
        total = int(self.cycle_counts.sum())
        if not total:
            return None
        k = int(np.searchsorted(np.cumsum(self.cycle_counts), (total + 1) / 2))
        return float(np.sqrt(HIST_EDGES[k] * HIST_EDGES[k + 1]))


def stream_plant(path, plant_type, clearance: float, period_s: float | None) -> StreamedPlant:
    """One pass over ``path``'s /plant and /timing (``plant_type``: its /plant message type)."""
    _complete, counts, t0_ns, t1_ns = log_statistics(path)
    n = counts.get("/plant", 0)
    t0, t1 = (t0_ns or 0) / 1e9, (t1_ns or 0) / 1e9
    window = max(period_s or 0.0, (t1 - t0) / MAX_WINDOWS, 1e-9)
    ecc = force = None
    tail = Tail(min(n, TAIL_SAMPLES) if n else TAIL_SAMPLES)
    hist = np.zeros(len(HIST_EDGES) - 1, np.int64)
    cmin = cmax = None
    speed = None
    rate = None
    first = last = None
    seen = 0
    for batch in iter_table_batches(path, {"/plant": plant_type, "/timing": TIMING}):
        p = batch.get("/plant")
        if p is not None and len(p):
            t = p["t"]
            k = len(t)
            rel = (p["journal_displacement"] - p["foundation_displacement"]).reshape(k, -1, 2).transpose(1, 2, 0)
            f = p["command_force"].reshape(k, -1).T
            if ecc is None:
                ecc = EnvelopeBuilder(float(t[0]), window, 1)
                force = EnvelopeBuilder(float(t[0]), window, f.shape[0])
                speed, first = float(p["speed_rad_s"][0]), float(t[0])
            if rate is None and seen + k > 1:
                tt = np.r_[last, t] if last is not None else t
                rate = 1.0 / float(tt[1] - tt[0])
            ecc.add(t, (np.hypot(rel[0, 0], rel[0, 1]) / clearance)[None, :])
            force.add(t, f)
            tail.add({"t": t, "relative": rel})
            last = float(t[-1])
            seen += k
        c = batch.get("/timing")
        if c is not None and len(c):
            w = c["cycle_wall_s"]
            hist += np.histogram(np.clip(w, HIST_EDGES[0], HIST_EDGES[-1]), HIST_EDGES)[0]
            cmin = float(w.min()) if cmin is None else min(cmin, float(w.min()))
            cmax = float(w.max()) if cmax is None else max(cmax, float(w.max()))
    if ecc is None:
        raise ValueError(f"{path}: no /plant messages")
    tl = tail.result()
    return StreamedPlant(ecc.result(), force.result(), (first, last), seen, rate or 0.0, tl["t"], tl["relative"],
                         min(len(tl["t"]), max(seen // 5, 1), ORBIT_SAMPLES), speed, hist, cmin, cmax)
