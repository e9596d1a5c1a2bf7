"""What a run keeps in memory: streaming statistics and bounded windows, never an array sized by its duration.

The loop hands every sample to :class:`RunDigest`, which buffers a block of them and folds each full block
into

- per bearing, the period marks of the whole record (:func:`plant.transient.period_marks`: the upward zero
  crossings and the running integral of |r - r_e|^2 there; two numbers per whirl period), continued block by
  block with the arithmetic of one pass, to the last bit;
- the last :data:`WINDOW_SAMPLES` samples at full resolution (a ring): the last whole periods' amplitude and
  frequency, the orbit figures;
- running maxima and sums (eccentricity per bearing, control force peak and RMS, saturation, failsafe);
- a min/max envelope of bounded length (neighbouring bins merge when it would outgrow
  :data:`ENVELOPE_BINS`) for the time-history figures;
- fixed logarithmic histograms of the cycle's wall times (median and p99 to within a bin, 1 %; the maximum
  exact).

So a summary of an hour-long run costs what a summary of a minute does, and equals the one of the whole
record (the growth rate, amplitude and frequency to the last bit; the force RMS to rounding).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from plant.transient import CycleMeasurement, cycle_from_marks, period_marks

BLOCK = 4096  # samples folded at once
WINDOW_SAMPLES = 1 << 17  # the last samples kept at full resolution (26 s at 5 kHz)
ENVELOPE_BINS = 4096  # at most this many envelope bins (they merge pairwise when there would be more)
HIST_EDGES_S = np.logspace(-7, 1, 801)  # wall-time histogram bins: 0.1 us .. 10 s, 2.3 % wide


@dataclass(frozen=True)
class FigureData:
    """A run's figures' data (reports.run_plots): plain arrays, whatever the run's duration.

    ``t``, ``relative``, ``force``: the last samples (all of them when ``whole``); ``tail_t``, ``tail_relative``:
    the part of them the orbit figures show; ``bin_t0``/``bin_t1``/``bin_lo``/``bin_hi``: the envelope bins of
    bearing 1's eccentricity ratio (column 0) and each slot's force (columns 1..).
    """

    n: int
    whole: bool
    t: np.ndarray
    relative: np.ndarray
    force: np.ndarray
    tail_t: np.ndarray
    tail_relative: np.ndarray
    bin_t0: np.ndarray
    bin_t1: np.ndarray
    bin_lo: np.ndarray
    bin_hi: np.ndarray
    clearances: np.ndarray

    @property
    def n_bearings(self) -> int:
        return self.relative.shape[0]


@dataclass
class _Marks:
    """Period marks of one bearing, continued block by block."""

    tc: list[np.ndarray] = field(default_factory=list)
    at: list[np.ndarray] = field(default_factory=list)
    t_prev: float | None = None
    r_prev: np.ndarray | None = None
    cum: float = 0.0

    def feed(self, t: np.ndarray, r: np.ndarray, r_e: np.ndarray) -> None:
        tc, at, self.cum = period_marks(t, r, r_e, t_prev=self.t_prev, r_prev=self.r_prev, cum_prev=self.cum)
        if len(tc):
            self.tc.append(tc)
            self.at.append(at)
        self.t_prev, self.r_prev = float(t[-1]), r[:, -1].copy()

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        if not self.tc:
            return np.zeros(0), np.zeros(0)
        self.tc, self.at = [np.concatenate(self.tc)], [np.concatenate(self.at)]
        return self.tc[0], self.at[0]


class Envelope:
    """Min/max of some channels over consecutive bins of samples, at most :data:`ENVELOPE_BINS` bins."""

    def __init__(self, channels: int) -> None:
        self.per_bin = 16  # samples per bin; doubles when the bins would outgrow ENVELOPE_BINS
        self.t0: list[float] = []
        self.t1: list[float] = []
        self.lo: list[np.ndarray] = []
        self.hi: list[np.ndarray] = []
        self.channels = channels
        self._carry: tuple[np.ndarray, np.ndarray] | None = None  # a part-filled last bin (t, values)

    def feed(self, t: np.ndarray, y: np.ndarray) -> None:
        """``t`` (m,), ``y`` (channels, m)."""
        if self._carry is not None:
            t = np.concatenate([self._carry[0], t])
            y = np.concatenate([self._carry[1], y], axis=1)
            self._carry = None
        n = len(t) // self.per_bin * self.per_bin
        if n < len(t):
            self._carry = (t[n:].copy(), y[:, n:].copy())
        if n:
            yb = y[:, :n].reshape(self.channels, -1, self.per_bin)
            tb = t[:n].reshape(-1, self.per_bin)
            self.t0 += tb[:, 0].tolist()
            self.t1 += tb[:, -1].tolist()
            self.lo += list(yb.min(axis=2).T)
            self.hi += list(yb.max(axis=2).T)
        while len(self.t0) > ENVELOPE_BINS:
            self._halve()

    def _halve(self) -> None:
        m = len(self.t0) // 2 * 2
        lo, hi = np.array(self.lo[:m]), np.array(self.hi[:m])
        rest = (self.t0[m:], self.t1[m:], self.lo[m:], self.hi[m:])
        self.t0 = self.t0[0:m:2] + rest[0]
        self.t1 = self.t1[1:m:2] + rest[1]
        self.lo = list(np.minimum(lo[0::2], lo[1::2])) + rest[2]
        self.hi = list(np.maximum(hi[0::2], hi[1::2])) + rest[3]
        self.per_bin *= 2

    def bands(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(bin start, bin end, min (bins, channels), max (bins, channels)), the part-filled last bin included."""
        t0, t1, lo, hi = list(self.t0), list(self.t1), list(self.lo), list(self.hi)
        if self._carry is not None and len(self._carry[0]):
            t0.append(float(self._carry[0][0]))
            t1.append(float(self._carry[0][-1]))
            lo.append(self._carry[1].min(axis=1))
            hi.append(self._carry[1].max(axis=1))
        shape = (0, self.channels)
        return (np.array(t0), np.array(t1), np.array(lo).reshape(-1, self.channels) if lo else np.zeros(shape),
                np.array(hi).reshape(-1, self.channels) if hi else np.zeros(shape))


class _Histogram:
    """Counts of a positive quantity in fixed logarithmic bins, and its exact maximum."""

    def __init__(self) -> None:
        self.counts = np.zeros(len(HIST_EDGES_S) + 1, dtype=np.int64)
        self.max = 0.0
        self.n = 0

    def feed(self, x: np.ndarray) -> None:
        x = x[~np.isnan(x)]
        if len(x):
            self.counts += np.bincount(np.searchsorted(HIST_EDGES_S, x), minlength=len(self.counts))
            self.max = max(self.max, float(x.max()))
            self.n += len(x)

    def quantile(self, q: float) -> float:
        """The q-quantile, to within a bin (geometric middle of the bin it falls in); 0 when empty."""
        if not self.n:
            return 0.0
        i = int(np.searchsorted(np.cumsum(self.counts), q * self.n, side="left"))
        lo = HIST_EDGES_S[max(i - 1, 0)]
        hi = HIST_EDGES_S[min(i, len(HIST_EDGES_S) - 1)]
        return float(min(np.sqrt(lo * hi), self.max))


class RunDigest:
    """Everything the summary and the figures need of a run (module docstring); :meth:`add` one sample at a time.

    ``r_e``: (n_bearings, 2) equilibrium relative displacements [m], ``clearances`` (n_bearings,) [m].
    """

    def __init__(self, n_bearings: int, r_e: np.ndarray, clearances, *, slots: int = 2,
                 window: int = WINDOW_SAMPLES) -> None:
        self.nb, self.slots = n_bearings, slots
        self.r_e = np.asarray(r_e, dtype=float).reshape(n_bearings, 2)
        self.c = np.asarray(clearances, dtype=float).reshape(n_bearings)
        self.n = 0
        self.speed_rad_s: float | None = None  # the run's speed, when the digest is rebuilt from a log
        self.t_first: float | None = None
        self.t_last = 0.0
        self.dt: float | None = None
        # the block being filled
        self._t = np.zeros(BLOCK)
        self._rel = np.zeros((n_bearings, 2, BLOCK))
        self._force = np.zeros((slots, BLOCK))
        self._sat = np.zeros((slots, BLOCK), bool)
        self._fs = np.zeros(BLOCK, bool)
        self._wall = np.zeros((4, BLOCK))  # cycle, fmu, bus, log
        self._i = 0
        # folded
        self.marks = [_Marks() for _ in range(n_bearings)]
        self.eps_max = np.zeros(n_bearings)
        self.force_peak = 0.0
        self.force_sq_sum = 0.0
        self.saturated = 0
        self.failsafe = 0
        self.wall = [_Histogram() for _ in range(4)]
        self.envelope = Envelope(1 + slots)  # bearing 1's eccentricity ratio, each slot's force
        self.window = window
        self._ring_t = np.zeros(window)
        self._ring_rel = np.zeros((n_bearings, 2, window))
        self._ring_force = np.zeros((slots, window))
        self._ring_n = 0  # samples written to the ring in all

    # ------------------------------------------------------------------ feeding
    def add(self, t: float, relative: np.ndarray, force, saturated, failsafe: bool, cycle_s: float, fmu_s: float,
            bus_s: float, log_s: float) -> None:
        """One sample: time, relative displacement (n_bearings, 2), slot forces and flags, wall times [s]."""
        i = self._i
        self._t[i] = t
        self._rel[:, :, i] = relative
        self._force[:, i] = force
        self._sat[:, i] = saturated
        self._fs[i] = failsafe
        w = self._wall
        w[0, i], w[1, i], w[2, i], w[3, i] = cycle_s, fmu_s, bus_s, log_s
        self._i = i + 1
        if self._i == BLOCK:
            self._fold()

    def add_block(self, t: np.ndarray, relative: np.ndarray, force: np.ndarray, walls: np.ndarray | None = None,
                  saturated: np.ndarray | None = None, failsafe: np.ndarray | None = None) -> None:
        """Many samples at once (replay): t (m,), relative (n_bearings, 2, m), force (slots, m), walls (4, m)."""
        m, at = len(t), 0
        while at < m:
            i = self._i
            k = min(BLOCK - i, m - at)
            sl = slice(at, at + k)
            self._t[i:i + k] = t[sl]
            self._rel[:, :, i:i + k] = relative[:, :, sl]
            self._force[:, i:i + k] = force[:, sl]
            self._sat[:, i:i + k] = False if saturated is None else saturated[:, sl]
            self._fs[i:i + k] = False if failsafe is None else failsafe[sl]
            self._wall[:, i:i + k] = np.nan if walls is None else walls[:, sl]  # NaN: not counted
            self._i = i + k
            at += k
            if self._i == BLOCK:
                self._fold()

    def add_walls(self, cycle_s: np.ndarray, fmu_s: np.ndarray, bus_s: np.ndarray) -> None:
        """Wall times read back from a log (its /timing), into the histograms directly."""
        for h, x in zip(self.wall, (cycle_s, fmu_s, bus_s), strict=False):
            h.feed(np.asarray(x, dtype=float))

    def wall_histogram(self, which: int = 0) -> tuple[np.ndarray, np.ndarray, float]:
        """(counts per bin of :data:`HIST_EDGES_S` (below-the-first and above-the-last bins dropped), the edges,
        the largest value) of the cycle (0), FMU (1), bus (2) or log (3) wall time."""
        h = self.wall[which]
        return h.counts[1:-1].copy(), HIST_EDGES_S.copy(), h.max

    def _fold(self) -> None:
        m = self._i
        if not m:
            return
        t, rel, f = self._t[:m], self._rel[:, :, :m], self._force[:, :m]
        if self.t_first is None:
            self.t_first = float(t[0])
            self.dt = float(t[1] - t[0]) if m > 1 else None
        self.t_last = float(t[-1])
        self.n += m
        for k in range(self.nb):
            self.marks[k].feed(t, rel[k], self.r_e[k])
        eps = np.hypot(rel[:, 0], rel[:, 1]) / self.c[:, None]
        self.eps_max = np.maximum(self.eps_max, eps.max(axis=1))
        self.force_peak = max(self.force_peak, float(np.max(np.abs(f))))
        self.force_sq_sum += float(np.sum(f * f))
        self.saturated += int(np.sum(self._sat[:, :m]))
        self.failsafe += int(np.sum(self._fs[:m]))
        for h, row in zip(self.wall, self._wall[:, :m], strict=True):
            h.feed(row)
        self.envelope.feed(t, np.concatenate([eps[:1], f]))
        self._to_ring(t, rel, f)
        self._i = 0

    def _to_ring(self, t: np.ndarray, rel: np.ndarray, f: np.ndarray) -> None:
        w, m = self.window, len(t)
        if m >= w:
            t, rel, f, m = t[-w:], rel[:, :, -w:], f[:, -w:], w
        at = self._ring_n % w
        first = min(m, w - at)
        self._ring_t[at:at + first] = t[:first]
        self._ring_rel[:, :, at:at + first] = rel[:, :, :first]
        self._ring_force[:, at:at + first] = f[:, :first]
        if first < m:
            self._ring_t[:m - first] = t[first:]
            self._ring_rel[:, :, :m - first] = rel[:, :, first:]
            self._ring_force[:, :m - first] = f[:, first:]
        self._ring_n += m

    @property
    def pending(self) -> int:
        """Samples added since the last fold."""
        return self._i

    def fold(self) -> None:
        """Fold the samples added so far now (a real-time loop does it in its idle time, a few hundred samples at a
        time, rather than a whole block at once on its critical path)."""
        self._fold()

    def finish(self) -> RunDigest:
        """Fold the part-filled block (call once the run has ended)."""
        self._fold()
        return self

    # ------------------------------------------------------------------ reading
    def last(self, with_force: bool = False):
        """The last samples at full resolution, oldest first: t (m,), relative (n_bearings, 2, m) [, force
        (slots, m)]."""
        w, n = self.window, self._ring_n
        order = np.arange(n) if n <= w else np.r_[n % w:w, 0:n % w]
        out = (self._ring_t[order], self._ring_rel[:, :, order])
        return (*out, self._ring_force[:, order]) if with_force else out

    def figure_data(self, tail_fraction: float = 0.2) -> FigureData:
        """What the run's figures draw (reports.run_plots): the whole record when the ring holds it, else the
        envelope bins and the last samples; the orbits show the last ``tail_fraction`` of the record (at most
        the ring)."""
        t, rel, f = self.last(with_force=True)
        whole = self.n <= self.window
        tail = max(1, min(len(t), int(tail_fraction * self.n) if self.n > 5 else len(t)))
        t0, t1, lo, hi = self.envelope.bands()
        return FigureData(self.n, whole, t, rel, f, t[-tail:], rel[:, :, -tail:], t0, t1, lo, hi, self.c.copy())

    @property
    def duration_s(self) -> float:
        if not self.n:
            return 0.0
        return self.t_last - self.t_first + (self.dt or 0.0)

    def cycle(self, bearing: int = 0) -> CycleMeasurement | None:
        """The last whole periods' amplitude, frequency and the record's growth rate at ``bearing`` (None: fewer
        than two whole periods, or too few samples); :func:`plant.transient.measure_cycle`'s numbers."""
        if self.n <= 10:
            return None
        tc, at = self.marks[bearing].arrays()
        t, rel = self.last()
        try:
            return cycle_from_marks(tc, at, t, rel[bearing], self.r_e[bearing], float(self.c[bearing]))
        except ValueError:
            return None

    @property
    def force_rms(self) -> float:
        return float(np.sqrt(self.force_sq_sum / (self.n * self.slots))) if self.n else 0.0

    @property
    def saturation_duty(self) -> float:
        return self.saturated / (self.n * self.slots) if self.n else 0.0

    def wall_quantile_us(self, which: int, q: float) -> float:
        """Quantile ``q`` of the cycle (0), FMU (1), bus (2) or log (3) wall time, in microseconds."""
        return self.wall[which].quantile(q) * 1e6

    def wall_max_us(self, which: int) -> float:
        return self.wall[which].max * 1e6

    def slower_than(self, dt: float) -> int:
        """Cycles whose wall time exceeded ``dt`` (to within a histogram bin)."""
        h = self.wall[0]
        return int(h.counts[np.searchsorted(HIST_EDGES_S, dt, side="right"):].sum())

    def memory_bytes(self) -> int:
        """What the digest holds (independent of the run's duration but for two floats per whirl period)."""
        marks = sum(sum(a.nbytes for a in m.tc) * 2 for m in self.marks)
        env = len(self.envelope.t0) * (2 + 2 * self.envelope.channels) * 8
        return int(self._ring_t.nbytes + self._ring_rel.nbytes + self._ring_force.nbytes + marks + env
                   + self._rel.nbytes * 3)
