"""Direct time integration of the full nonlinear model with a stiff scipy integrator (validation)."""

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
    growth_rate_per_s: float  # d ln(amplitude)/dt over the analysis window (0 on a cycle)
    periods: int

    def to_dict(self) -> dict:
        return {
            "amplitude_rms_bearing1": self.amplitude_rms_bearing1,
            "eccentricity_max_bearing1": self.eccentricity_max_bearing1,
            "frequency_hz": self.frequency_hz,
            "growth_rate_per_s": self.growth_rate_per_s,
            "periods": self.periods,
        }


def measure_cycle(t: np.ndarray, r: np.ndarray, r_e: np.ndarray, clearance: float, *,
                  periods: int = 4) -> CycleMeasurement:
    """Amplitude and frequency of the last ``periods`` whole periods of bearing 1's relative motion r (2, m).

    Periods come from upward zero crossings of r_y - r_ey (linear interpolation); the amplitude is
    the RMS of |r - r_e| over whole periods, so it is comparable with the CMR and continuation.
    """
    dy = r[0] - r_e[0]
    idx = np.flatnonzero((dy[:-1] < 0) & (dy[1:] >= 0))
    if len(idx) < 3:
        raise ValueError("fewer than two whole periods in the record: simulate longer")
    tc = t[idx] - dy[idx] * (t[idx + 1] - t[idx]) / (dy[idx + 1] - dy[idx])
    k = min(periods, len(tc) - 1)
    t0, t1 = tc[-k - 1], tc[-1]
    sel = (t >= t0) & (t <= t1)
    d = r[:, sel] - r_e[:, None]
    ts = t[sel]
    sq = np.sum(d * d, axis=0)
    rms = float(np.sqrt(np.trapezoid(sq, ts) / (ts[-1] - ts[0])) / clearance)
    ecc = float(np.max(np.hypot(*r[:, sel])) / clearance)
    freq = float(k / (t1 - t0))
    # growth: least-squares slope of log(RMS per period) over the second half of the record,
    # which averages out the start-up ripple of the fast modes
    per = []
    for a, b in zip(tc[:-1], tc[1:], strict=True):
        mask = (t >= a) & (t <= b)
        dd = r[:, mask] - r_e[:, None]
        tt = t[mask]
        if len(tt) > 2:
            per.append((0.5 * (a + b), np.sqrt(np.trapezoid(np.sum(dd * dd, axis=0), tt) / (tt[-1] - tt[0]))))
    per_arr = np.array(per)
    half = per_arr[len(per_arr) // 2 :]
    growth = float(np.polyfit(half[:, 0], np.log(half[:, 1]), 1)[0]) if len(half) >= 3 else 0.0
    return CycleMeasurement(rms, ecc, freq, growth, k)


def start_state(model: RotorModel, speed_rad_s: float, kind: str, amplitude: float, *,
                gamma: float | None = None, order: int = 11):
    """Initial state: equilibrium + the critical mode ("perturbed"), or a point on the CMR cycle ("cycle").

    ``amplitude`` is the RMS of bearing 1's relative motion as a fraction of c_r. Returns (w0, eq).
    """
    from plant.equilibrium import solve_equilibrium
    from plant.linear import critical_mode

    eq = solve_equilibrium(model, speed_rad_s)
    if kind == "perturbed" or amplitude == 0.0:
        _, phi = critical_mode(model, eq, gamma)
        return eq.state + 2.0 * np.real(phi * amplitude), eq
    if kind != "cycle":
        raise ValueError(f"start kind {kind!r} must be 'perturbed' or 'cycle'")
    from scipy.optimize import brentq

    from plant.rotor_cmr import reduce_rotor

    red = reduce_rotor(model, speed_rad_s, order=order, gamma=gamma, x0=eq.x)
    # the normal-form amplitude whose mapped cycle has the requested RMS (monotone for small a)
    a = brentq(lambda s: red.cycle(s).amplitude_rms(0) - amplitude, 1e-9, max(3 * amplitude, 1e-6), xtol=1e-12)
    return red.equilibrium.state + red.param.evaluate(np.array([a + 0j]))[:, 0], red.equilibrium
