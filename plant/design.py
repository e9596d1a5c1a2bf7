"""The actuator design chart: the whirl/whip boundary over a design parameter and gamma, with its force.

For each value of one numeric scenario key this module computes
- the Hopf point (omega_w, whirl frequency) by natural-parameter continuation of the Hopf curve
  (secant predictor in the key, secant corrector on Re lambda(Omega) = 0 with the critical eigenvalue
  tracked from the prediction);
- the CMR at omega_w and at omega_w + Delta (Eqs. 18-24), shared across gamma.

How gamma is shared. The actuator force gamma u_yf^3 (Eq. 10) is purely cubic (u_yf = 0 at
equilibrium), so the linear part, the equilibrium and the eigentriplet do not depend on gamma. By
induction over the order m of the invariance equation (Eq. 21), every coefficient W_k, |k| = m, is a
polynomial in gamma of degree <= (m - 1) / 2, and R_{1,(n+1,n)} one of degree <= n: c1 is affine in gamma
(exact, from one reduction: dR_21/dgamma is the closed form kappa of plant.rotor_cmr.CriticalPair), d1 quadratic,
and the whole order-P parameterization a polynomial of degree (P - 1) / 2. So (P + 1) / 2 reductions at
Chebyshev nodes of the gamma range determine the parameterization for every gamma exactly (to rounding),
and the gamma grid costs only polynomial evaluations. Amplitudes, forces and folds therefore carry
no approximation in gamma beyond the CMR's own truncation at order P.

Folds of cycles. The amplitude equation (24a) is known exactly at omega_w (order 5) and at
omega_w + Delta (order P). Between the two speeds its b1, c1, d1 are taken linear in the speed
(higher coefficients from omega_w + Delta), so the branch is Omega - omega_w = t(s) Delta with
t(s) = -N_0(s) / (b1_Delta + N_Delta(s) - N_0(s)), and the fold is the first turning point dt/ds = 0.

Layer 6 (studies): may import layers 0-6 (everything below, and other studies).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq

from plant.cmr import check_order
from plant.equilibrium import solve_equilibrium
from plant.linear import eigenvalues, instability_speed
from plant.model import RotorModel, build_model
from plant.rotor_cmr import RPM, CriticalPair, critical_pair
from plant.sampled_control import SampledActuator
from plant.scenario import Scenario, ScenarioError, apply_overrides

N_THETA = 128  # phase samples per cycle: RMS of a trigonometric polynomial of degree P < 64 is exact
MAX_GRID = 1000  # values per axis


class DesignError(ValueError):
    """A design request is malformed (key, range, option) or its analysis cannot proceed."""


# ---- the request ---------------------------------------------------------------------------------
def numeric_keys(scenario: Scenario | None = None) -> list[str]:
    """Scenario keys that --vary accepts: every continuous (float) parameter of ``scenario`` (default: the paper's),
    in either format, list items numbered from 1 (``bearings.1.length``); gamma is the chart's other axis."""
    out: list[str] = []

    def walk(node, prefix: str) -> None:
        if isinstance(node, dict):
            for k, v in node.items():
                walk(v, f"{prefix}{k}.")
        elif isinstance(node, list):
            for i, v in enumerate(node, 1):
                walk(v, f"{prefix}{i}.")
        elif isinstance(node, float) and not isinstance(node, bool):
            out.append(prefix[:-1])

    walk((scenario or Scenario()).to_dict(), "")
    return [k for k in out if k != "control.gamma" and not (k.startswith("actuators.") and k.endswith(".gamma"))]


def check_key(key: str, scenario: Scenario | None = None) -> str:
    """``key`` if --vary can vary it in ``scenario``, else DesignError listing the keys it can."""
    keys = numeric_keys(scenario)
    if key == "control.gamma" or (key.startswith("actuators.") and key.endswith(".gamma")):
        raise DesignError(f"--vary {key}: gamma is the chart's other axis; give its range with --gamma-range")
    if key in keys:
        return key
    node = (scenario or Scenario()).to_dict()
    for part in key.split("."):
        if isinstance(node, list) and part.isdigit() and 1 <= int(part) <= len(node):
            node = node[int(part) - 1]
        elif isinstance(node, dict) and part in node:
            node = node[part]
        else:
            raise DesignError(f"--vary {key}: unknown scenario key; choose one of {', '.join(keys)}")
    raise DesignError(f"--vary {key}: not a continuous numeric scenario key; choose one of {', '.join(keys)}")


def inclusive_range(start: float, stop: float, step: float, what: str) -> np.ndarray:
    """start, start + step, ... up to stop inclusive (within 1e-9 of a step)."""
    if not all(math.isfinite(v) for v in (start, stop, step)):
        raise DesignError(f"{what}: START, STOP and STEP must be finite numbers")
    if step <= 0 or stop <= start:
        raise DesignError(f"{what}: empty range {start:g}:{stop:g}:{step:g} (need STOP > START and STEP > 0)")
    n = int(math.floor((stop - start) / step + 1e-9)) + 1
    if n < 2 or n > MAX_GRID:
        raise DesignError(f"{what}: {n} values; the range must give 2 to {MAX_GRID} values")
    return start + step * np.arange(n)


@dataclass(frozen=True)
class DesignRequest:
    """What the chart is computed for (SI units; rpm only in the speed offset)."""

    key: str
    values: np.ndarray
    gammas: np.ndarray  # N/m^3, increasing
    speed_offset_rpm: float = 5.0
    target_rms: float | None = None  # fraction of c_r
    force_limit_n: float | None = None
    actuator: SampledActuator | None = None  # None: a continuous actuator
    order: int = 11
    delays_max: int = 10  # the delay axis: 0 .. delays_max samples at the actuator's (or 1 kHz) rate

    def __post_init__(self) -> None:
        try:
            check_order(self.order)
        except ValueError as exc:
            raise DesignError(f"--order: {exc}") from None
        if self.order < 5:
            raise DesignError(f"--order {self.order}: the chart needs d1, so the order must be at least 5")
        if not (math.isfinite(self.speed_offset_rpm) and 0 < self.speed_offset_rpm <= 200):
            raise DesignError(f"--speed-offset-rpm {self.speed_offset_rpm!r}: must be in (0, 200] rpm past omega_w")
        if self.target_rms is not None and not 0 < self.target_rms < 1:
            raise DesignError(f"--target-rms {self.target_rms!r}: must be in (0, 1) of the clearance")
        if self.force_limit_n is not None and not (math.isfinite(self.force_limit_n) and self.force_limit_n > 0):
            raise DesignError(f"--force-limit {self.force_limit_n!r}: must be a positive force in N")
        g = np.asarray(self.gammas, dtype=float)
        if g.ndim != 1 or len(g) < 2 or not np.all(np.isfinite(g)) or np.any(np.diff(g) <= 0):
            raise DesignError("--gamma-range: need at least 2 increasing finite values of gamma")
        if not 0 <= self.delays_max <= 1000:
            raise DesignError(f"delays_max = {self.delays_max!r} must be in [0, 1000]")


def scenario_at(base: Scenario, key: str, value: float) -> Scenario:
    try:
        return apply_overrides(base, [f"{key}={float(value)!r}"])
    except ScenarioError as exc:
        raise DesignError(f"--vary: {exc}") from None


# ---- the Hopf curve --------------------------------------------------------------------------------
@dataclass
class HopfPoint:
    """A point of the Hopf curve: the key value, omega_w and the critical eigenvalue there."""

    value: float
    model: RotorModel
    omega_w_rad_s: float
    lam: complex  # critical eigenvalue at omega_w (Re ~ 0)
    b1_slope: float  # d Re(lambda) / d Omega at omega_w, 1/rad
    x_eq: np.ndarray
    first_instability: bool  # no other mode unstable at omega_w
    corrector_evaluations: int

    @property
    def whirl_frequency_hz(self) -> float:
        return self.lam.imag / (2 * np.pi)

    @property
    def whirl_ratio(self) -> float:
        return self.lam.imag / self.omega_w_rad_s


def _tracked_eigenvalue(model: RotorModel, speed: float, x0: np.ndarray | None, guess: complex):
    eq = solve_equilibrium(model, speed, x0)
    vals = eigenvalues(model, eq, gamma=0.0)
    osc = vals[vals.imag > 1e-9]
    lam = complex(osc[np.argmin(np.abs(osc - guess))])
    return lam, eq, osc


def hopf_point(model: RotorModel, value: float, omega_guess: float, lam_guess: complex,
               x0: np.ndarray | None, *, slope_guess: float | None = None, rtol: float = 1e-11,
               max_iter: int = 30) -> HopfPoint:
    """Correct a predicted Hopf point: secant iteration on Re lambda(Omega) = 0, lambda tracked by proximity.

    The first step uses ``slope_guess`` (d Re lambda / d Omega from the previous point) when given.
    """
    s0 = omega_guess
    l0, eq0, osc = _tracked_eigenvalue(model, s0, x0, lam_guess)
    s1 = s0 - l0.real / slope_guess if slope_guess else s0 * (1 + 1e-4)
    l1, eq1, osc = _tracked_eigenvalue(model, s1, eq0.x, l0)
    separated = abs(s1 - s0) > 1e-7 * s1
    slope = (l1.real - l0.real) / (s1 - s0) if separated or not slope_guess else slope_guess
    evals = 2
    for _ in range(max_iter):
        if abs(s1 - s0) <= rtol * s1 or l1.real == l0.real:
            break
        s2 = s1 - l1.real * (s1 - s0) / (l1.real - l0.real)
        if not np.isfinite(s2) or s2 <= 0:
            raise DesignError(f"the Hopf curve could not be followed at {value:g} (Omega = {s2!r})")
        l2, eq2, osc = _tracked_eigenvalue(model, s2, eq1.x, l1)
        evals += 1
        if abs(s2 - s1) > 1e-7 * s2:  # keep the secant slope from well-separated points (rounding)
            slope = (l2.real - l1.real) / (s2 - s1)
        s0, l0, s1, l1, eq1 = s1, l1, s2, l2, eq2
    else:
        raise DesignError(f"the Hopf corrector did not converge at {value:g}")
    others = osc[np.abs(osc - l1) > 1e-6 * abs(l1)]
    first = bool(len(others) == 0 or np.max(others.real) < 1e-9 * abs(l1))
    return HopfPoint(float(value), model, float(s1), l1, float(slope), eq1.x, first, evals)


def hopf_curve(base: Scenario, key: str, values: np.ndarray) -> list[HopfPoint]:
    """omega_w and the whirl frequency along ``values`` of ``key``: a scan at the first value, then continuation.

    Where the followed mode is not the first to go unstable (another mode crossed earlier), the point
    is re-located by a fresh scan (plant.linear.instability_speed) and marked first_instability = True
    on the new branch.
    """
    out: list[HopfPoint] = []
    for i, v in enumerate(values):
        model = build_model(scenario_at(base, key, v))
        if i == 0:
            inst = instability_speed(model)
            pt = hopf_point(model, v, inst.speed_rad_s, inst.critical_eigenvalue, inst.equilibrium.x)
        else:
            prev = out[-1]
            if i >= 2:
                q = out[-2]
                r = (v - prev.value) / (prev.value - q.value)
                om = prev.omega_w_rad_s + r * (prev.omega_w_rad_s - q.omega_w_rad_s)
                lam = complex(0.0, prev.lam.imag + r * (prev.lam.imag - q.lam.imag))
            else:
                om, lam = prev.omega_w_rad_s, complex(0.0, prev.lam.imag)
            x0 = prev.x_eq if len(prev.x_eq) == model.n_dof else None
            pt = hopf_point(model, v, om, lam, x0, slope_guess=prev.b1_slope)
        if not pt.first_instability:
            inst = instability_speed(model)
            pt = hopf_point(model, v, inst.speed_rad_s, inst.critical_eigenvalue, inst.equilibrium.x)
        out.append(pt)
    return out


# ---- polynomials in gamma ----------------------------------------------------------------------------
@dataclass(frozen=True)
class GammaPolynomial:
    """Values of a polynomial in gamma (degree < len(nodes)) at Chebyshev nodes; exact barycentric evaluation."""

    nodes: np.ndarray  # (m,)
    values: np.ndarray  # (m, ...)

    @staticmethod
    def chebyshev_nodes(lo: float, hi: float, m: int) -> np.ndarray:
        if m == 1:
            return np.array([0.5 * (lo + hi)])
        k = np.arange(m)
        return 0.5 * (lo + hi) + 0.5 * (hi - lo) * np.cos(np.pi * k / (m - 1))[::-1]

    def weights(self) -> np.ndarray:
        m = len(self.nodes)
        w = np.ones(m)
        w[1::2] = -1.0
        w[0] *= 0.5
        w[-1] *= 0.5
        return w if m > 1 else np.ones(1)

    def __call__(self, gamma: np.ndarray | float) -> np.ndarray:
        """Values at ``gamma`` (array of shape (g,)), shape (g, ...)."""
        g = np.atleast_1d(np.asarray(gamma, dtype=float))
        x, w = self.nodes, self.weights()
        diff = g[:, None] - x[None, :]
        exact = diff == 0.0
        diff[exact] = 1.0
        c = w[None, :] / diff
        c = np.where(exact.any(axis=1, keepdims=True), exact.astype(float), c)
        c = c / c.sum(axis=1, keepdims=True)
        return np.tensordot(c, self.values, axes=(1, 0))


# ---- one key value ------------------------------------------------------------------------------------
@dataclass
class KeyAnalysis:
    """The CMR at one key value, shared across gamma: onset (order 5) and offset speed (order P)."""

    hopf: HopfPoint
    offset_rpm: float
    onset: CriticalPair
    offset: CriticalPair
    kappa: complex  # dR_21/dgamma at omega_w for a continuous actuator (closed form)
    kappa_sampled: complex  # the same through the actuator: kappa H(Lambda_21)
    onset_resonant: GammaPolynomial  # (R21, R32) at omega_w
    offset_resonant: GammaPolynomial  # R_{1,(n+1,n)}, n = 1..(P-1)/2 at omega_w + Delta
    offset_rows: GammaPolynomial  # W rows: bearing-1 relative (y, z), u_yf of both foundations
    exponents: np.ndarray
    x_fy: np.ndarray  # equilibrium u_yf (zero to rounding)
    clearance: float

    @property
    def c1_gamma0(self) -> float:
        return float(self.onset_resonant(0.0)[0, 0].real)

    def c1(self, gammas: np.ndarray) -> np.ndarray:
        """c1 at omega_w (affine in gamma: exact)."""
        return self.c1_gamma0 + np.asarray(gammas) * self.kappa_sampled.real

    def d1(self, gammas: np.ndarray) -> np.ndarray:
        return self.onset_resonant(gammas)[:, 1].real

    def gamma_type_change(self) -> float | None:
        s = self.kappa_sampled.real
        return None if s == 0 else float(-self.c1_gamma0 / s)

    def d1_polynomial(self) -> list[float]:
        """[q0, q1, q2] with d1(gamma) = q0 + q1 gamma + q2 gamma^2 at omega_w."""
        g = self.onset_resonant.nodes
        return [float(v) for v in np.polyfit(g, self.onset_resonant.values[:, 1].real, 2)[::-1]]

    def evaluate(self, gammas: np.ndarray) -> dict[str, np.ndarray]:
        """Classification, fold offset, stable-cycle amplitude and peak force at each gamma (vectorized over gamma:
        the roots of every gamma's amplitude equation come from one batched companion-matrix eigenvalue call)."""
        gammas = np.asarray(gammas, dtype=float)
        ng = len(gammas)
        c1_0 = self.c1(gammas)
        d1_0 = self.d1(gammas)
        res = self.offset_resonant(gammas)  # (g, n)
        rows = self.offset_rows(gammas)  # (g, 4, size)
        coef = np.concatenate([np.full((ng, 1), self.offset.lam.real), res.real], axis=1)  # (g, K + 1)
        fold = self._fold_offsets(coef, c1_0, d1_0)
        # the smallest stable root s = a^2 of Eq. (24a) (plant.cmr.amplitude_roots' rules, row by row)
        scale = np.max(np.abs(coef[:, 1:]), axis=1)
        roots, deg = _row_roots(coef, trim_below=1e-12 * scale, min_degree=1)
        real = (np.abs(roots.imag) <= 1e-9 * np.maximum(1.0, np.abs(roots))) & (roots.real > 1e-10)
        s = roots.real
        slope = _polyval_rows(_deriv_rows(coef, deg), s)
        s_stable = np.where(real & (slope < 0), s, np.inf).min(axis=1)
        ok = np.isfinite(s_stable)
        amp = np.full(ng, np.nan)
        force = np.full(ng, np.nan)
        within = np.full(ng, None, dtype=object)
        if ok.any():
            ex = self.exponents
            theta = np.linspace(0.0, 2 * np.pi, N_THETA, endpoint=False)
            harmonics = np.exp(1j * (ex[:, 0] - ex[:, 1])[:, None] * theta[None, :])  # p^k = a^|k| e^{i(k1-k2)t}
            a = np.sqrt(s_stable[ok])
            dev = np.real(np.einsum("gcs,gs,st->gct", rows[ok], a[:, None] ** ex.sum(axis=1)[None, :], harmonics))
            amp[ok] = np.sqrt(np.mean(dev[:, 0] ** 2 + dev[:, 1] ** 2, axis=1)) / self.clearance
            u = dev[:, 2:] + self.x_fy[None, :, None]
            force[ok] = np.max(np.abs(gammas[ok, None, None] * u**3), axis=(1, 2))
            radius = _series_radius_rows(coef[ok])
            within[ok] = [None if not np.isfinite(r) else bool(x < math.sqrt(r))
                          for x, r in zip(a, radius, strict=True)]
        return {"classification": np.where(c1_0 < 0, "supercritical", "subcritical"), "c1": c1_0, "d1": d1_0,
                "fold_speed_offset_rpm": fold, "amplitude_rms_bearing1": amp, "peak_control_force_n": force,
                "within_series_radius": within}

    def _fold_offsets(self, coef: np.ndarray, c1_0: np.ndarray, d1_0: np.ndarray) -> np.ndarray:
        """First turning point of each gamma's two-speed branch t(s) (module docstring), as a speed offset in rpm."""
        ng = coef.shape[0]
        n_0 = np.concatenate([np.zeros((ng, 1)), c1_0[:, None], d1_0[:, None], coef[:, 3:]], axis=1)
        den = np.stack([coef[:, 0], coef[:, 1] - c1_0, coef[:, 2] - d1_0], axis=1)
        # crit = n_0' den - n_0 den' (coefficients low to high)
        width = n_0.shape[1] + 2
        crit = np.zeros((ng, width))
        dn = n_0[:, 1:] * np.arange(1, n_0.shape[1])[None, :]
        dd = den[:, 1:] * np.arange(1, 3)[None, :]
        for i in range(dn.shape[1]):
            crit[:, i : i + 3] += dn[:, i : i + 1] * den
        for i in range(n_0.shape[1]):
            crit[:, i : i + 2] -= n_0[:, i : i + 1] * dd
        poles, _ = _row_roots(den, trim_below=np.zeros(ng), min_degree=0)
        pole_real = (np.abs(poles.imag) < 1e-12 * np.maximum(1.0, np.abs(poles))) & (poles.real > 0)
        s_pole = np.where(pole_real, poles.real, np.inf).min(axis=1, initial=np.inf)
        r, _ = _row_roots(crit, trim_below=np.zeros(ng), min_degree=0)
        cand = (np.abs(r.imag) <= 1e-9 * np.maximum(1.0, np.abs(r))) & (r.real > 1e-10) \
            & (r.real < np.minimum(1.0, s_pole)[:, None])
        s_f = np.where(cand, r.real, np.inf).min(axis=1, initial=np.inf)
        out = np.full(ng, np.nan)
        hit = np.isfinite(s_f)
        sf = s_f[hit]
        out[hit] = -_polyval_rows(n_0[hit], sf[:, None])[:, 0] / _polyval_rows(den[hit], sf[:, None])[:, 0] \
            * self.offset_rpm
        return out


def _row_roots(C: np.ndarray, *, trim_below: np.ndarray, min_degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Roots of each row's polynomial (coefficients low to high), NaN-padded to shape (g, degree).

    Top coefficients with |c| <= trim_below (per row) are dropped down to ``min_degree`` (as
    plant.cmr.amplitude_roots drops rounding-level terms); rows of one degree share one batched
    companion-matrix eigenvalue call. Returns (roots, degree of each row).
    """
    g, n = C.shape
    deg = np.full(g, n - 1)
    for d in range(n - 1, min_degree, -1):
        drop = (deg == d) & (np.abs(C[:, d]) <= trim_below)
        deg[drop] = d - 1
    out = np.full((g, max(n - 1, 1)), np.nan + 0j)
    for d in np.unique(deg):
        if d < 1:
            continue
        idx = np.flatnonzero(deg == d)
        c = C[idx, : d + 1]
        comp = np.zeros((len(idx), d, d))
        comp[:, np.arange(1, d), np.arange(d - 1)] = 1.0
        comp[:, :, -1] = -c[:, :d] / c[:, d : d + 1]
        out[idx, :d] = np.linalg.eigvals(comp)
    return out, deg


def _deriv_rows(C: np.ndarray, deg: np.ndarray) -> np.ndarray:
    """Coefficients (low to high) of each row's derivative, terms above the row's degree dropped."""
    keep = np.arange(C.shape[1])[None, :] <= deg[:, None]
    Ck = np.where(keep, C, 0.0)
    return Ck[:, 1:] * np.arange(1, C.shape[1])[None, :]


def _polyval_rows(C: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Row i's polynomial at every x[i, :] (Horner); NaN x gives NaN."""
    out = np.zeros(x.shape, dtype=np.result_type(C, x))
    for j in range(C.shape[1] - 1, -1, -1):
        out = out * x + C[:, j : j + 1]
    return out


def _series_radius_rows(coef: np.ndarray) -> np.ndarray:
    """plant.cmr.series_radius of each row (NaN where it returns None)."""
    nonlin = np.abs(coef[:, 1:])
    k = nonlin.shape[1]
    if k < 3:
        return np.full(coef.shape[0], np.nan)
    j = max(1, k // 2)
    top, low = nonlin[:, -1], nonlin[:, -1 - j]
    with np.errstate(divide="ignore", invalid="ignore"):
        r = (low / top) ** (1.0 / j)
    return np.where((top == 0) | (low == 0), np.nan, r)


def analyze_key(hopf: HopfPoint, gamma_lo: float, gamma_hi: float, *, offset_rpm: float, order: int,
                actuator: SampledActuator | None) -> KeyAnalysis:
    """The (P + 1) / 2 offset reductions and 3 onset reductions that fix the chart at one key value (each set
    solved together: one LU per shifted system, plant.cmr.solve_invariance_many)."""
    model = hopf.model
    onset = critical_pair(model, hopf.omega_w_rad_s, x0=hopf.x_eq, sigma=hopf.lam)
    offset = critical_pair(model, hopf.omega_w_rad_s + offset_rpm / RPM, x0=hopf.x_eq, sigma=hopf.lam)
    nodes5 = GammaPolynomial.chebyshev_nodes(gamma_lo, gamma_hi, 3)
    on_vals = [red.param.resonant[:2] for red in onset.reductions(nodes5, 5, actuator)]
    m = (order + 1) // 2
    nodes = GammaPolynomial.chebyshev_nodes(gamma_lo, gamma_hi, m)
    jd, fd = model.journal_dofs, model.foundation_dofs
    res_vals, row_vals = [], []
    space = None
    for red in offset.reductions(nodes, order, actuator):
        W = red.param.W
        space = red.param.space
        res_vals.append(red.param.resonant)
        row_vals.append(np.stack([W[jd[0, 0]] - W[fd[0, 0]], W[jd[0, 1]] - W[fd[0, 1]], W[fd[0, 0]], W[fd[1, 0]]]))
    kappa = onset.control_cubic_coefficient()
    lam = onset.lam
    h21 = 1.0 if actuator is None else actuator.transfer(2 * lam + np.conj(lam))
    return KeyAnalysis(
        hopf=hopf, offset_rpm=offset_rpm, onset=onset, offset=offset, kappa=kappa, kappa_sampled=complex(kappa * h21),
        onset_resonant=GammaPolynomial(nodes5, np.array(on_vals)),
        offset_resonant=GammaPolynomial(nodes, np.array(res_vals)),
        offset_rows=GammaPolynomial(nodes, np.array(row_vals)),
        exponents=space.exponents, x_fy=onset.equilibrium.x[fd[:, 0]], clearance=model.bearing.clearance,
    )


# ---- the Bautin point -----------------------------------------------------------------------------------
def c1_at(base: Scenario, key: str, value: float, guess: HopfPoint) -> tuple[float, HopfPoint, CriticalPair]:
    """c1 (gamma = 0) at the Hopf point of ``key = value``, the Hopf point corrected from ``guess``."""
    model = build_model(scenario_at(base, key, value))
    x0 = guess.x_eq if len(guess.x_eq) == model.n_dof else None
    pt = hopf_point(model, value, guess.omega_w_rad_s, guess.lam, x0, slope_guess=guess.b1_slope)
    cp = critical_pair(model, pt.omega_w_rad_s, x0=pt.x_eq, sigma=pt.lam)
    return float(cp.reduction(0.0, 3).param.resonant[0].real), pt, cp


def _between(lo: HopfPoint, hi: HopfPoint, v: float) -> HopfPoint:
    """A Hopf-point guess at ``v`` by linear interpolation between two points of the curve."""
    w = (v - lo.value) / (hi.value - lo.value)
    return HopfPoint(v, lo.model, (1 - w) * lo.omega_w_rad_s + w * hi.omega_w_rad_s,
                     complex(0.0, (1 - w) * lo.lam.imag + w * hi.lam.imag), lo.b1_slope, lo.x_eq, True, 0)


def locate_bautin(base: Scenario, key: str, lo: HopfPoint, hi: HopfPoint, *, xtol_rel: float = 1e-11) -> dict:
    """The key value where c1(gamma = 0) = 0 between two Hopf points of opposite c1 sign (Brent's method)."""
    def f(v: float) -> float:
        return c1_at(base, key, v, _between(lo, hi, v))[0]

    root = brentq(f, lo.value, hi.value, xtol=xtol_rel * max(abs(lo.value), abs(hi.value)),
                  rtol=4 * np.finfo(float).eps, maxiter=100)
    guess = _between(lo, hi, root)
    c1, pt, cp = c1_at(base, key, root, guess)
    red5 = cp.reduction(0.0, 5)
    d1 = float(red5.param.resonant[1].real)
    return {key: float(root), "omega_w_rad_s": pt.omega_w_rad_s, "omega_w_rpm": pt.omega_w_rad_s * RPM,
            "whirl_frequency_hz": pt.whirl_frequency_hz, "d1": d1, "c1_residual": c1,
            "fold_born": "supercritical side (stable cycles turn into whip)" if d1 > 0
            else "subcritical side (unstable cycles turn stable)"}


# ---- the chart ---------------------------------------------------------------------------------------------
@dataclass
class DesignMap:
    request: DesignRequest
    scenario_name: str
    curve: list[HopfPoint]
    keys: list[KeyAnalysis]
    table: dict[str, np.ndarray]  # each (n_values, n_gammas)
    bautin: list[dict]
    timing_s: dict[str, float] = field(default_factory=dict)

    def type_change_points(self) -> list[dict]:
        r = self.request
        lo, hi = r.gammas[0], r.gammas[-1]
        out = []
        for k in self.keys:
            g = k.gamma_type_change()
            out.append({r.key: k.hopf.value, "gamma": g, "within_gamma_range": g is not None and lo <= g <= hi})
        return out

    def designs(self) -> list[dict]:
        """Per key value: the weakest gamma (closest to 0) whose stable cycle at the offset meets the target."""
        r = self.request
        if r.target_rms is None:
            return []
        return [weakest_gamma(k, r.gammas, r.target_rms, r.force_limit_n, r.key) for k in self.keys]

    def delay_margin(self) -> list[dict]:
        """The delay axis: c1's control slope through a sampled actuator, per delay, at each key value.

        ``control_efficiency`` = Re(kappa H) / Re(kappa): the share of the continuous actuator's effect on c1
        left after the lag; the gamma needed for the same c1 grows by its inverse (the margin lost to delay).
        """
        r = self.request
        rate = r.actuator.sample_rate_hz if r.actuator else 1000.0
        out = []
        for k in self.keys:
            lam = k.onset.lam
            for n in range(r.delays_max + 1):
                act = SampledActuator(rate, n)
                ks = k.kappa * act.transfer(2 * lam + np.conj(lam))
                eff = ks.real / k.kappa.real if k.kappa.real else float("nan")
                out.append({r.key: k.hopf.value, "sample_rate_hz": rate, "delay_samples": n, "lag_s": act.lag_s,
                            "control_efficiency": float(eff),
                            "gamma_type_change": float(-k.c1_gamma0 / ks.real) if ks.real else None})
        return out

    def to_dict(self, *, include_grid: bool = True) -> dict:
        r = self.request
        key = r.key
        t = self.table
        d: dict = {
            "scenario": self.scenario_name,
            "key": key,
            "order": r.order,
            "speed_offset_rpm": r.speed_offset_rpm,
            "gamma_range": [float(r.gammas[0]), float(r.gammas[-1])],
            "gamma_points": len(r.gammas),
            "target_rms": r.target_rms,
            "force_limit_n": r.force_limit_n,
            "actuator": None if r.actuator is None else r.actuator.to_dict(),
            "hopf_curve": [{
                key: k.hopf.value, "omega_w_rad_s": k.hopf.omega_w_rad_s, "omega_w_rpm": k.hopf.omega_w_rad_s * RPM,
                "whirl_frequency_hz": k.hopf.whirl_frequency_hz, "whirl_ratio": k.hopf.whirl_ratio,
                "b1_slope_per_rad": k.hopf.b1_slope, "c1_gamma0": k.c1_gamma0,
                "c1_per_gamma": k.kappa_sampled.real, "d1_polynomial_in_gamma": k.d1_polynomial(),
                "gamma_type_change": k.gamma_type_change(), "first_instability": k.hopf.first_instability,
            } for k in self.keys],
            "bautin": self.bautin[0] if self.bautin else None,
            "bautin_points": self.bautin,
            "type_change_points": self.type_change_points(),
            "designs": self.designs(),
            "delay_margin": self.delay_margin(),
            "timing_s": self.timing_s,
        }
        if include_grid:
            rows = []
            for i, k in enumerate(self.keys):
                for j, g in enumerate(r.gammas):
                    amp = t["amplitude_rms_bearing1"][i, j]
                    rows.append({
                        key: k.hopf.value, "gamma": float(g), "classification": str(t["classification"][i, j]),
                        "c1": float(t["c1"][i, j]), "d1": float(t["d1"][i, j]),
                        "fold_speed_offset_rpm": _num(t["fold_speed_offset_rpm"][i, j]),
                        "amplitude_rms_bearing1": _num(amp),
                        "peak_control_force_n": _num(t["peak_control_force_n"][i, j]),
                        "within_series_radius": t["within_series_radius"][i, j],
                        "meets_target": None if r.target_rms is None
                        else bool(np.isfinite(amp) and amp <= r.target_rms),
                    })
            d["grid"] = rows
        return d


def _num(v: float) -> float | None:
    return None if not np.isfinite(v) else float(v)


def weakest_gamma(k: KeyAnalysis, gammas: np.ndarray, target: float, force_limit: float | None, key: str) -> dict:
    """The gamma closest to 0 in the range whose stable cycle at the offset has RMS <= target (Brent on the exact
    polynomial parameterization between the grid's bracketing values)."""
    def amp(g: float) -> float:
        a = k.evaluate(np.array([g]))["amplitude_rms_bearing1"][0]
        return a if np.isfinite(a) else 10.0

    order = np.argsort(np.abs(gammas), kind="stable")
    ok = [j for j in order if amp(gammas[j]) <= target]
    out = {key: k.hopf.value, "gamma": None, "amplitude_rms_bearing1": None, "peak_control_force_n": None,
           "within_force_limit": None}
    if not ok:
        return out
    j = ok[0]
    g_ok = float(gammas[j])
    toward0 = [i for i in (j - 1, j + 1) if 0 <= i < len(gammas) and abs(gammas[i]) < abs(g_ok)]
    if g_ok != 0.0 and toward0:
        g_bad = float(gammas[toward0[0]])
        g_ok = brentq(lambda g: amp(g) - target, g_bad, g_ok, xtol=1e-9 * abs(g_ok))
        if amp(g_ok) > target:  # brentq's root is on the bad side by up to xtol: step onto the good one
            g_ok += math.copysign(1e-9 * abs(g_ok), g_ok)
    ev = k.evaluate(np.array([g_ok]))
    f = float(ev["peak_control_force_n"][0])
    out.update(gamma=g_ok, amplitude_rms_bearing1=float(ev["amplitude_rms_bearing1"][0]), peak_control_force_n=f,
               within_force_limit=None if force_limit is None else bool(f <= force_limit))
    return out


def design_map(base: Scenario, request: DesignRequest) -> DesignMap:
    """The design chart over (key, gamma): Hopf curve, type-change curve, folds, amplitudes, forces, Bautin point."""
    r = request
    check_key(r.key, base)
    t0 = time.perf_counter()
    curve = hopf_curve(base, r.key, r.values)
    t1 = time.perf_counter()
    keys = [analyze_key(h, float(r.gammas[0]), float(r.gammas[-1]), offset_rpm=r.speed_offset_rpm, order=r.order,
                        actuator=r.actuator) for h in curve]
    t2 = time.perf_counter()
    evals = [k.evaluate(r.gammas) for k in keys]
    table = {name: np.array([e[name] for e in evals]) for name in evals[0]}
    t3 = time.perf_counter()
    c1 = np.array([k.c1_gamma0 for k in keys])
    bautin = [locate_bautin(base, r.key, curve[i], curve[i + 1])
              for i in range(len(curve) - 1) if np.sign(c1[i]) != np.sign(c1[i + 1])]
    t4 = time.perf_counter()
    timing = {"hopf_curve": t1 - t0, "reductions": t2 - t1, "grid": t3 - t2, "bautin": t4 - t3, "total": t4 - t0}
    return DesignMap(r, base.name, curve, keys, table, bautin, timing)
