"""Direct time integration of the full nonlinear model with a stiff scipy integrator (validation).

Layer 6 (studies): may import layers 0-6 (everything below, and other studies).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from plant.model import BearingContact, RotorModel


@dataclass(frozen=True)
class Transient:
    t: np.ndarray  # s, shape (m,)
    w: np.ndarray  # state, shape (n_state, m)
    contact: BearingContact | None  # set when a journal reached its wall (the run stops there)
    nfev: int

    def relative_bearing(self, model: RotorModel, bearing: int = 0) -> np.ndarray:
        """Journal-minus-foundation displacement (y, z) of a bearing over time, shape (2, m)."""
        return model.relative(self.w[: model.n_dof])[bearing]


def simulate_transient(model: RotorModel, speed_rad_s: float, w0: np.ndarray, t_end: float, *,
                       gamma: float | None = None, rtol: float = 1e-6, atol: float | np.ndarray | None = None,
                       t_eval: np.ndarray | None = None, method: str = "Radau",
                       max_step: float = np.inf, contact_limit: float = 0.98) -> Transient:
    """Integrate w' = F(w) (Eq. 11) from w0 over [0, t_end] with an implicit integrator and the exact Jacobian.

    Integration stops (and ``contact`` is set) if a journal's eccentricity ratio reaches
    ``contact_limit``: the bearing wall is an event, not a crash.
    """
    if t_end <= 0 or not np.isfinite(t_end):
        raise ValueError(f"t_end = {t_end!r} must be a positive finite number of seconds")
    n = model.n_dof
    c = model.bearing.clearance
    if atol is None:
        # displacements scale with c_r, velocities with c_r * Omega; 1e-4 c_r resolves cycles of
        # 0.01 c_r and more without chasing the lightly damped 1e5 rad/s bending modes.
        atol = 1e-4 * np.concatenate([np.full(n, c), np.full(n, c * max(speed_rad_s, 1.0))])

    def near_wall(_t: float, w: np.ndarray) -> float:
        return contact_limit - float(np.max(model.eccentricity(w[:n])))

    near_wall.terminal = True  # type: ignore[attr-defined]
    near_wall.direction = -1  # type: ignore[attr-defined]

    def f(_t: float, w: np.ndarray) -> np.ndarray:
        try:
            return model.rhs(w, speed_rad_s, gamma)
        except BearingContact:
            # a trial stage left the clearance: NaN makes the integrator reject and shrink the step
            return np.full_like(w, np.nan)

    def jac(_t: float, w: np.ndarray) -> np.ndarray:
        return model.jacobian(w, speed_rad_s, gamma)

    sol = solve_ivp(f, (0.0, t_end), np.asarray(w0, dtype=float), method=method, jac=jac,
                    rtol=rtol, atol=atol, t_eval=t_eval, events=near_wall, max_step=max_step)
    contact = None
    if sol.status == 1 and len(sol.t_events[0]):
        w_end = sol.y_events[0][0]
        eps = model.eccentricity(w_end[:n])
        contact = BearingContact(int(np.argmax(eps)), float(eps.max()))
    elif sol.status < 0:
        raise RuntimeError(f"transient integration failed: {sol.message}")
    return Transient(sol.t, sol.y, contact, sol.nfev)


@dataclass(frozen=True)
class CycleMeasurement:
    """Steady-state amplitude and frequency measured over the last periods of a transient."""

    amplitude_rms_bearing1: float  # sqrt(mean |r - r_e|^2) / c_r over the last whole periods
    eccentricity_max_bearing1: float
    frequency_hz: float
    growth_rate_per_s: float  # d ln(amplitude)/dt over the second half of the record (0 on a cycle)
    periods: int
    growth_rate_ci95_per_s: float = float("inf")  # half width of the growth rate's 95 % confidence interval
    growth_window_s: float = 0.0  # the span of whole periods the growth rate was fitted over
    growth_change_per_s2: float = 0.0  # d(growth)/dt over the window (a line through block growth rates)
    growth_change_ci95_per_s2: float = float("inf")

    def to_dict(self) -> dict:
        return {
            "amplitude_rms_bearing1": self.amplitude_rms_bearing1,
            "eccentricity_max_bearing1": self.eccentricity_max_bearing1,
            "frequency_hz": self.frequency_hz,
            "growth_rate_per_s": self.growth_rate_per_s,
            "growth_rate_ci95_per_s": self.growth_rate_ci95_per_s,
            "growth_window_s": self.growth_window_s,
            "growth_change_per_s2": self.growth_change_per_s2,
            "growth_change_ci95_per_s2": self.growth_change_ci95_per_s2,
            "periods": self.periods,
        }


def period_marks(t: np.ndarray, r: np.ndarray, r_e: np.ndarray, *, t_prev: float | None = None,
                 r_prev: np.ndarray | None = None, cum_prev: float = 0.0) -> tuple[np.ndarray, np.ndarray, float]:
    """The period marks of bearing 1's relative motion r (2, m): upward zero crossings ``tc`` of r_y - r_ey
    (linear interpolation) and the running trapezoid integral of |r - r_e|^2 at them, ``at``; also the
    integral at the last sample.

    ``t_prev``, ``r_prev``, ``cum_prev``: the sample before ``t`` and the integral there, to continue a record
    block by block with the same arithmetic, to the last bit, as one pass over the whole record.
    """
    if t_prev is not None:
        t = np.concatenate([[t_prev], t])
        r = np.concatenate([np.asarray(r_prev, dtype=float).reshape(2, 1), r], axis=1)
    dy = r[0] - r_e[0]
    idx = np.flatnonzero((dy[:-1] < 0) & (dy[1:] >= 0))
    tc = t[idx] - dy[idx] * (t[idx + 1] - t[idx]) / (dy[idx + 1] - dy[idx])
    dd = r - r_e[:, None]
    q = np.sum(dd * dd, axis=0)
    cum = np.cumsum(np.concatenate([[cum_prev], 0.5 * (q[1:] + q[:-1]) * np.diff(t)]))
    return tc, np.interp(tc, t, cum), float(cum[-1])


def measure_cycle(t: np.ndarray, r: np.ndarray, r_e: np.ndarray, clearance: float, *,
                  periods: int = 4) -> CycleMeasurement:
    """Amplitude and frequency of the last ``periods`` whole periods of bearing 1's relative motion r (2, m).

    Periods come from upward zero crossings of r_y - r_ey (linear interpolation); the amplitude is
    the RMS of |r - r_e| over whole periods, so it is comparable with the CMR and continuation.
    The growth rate is the least-squares slope of ln(RMS per period) over the second half of the
    periods, with the 95 % confidence half width of that slope from blocks of whole periods
    (:func:`_slope_with_ci`).
    """
    tc, at, _ = period_marks(t, r, r_e)
    return cycle_from_marks(tc, at, t, r, r_e, clearance, periods=periods)


def cycle_from_marks(tc: np.ndarray, at: np.ndarray, t: np.ndarray, r: np.ndarray, r_e: np.ndarray,
                     clearance: float, *, periods: int = 4) -> CycleMeasurement:
    """:func:`measure_cycle` from the period marks (:func:`period_marks`) of the whole record and the samples
    ``t``, ``r`` of (at least) its last ``periods`` whole periods -- so a record need not be kept whole."""
    if len(tc) < 3:
        raise ValueError("fewer than two whole periods in the record: simulate longer")
    k = min(periods, len(tc) - 1)
    t0, t1 = tc[-k - 1], tc[-1]
    if len(t) == 0 or t[0] > t0:
        raise ValueError("the samples given do not cover the last whole periods")
    sel = (t >= t0) & (t <= t1)
    d = r[:, sel] - r_e[:, None]
    ts = t[sel]
    sq = np.sum(d * d, axis=0)
    rms = float(np.sqrt(np.trapezoid(sq, ts) / (ts[-1] - ts[0])) / clearance)
    ecc = float(np.max(np.hypot(*r[:, sel])) / clearance)
    freq = float(k / (t1 - t0))
    mean_sq = np.diff(at) / np.diff(tc)  # RMS per whole period, from the running integral at the crossings
    keep = mean_sq > 0
    mid = 0.5 * (tc[:-1] + tc[1:])[keep]
    log_a = 0.5 * np.log(mean_sq[keep])
    half = slice(len(mid) // 2, None)
    growth, ci = _slope_with_ci(mid[half], log_a[half])
    change, change_ci = _curvature_with_ci(mid[half], log_a[half])
    span = float(mid[half][-1] - mid[half][0]) if len(mid[half]) else 0.0
    return CycleMeasurement(rms, ecc, freq, growth, k, ci, span, change, change_ci)


GROWTH_BLOCKS = 4  # the growth rate's interval comes from this many consecutive blocks of whole periods
CHANGE_BLOCKS = 6  # d(growth)/dt: a straight line through the growth rates of up to this many blocks


def _block_rates(x: np.ndarray, y: np.ndarray, blocks: int) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares slopes of y(x) over ``blocks`` consecutive blocks of points, and the blocks' centres."""
    rates, centres = [], []
    for idx in np.array_split(np.arange(len(x)), blocks):
        xb, yb = x[idx], y[idx]
        xbc = xb - xb.mean()
        rates.append(float(xbc @ (yb - yb.mean()) / float(xbc @ xbc)))
        centres.append(float(xb.mean()))
    return np.array(rates), np.array(centres)


def _curvature_with_ci(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """d(slope)/dx and its 95 % half width: a straight line through the slopes of consecutive blocks of
    points (:data:`CHANGE_BLOCKS`, two points or more each), Student t on its residuals (inf with fewer
    than four blocks)."""
    blocks = min(CHANGE_BLOCKS, len(x) // 2)
    if blocks < 4:
        return 0.0, float("inf")
    from scipy.stats import t as student_t

    rates, centres = _block_rates(x, y, blocks)
    cc = centres - centres.mean()
    sxx = float(cc @ cc)
    change = float(cc @ (rates - rates.mean()) / sxx)
    resid = rates - rates.mean() - change * cc
    se = float(np.sqrt((resid @ resid) / (blocks - 2) / sxx))
    return change, float(student_t.ppf(0.975, blocks - 2) * se)


def _slope_with_ci(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Least-squares slope of y(x) and its 95 % half width from batch means (inf with fewer than 4 points).

    The points (one per whole period) are split into up to :data:`GROWTH_BLOCKS` consecutive blocks of at
    least two; the half width is Student's t times the standard error of the blocks' own slopes. Periods
    next to each other are correlated (a run approaching its cycle traces a smooth curve, a sampled
    actuator adds ripple), so the scatter about one straight line understates the uncertainty; blocks
    see both the ripple and a rate that changes over the window.
    """
    n = len(x)
    if n < 3:
        return 0.0, float("inf")
    xc = x - x.mean()
    slope = float(xc @ (y - y.mean()) / float(xc @ xc))
    blocks = min(GROWTH_BLOCKS, n // 2)
    if blocks < 2:
        return slope, float("inf")
    from scipy.stats import t as student_t

    rates, _ = _block_rates(x, y, blocks)
    se = float(np.std(rates, ddof=1) / np.sqrt(blocks))
    return slope, float(student_t.ppf(0.975, blocks - 1) * se)


#: |growth| below this (1/s) counts as a steady cycle; linear rates near omega_w are ~1e-2 1/s
GROWTH_THRESHOLD_PER_S = 2e-3
#: a run within this relative amplitude of a stable reference cycle sits on it
ON_REFERENCE_TOLERANCE = 0.05
#: smaller RMS amplitudes (of c_r) count as decayed to the equilibrium
DECAYED_AMPLITUDE = 1e-4


@dataclass(frozen=True)
class Outcome:
    """whirl / whip / decay / contact / undetermined, with the evidence behind it."""

    label: str  # e.g. "limit cycle (whirl)", "growing (whip)", "undetermined: run longer than 6 s"
    kind: str  # whirl, whip, decay, contact, undetermined (the short form a sweep tabulates)
    reason: str


def label_outcome(m: CycleMeasurement | None, *, duration_s: float, contact: bool = False,
                  reference_amplitude: float | None = None, reference_stable: bool | None = None,
                  reference_frequency_hz: float | None = None,
                  threshold_per_s: float = GROWTH_THRESHOLD_PER_S) -> Outcome:
    """The one outcome test of run, simulate, sweep and replay.

    Evidence, in order: contact with the wall; a decayed amplitude; a run ending within
    ``ON_REFERENCE_TOLERANCE`` of a stable reference cycle that is not significantly growing, or
    whose growth is significantly slowing down (converging on a cycle next to the reference, as a
    sampled actuator's does; a run-away whip speeds up instead); a run in that band that grows but
    would need longer than the record to leave it is "undetermined" (it cannot yet be told from one
    converging on the attracting cycle); then the growth rate's 95 % interval (over whole periods,
    widened for correlated periods) against +-``threshold_per_s``: wholly above is whip, wholly below
    is decay, wholly inside is a steady cycle (whirl). An interval that straddles a threshold says
    "undetermined" with the duration at which it would not (the half width shrinks as T^-3/2).
    """
    if contact:
        return Outcome("contact (whip)", "contact", "a journal reached the bearing wall")
    if m is None:
        need = 2.0 * duration_s if not reference_frequency_hz else max(2.0 * duration_s, 8.0 / reference_frequency_hz)
        return Outcome(f"undetermined: run longer than {_nice(need)} s", "undetermined",
                       "fewer than two whole periods in the record")
    if m.amplitude_rms_bearing1 < DECAYED_AMPLITUDE:
        return Outcome("decay", "decay", f"RMS {m.amplitude_rms_bearing1:.2g} c_r < {DECAYED_AMPLITUDE:g} c_r")
    g, h, G = m.growth_rate_per_s, m.growth_rate_ci95_per_s, threshold_per_s
    interval = _interval_text(g, h)
    if reference_stable and reference_amplitude:
        off = m.amplitude_rms_bearing1 / reference_amplitude - 1.0
        slowing = m.growth_change_per_s2 + m.growth_change_ci95_per_s2 < 0 and g > 0
        where = f"{off * 100:+.2f} % from the stable reference cycle"
        if abs(off) <= ON_REFERENCE_TOLERANCE:
            if g - h <= G or slowing:
                why = "" if g - h <= G else f", slowing by {-m.growth_change_per_s2:.1e} 1/s^2"
                return Outcome("limit cycle (whirl)", "whirl", f"{where}; {interval}{why}")
            # growing and not yet visibly slowing, but next to an attracting cycle: a run converging on it
            # (or on a cycle beside it) slows down within a few of its time constants, a whip leaves the band
            t_exit = float(np.log((1.0 + ON_REFERENCE_TOLERANCE) / (1.0 + off)) / g)
            if t_exit > duration_s:
                return Outcome(f"undetermined: run longer than {_nice(min(2.0 * duration_s, t_exit))} s",
                               "undetermined", f"{where}; {interval}, not yet slowing; at this rate it "
                               f"would leave the {ON_REFERENCE_TOLERANCE:.0%} band after {_nice(t_exit)} s")
    if g - h > G:
        return Outcome("growing (whip)", "whip", f"{interval} > {G:g}")
    if g + h < -G:
        return Outcome("decay", "decay", f"{interval} < {-G:g}")
    if g - h >= -G and g + h <= G:
        return Outcome("limit cycle (whirl)", "whirl", f"{interval} within +-{G:g}")
    # the fit spans the second half of the record, so its window grows with the duration
    needed = abs(abs(g) - G)
    factor = 4.0 if needed <= 0 or not np.isfinite(h) else float(np.clip((h / needed) ** (2 / 3), 1.5, 100.0))
    tell = "cannot be told from" if not np.isfinite(h) else "straddles"
    return Outcome(f"undetermined: run longer than {_nice(duration_s * factor)} s", "undetermined",
                   f"{interval} {tell} +-{G:g}")


def _interval_text(g: float, h: float) -> str:
    """The growth rate and its interval in words (no '+- inf' when there are too few periods)."""
    if not np.isfinite(h):
        return f"growth {g:+.2e} 1/s (too few independent periods for a 95 % interval)"
    return f"growth {g:+.2e} +- {h:.1e} 1/s (95 %)"


def _nice(seconds: float) -> str:
    """Round a duration up to two significant digits."""
    if seconds <= 0 or not np.isfinite(seconds):
        return "n/a"
    e = 10 ** (np.floor(np.log10(seconds)) - 1)
    return f"{np.ceil(seconds / e) * e:g}"


def start_state(model: RotorModel, speed_rad_s: float, kind: str, amplitude: float, *,
                gamma: float | None = None, order: int = 11):
    """Initial state at a speed (see :func:`start_state_at`); returns (w0, eq)."""
    from plant.operating_point import OperatingPoint

    return start_state_at(OperatingPoint.at_speed(model, speed_rad_s), kind, amplitude, gamma=gamma, order=order)


def start_state_at(op, kind: str, amplitude: float, *, gamma: float | None = None, order: int = 11):
    """Initial state: equilibrium + the critical mode ("perturbed"), or a point on the CMR cycle ("cycle").

    ``op``: the :class:`plant.operating_point.OperatingPoint` (its equilibrium and memoized
    reduction are used, nothing is re-solved). ``amplitude`` is the RMS of bearing 1's relative
    motion as a fraction of c_r. Returns (w0, eq).
    """
    from plant.linear import critical_mode

    eq = op.equilibrium
    if kind == "perturbed" or amplitude == 0.0:
        _, phi = critical_mode(op.model, eq, gamma)
        return eq.state + 2.0 * np.real(phi * amplitude), eq
    if kind != "cycle":
        raise ValueError(f"start kind {kind!r} must be 'perturbed' or 'cycle'")
    from scipy.optimize import brentq

    red = op.reduction(gamma, order)
    # the normal-form amplitude whose mapped cycle has the requested RMS (monotone for small a)
    a = brentq(lambda s: red.cycle(s).amplitude_rms(0) - amplitude, 1e-9, max(3 * amplitude, 1e-6), xtol=1e-12)
    return eq.state + red.param.evaluate(np.array([a + 0j]))[:, 0], eq
