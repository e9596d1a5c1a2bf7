"""CMR of the rotor-foundation model: predicted limit cycles, fold of cycles, control design.

Amplitude convention: the critical eigenvector is scaled so that a cycle of normal-form amplitude
``a`` has, at first order, bearing 1 RMS relative motion a*c_r. Hence c1, d1 are in 1/s and
"amplitude_rms_bearing1" (measured through h(p), all orders) is close to a for small cycles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from plant.bearing import film_force
from plant.cmr import (
    CMRError,
    HopfProblem,
    OrderControl,
    Parameterization,
    amplitude_roots,
    critical_eigentriplet,
    fold_of_cycles,
    series_radius,
    solve_invariance,
    truncation_error,
)
from plant.equilibrium import Equilibrium, solve_equilibrium
from plant.jets import Jet, JetSpace
from plant.linear import critical_eigenvalue, eigenvalues, first_order_pencil, instability_speed, normalize_mode
from plant.model import RotorModel

RPM = 30.0 / np.pi
N_THETA = 256
FREQUENCY_TOLERANCE = 0.25  # |f / f_whirl - 1| beyond this: a series artefact, not the whirl cycle
UNCONVERGED_FRACTION = 0.1  # an estimated truncation error beyond this fraction of the RMS: not a prediction


def rotor_nonlinearity(model: RotorModel, eq: Equilibrium, gamma: float, *, actuator=None,
                       lam: complex | None = None) -> callable:
    """F(W(p)) of Eq. (3) as jets: bearing forces on the relative motion (Eq. 6) and gamma u_yf^3.

    ``actuator`` (a :class:`plant.sampled_control.SampledActuator`): the cubic force goes through its
    zero-order hold and N-sample delay, each monomial of it weighted by H(Lambda_k) at the critical
    eigenvalue ``lam`` (plant.sampled_control); None: a continuous actuator.
    """
    if actuator is not None and lam is None:
        raise ValueError("a sampled actuator needs the critical eigenvalue lam")
    n, nb = model.n_dof, model.n_bearings
    jd, fd = model.journal_dofs, model.foundation_dofs
    r_e = model.relative(eq.x)  # (n_bearings, 2)
    fy_dofs = model.actuator_dofs
    g = model.gamma_vector(gamma)
    speed = eq.speed_rad_s
    film = model.film_parameters()

    def F(space: JetSpace, w: np.ndarray) -> np.ndarray:
        def jet(rel: np.ndarray, const: np.ndarray) -> Jet:
            j = Jet(space, np.ascontiguousarray(rel.T))  # (size, n_bearings)
            j.coef[0] = const
            return j

        rx, rv = model.relative(w[:n]), model.relative(w[n:])  # (n_bearings, 2, size)
        y = jet(rx[:, 0], r_e[:, 0])
        z = jet(rx[:, 1], r_e[:, 1])
        vy = jet(rv[:, 0], np.zeros(nb))
        vz = jet(rv[:, 1], np.zeros(nb))
        fy, fz = film_force(film, y, z, vy, vz, speed)
        out = np.zeros((w.shape[0], space.size), dtype=complex)
        for b in range(nb):
            for comp, f in ((0, fy), (1, fz)):
                out[n + jd[b, comp]] += f.coef[:, b]
                if not model.grounded[b]:
                    out[n + fd[b, comp]] -= f.coef[:, b]
        if np.any(g != 0.0):
            u = Jet(space, w[fy_dofs].T.copy())
            u.coef[0] = eq.x[fy_dofs]
            fc = ((u * u * u) * g).coef
            if actuator is not None:
                from plant.sampled_control import monomial_transfer

                fc = fc * monomial_transfer(actuator, space, lam)[:, None]
            out[n + fy_dofs] += fc.T
        out[:, 0] = 0.0
        return out

    return F


@dataclass
class RotorReduction:
    """The CMR of the rotor at one speed and control gain."""

    model: RotorModel
    equilibrium: Equilibrium
    gamma: float
    param: Parameterization
    actuator: object = None  # the SampledActuator the cubic force went through (None: continuous)

    @property
    def speed_rad_s(self) -> float:
        return self.equilibrium.speed_rad_s

    @property
    def order(self) -> int:
        return self.param.order

    def truncated(self, order: int) -> RotorReduction:
        """This reduction cut at a lower odd ``order`` (identical to reducing at that order, no cost)."""
        return RotorReduction(self.model, self.equilibrium, self.gamma, self.param.truncated(order), self.actuator)

    def normal_form(self) -> dict[str, float]:
        a, ph = self.param.amplitude_coefficients, self.param.phase_coefficients
        d = {"b1": a[0], "b2": ph[0], "c1": a[1], "c2": ph[1]}
        if len(a) > 2:
            d.update(d1=a[2], d2=ph[2])
        return {k: float(v) for k, v in d.items()}

    def higher_coefficients(self) -> list[dict[str, float]]:
        """All resonant coefficients R_{1,(n+1,n)} (n = 1 .. (P-1)/2): a^(2n+1) terms of Eq. (24)."""
        return [{"power": 2 * k + 1, "re": r.real, "im": r.imag} for k, r in enumerate(self.param.resonant, 1)]

    def classification(self) -> str:
        return "supercritical" if self.param.resonant[0].real < 0 else "subcritical"

    def series_radius_amplitude(self) -> float | None:
        """Estimated radius of convergence of Eq. (24a) in normal-form amplitude a (None if P < 7)."""
        r = series_radius(self.param.amplitude_coefficients)
        return None if r is None else float(np.sqrt(r))

    def cycles(self, include_invalid: bool = False) -> list[PredictedCycle]:
        """The predicted cycles (roots of Eq. 24a). Impossible ones (see :attr:`PredictedCycle.invalid_reasons`:
        beyond the series radius, through the bearing wall, far from the whirl frequency) are dropped unless
        ``include_invalid``, in which case they come flagged."""
        out = [self.cycle(np.sqrt(s), stable) for s, stable in amplitude_roots(self.param.amplitude_coefficients)]
        self._estimate_errors(out)
        return out if include_invalid else [c for c in out if c.valid]

    def _estimate_errors(self, cycles: list[PredictedCycle]) -> None:
        """Each cycle's ``error_rms`` from the same cycle at orders P-4 and P-2 (truncations: no cost)."""
        if self.order < 7 or not cycles:
            return
        lower = [self.truncated(self.order - 4), self.truncated(self.order - 2)]
        roots = [np.sqrt([s for s, _ in amplitude_roots(r.param.amplitude_coefficients)]) for r in lower]
        for c in cycles:
            values = []
            for r, a in zip(lower, roots, strict=True):
                k = int(np.argmin(np.abs(a - c.a))) if a.size else -1
                same = k >= 0 and abs(a[k] - c.a) <= 0.25 * c.a + 1e-3  # the same root, moved a little
                values.append(r.cycle(float(a[k]), c.stable).amplitude_rms(0) if same else np.nan)
            if np.isnan(values[0]) and not np.isnan(values[1]):
                values = values[1:]  # a root born between P-4 and P-2: judge it on the last change alone
            c.error_history = [*values, c.amplitude_rms(0)]
            c.error_rms = truncation_error(c.error_history)

    def cycle(self, a: float, stable: bool | None = None) -> PredictedCycle:
        """The cycle of normal-form amplitude ``a`` mapped to physical coordinates through h(p)."""
        m = self.model
        theta = np.linspace(0.0, 2 * np.pi, N_THETA, endpoint=False)
        p1 = a * np.exp(1j * theta)
        n, nb = m.n_dof, m.n_bearings
        # rigid ground (foundation index -1) reads a journal DOF and is zeroed below
        fdofs = np.where(m.foundation_dofs < 0, m.journal_dofs, m.foundation_dofs).ravel()
        rows = np.concatenate([m.journal_dofs.ravel(), fdofs, n + m.journal_dofs.ravel(), n + fdofs])
        dev = self.param.evaluate(p1, rows)
        x_eq = self.equilibrium.x
        x_e = np.concatenate([x_eq[m.journal_dofs.ravel()], x_eq[fdofs]])
        k = 2 * nb
        disp = dev[: 2 * k] + x_e[:, None]
        vel = dev[2 * k :].copy()
        ground = np.repeat(m.grounded, 2)
        disp[k:][ground] = 0.0
        vel[k:][ground] = 0.0
        journal = disp[:k].reshape(nb, 2, -1)
        found = disp[k:].reshape(nb, 2, -1)
        s = a * a
        freq = float(np.polynomial.Polynomial(self.param.phase_coefficients)(s)) / (2 * np.pi)
        if stable is None:
            stable = bool(np.polynomial.Polynomial(self.param.amplitude_coefficients).deriv()(s) < 0)
        radius = self.series_radius_amplitude()
        return PredictedCycle(
            speed_rad_s=self.speed_rad_s, gamma=self.gamma, a=a, stable=stable, frequency_hz=freq, theta=theta,
            within_series_radius=None if radius is None else bool(a < radius),
            series_radius=radius, whirl_frequency_hz=float(self.param.lam.imag / (2 * np.pi)), order=self.order,
            journal=journal, foundation=found, journal_velocity=vel[:k].reshape(nb, 2, -1),
            foundation_velocity=vel[k:].reshape(nb, 2, -1), clearance=m.bearing.clearance,
            r_e=m.relative(self.equilibrium.x), actuator_bearings=m.actuator_bearings,
            clearances=m.clearances,
        )


@dataclass
class PredictedCycle:
    """A CMR-predicted limit cycle sampled uniformly in phase (= uniformly in time)."""

    speed_rad_s: float
    gamma: float
    a: float
    stable: bool
    frequency_hz: float
    theta: np.ndarray
    within_series_radius: bool | None  # False: amplitude beyond the ratio-test radius (less trustworthy)
    journal: np.ndarray  # (n_bearings, 2 [y, z], n_theta) absolute displacement, m
    foundation: np.ndarray  # (n_bearings, 2, n_theta), m (0 on rigid ground)
    journal_velocity: np.ndarray
    foundation_velocity: np.ndarray
    clearance: float  # bearing 1's c_r
    r_e: np.ndarray  # (n_bearings, 2) equilibrium relative displacement
    series_radius: float | None = None  # estimated radius of Eq. (24a) in a at this speed
    whirl_frequency_hz: float = float("nan")  # Im(lambda_1) / 2 pi at this speed
    order: int | None = None  # expansion order P of the reduction
    error_rms: float | None = None  # estimated error of amplitude_rms(0) (from lower truncations), c_r
    error_history: list[float] | None = None  # amplitude_rms(0) at orders P-4, P-2, P
    actuator_bearings: tuple[int, ...] = (0, 1)  # the bearing under each actuator
    clearances: np.ndarray | None = None  # every bearing's c_r (None: all equal to clearance)

    @property
    def relative(self) -> np.ndarray:
        return self.journal - self.foundation

    def _clearance(self, bearing: int) -> float:
        return self.clearance if self.clearances is None else float(self.clearances[bearing])

    @property
    def invalid_reasons(self) -> list[str]:
        """Why this root of the amplitude equation is not a cycle the series can vouch for (empty: valid):
        the reasons of :attr:`plausible`, and an estimated truncation error above 10 % of the amplitude."""
        reasons = self._implausible_reasons()
        if self.error_rms is not None and not self.error_rms <= UNCONVERGED_FRACTION * self.amplitude_rms(0):
            reasons.append(f"not converged in the order (estimated error {self.error_rms:.2g} c_r)")
        return reasons

    @property
    def plausible(self) -> bool:
        """Inside the series radius, inside the bearing, near the whirl frequency (convergence aside)."""
        return not self._implausible_reasons()

    def _implausible_reasons(self) -> list[str]:
        reasons = []
        if self.within_series_radius is False:
            reasons.append(f"outside the series radius (a = {self.a:.4g} >= {self.series_radius:.4g})")
        eps = max(self.eccentricity_max(0), self.eccentricity_max(1))
        if not np.isfinite(eps) or eps >= 1.0:
            reasons.append(f"eps_max = {eps:.4g} >= 1 (through the bearing wall)")
        f_w = self.whirl_frequency_hz
        if not np.isfinite(self.frequency_hz) or (
                np.isfinite(f_w) and abs(self.frequency_hz / f_w - 1.0) > FREQUENCY_TOLERANCE):
            reasons.append(f"frequency {self.frequency_hz:.4g} Hz is not near the whirl frequency {f_w:.4g} Hz")
        return reasons

    @property
    def valid(self) -> bool:
        return not self.invalid_reasons

    def amplitude_rms(self, bearing: int = 0) -> float:
        d = self.relative[bearing] - self.r_e[bearing][:, None]
        return float(np.sqrt(np.mean(np.sum(d * d, axis=0))) / self._clearance(bearing))

    def eccentricity(self, bearing: int = 0) -> np.ndarray:
        return np.hypot(*self.relative[bearing]) / self._clearance(bearing)

    def eccentricity_max(self, bearing: int = 0) -> float:
        return float(self.eccentricity(bearing).max())

    def control_force(self) -> np.ndarray:
        """gamma u_yf^3 at every actuated foundation over the cycle, N, shape (n_actuators, n_theta)."""
        g = np.asarray(self.gamma, dtype=float).reshape(-1, 1)
        return g * self.foundation[list(self.actuator_bearings), 0] ** 3

    def peak_control_force_n(self) -> float:
        return float(np.max(np.abs(self.control_force())))

    def to_dict(self) -> dict:
        return {
            "speed_rad_s": self.speed_rad_s,
            "amplitude_rms_bearing1": self.amplitude_rms(0),
            "eccentricity_max_bearing1": self.eccentricity_max(0),
            "frequency_hz": self.frequency_hz,
            "stable": self.stable,
            "normal_form_amplitude": self.a,
            "series_radius_amplitude": self.series_radius,
            "within_series_radius": self.within_series_radius,
            "whirl_frequency_hz": self.whirl_frequency_hz,
            "valid": self.valid,
            "invalid_reasons": self.invalid_reasons,
            "order": self.order,
            "error_rms_estimate": self.error_rms,
            "peak_control_force_n": self.peak_control_force_n(),
        }

    def state_at(self, k: int, model: RotorModel, reduction: RotorReduction) -> np.ndarray:
        """Full physical state on the cycle at phase index k (e.g. to start a simulation there)."""
        dev = reduction.param.evaluate(np.array([self.a * np.exp(1j * self.theta[k])]))[:, 0]
        return reduction.equilibrium.state + dev


def _gain(gamma) -> float | np.ndarray:
    """One gain for every actuator (a float), or one per actuator (an array)."""
    g = np.asarray(gamma, dtype=float)
    return float(g) if g.ndim == 0 else g


def _sigma_guess(model: RotorModel, eq: Equilibrium, gamma: float) -> complex:
    return critical_eigenvalue(eigenvalues(model, eq, gamma=gamma))


def reduce_rotor(model: RotorModel, speed_rad_s: float, *, order: int | None = 5, gamma: float | None = None,
                 x0: np.ndarray | None = None, sigma: complex | None = None,
                 equilibrium: Equilibrium | None = None, control: OrderControl | None = None,
                 actuator=None) -> RotorReduction:
    """The CMR of the rotor at ``speed_rad_s`` (Eqs. 11-24) at a fixed ``order``; ``equilibrium``: the one
    there, if known; ``actuator``: the sampled actuator of the cubic force (None: continuous, Eq. 10).

    ``order=None``: the lowest order (from ``control.first_order`` up) at which every valid predicted cycle's
    amplitude moves less than ``control.amplitude_tol`` (:func:`plant.cmr_convergence.converged_reduction`);
    the cycles then carry their estimated error.
    """
    gamma = model.gamma if gamma is None else _gain(gamma)
    if order is None:
        from plant.cmr_convergence import converged_reduction

        return converged_reduction(model, speed_rad_s, gamma=gamma, control=control or OrderControl(),
                                   x0=x0, sigma=sigma, equilibrium=equilibrium, actuator=actuator).reduction
    eq = solve_equilibrium(model, speed_rad_s, x0) if equilibrium is None else equilibrium
    A, B = first_order_pencil(model, eq, gamma)
    if sigma is None:
        sigma = _sigma_guess(model, eq, gamma)
    lam, phi, psi = critical_eigentriplet(A, B, sigma * (1 + 1e-7) + 1e-9j)
    phi_n = normalize_mode(model, phi)
    psi = psi / np.conj(np.conj(psi) @ (B @ phi_n))  # keep psi^H B phi = 1 after rescaling phi
    problem = HopfProblem(A, B, rotor_nonlinearity(model, eq, gamma, actuator=actuator, lam=lam), lam, phi_n, psi)
    return RotorReduction(model, eq, gamma, solve_invariance(problem, order), actuator)


@dataclass
class CMRStudy:
    """The CMR around omega_w: the reduction there, the predicted branch and the fold."""

    order: int
    gamma: float
    instability_speed_rad_s: float
    at_onset: RotorReduction
    branch: list[tuple[float, PredictedCycle]]  # (speed offset rpm, cycle), invalid cycles flagged
    fold: dict | None
    convergence: dict | None = None  # the adaptive order's report (None: fixed order)

    def to_dict(self) -> dict:
        red = self.at_onset
        return {
            "order": self.order,
            "gamma": self.gamma,
            "instability_speed_rad_s": self.instability_speed_rad_s,
            "instability_speed_rpm": self.instability_speed_rad_s * RPM,
            "normal_form": red.normal_form(),
            "resonant_coefficients": red.higher_coefficients(),
            "classification": red.classification(),
            "series_radius_amplitude": red.series_radius_amplitude(),
            "fold": self.fold,
            "branch": [{"speed_offset_rpm": off, **c.to_dict()} for off, c in self.branch],
            "convergence": self.convergence,
            "warnings": red.param.warnings,
        }


def predicted_branch(model: RotorModel, omega_w: float, offsets_rpm: np.ndarray, *, order: int, gamma: float,
                     x0: np.ndarray | None = None, actuator=None) -> list[tuple[float, PredictedCycle]]:
    """Predicted cycles at each speed offset, recomputing the reduction at every speed (invalid ones flagged)."""
    out = []
    sigma = None
    for off in offsets_rpm:
        red = reduce_rotor(model, omega_w + off / RPM, order=order, gamma=gamma, x0=x0, sigma=sigma,
                           actuator=actuator)
        x0, sigma = red.equilibrium.x, red.param.lam
        out.extend((float(off), c) for c in red.cycles(include_invalid=True))
    return out


def locate_fold(model: RotorModel, omega_w: float, onset: RotorReduction, *, order: int, gamma: float,
                iterations: int = 4, speed0: float | None = None, actuator=None) -> dict | None:
    """Fold of cycles: where the amplitude equation turns (g'(s) = 0), refined at the fold's own speed.

    ``speed0``: a first guess of the fold's speed (e.g. the fold at a lower order); the iteration then
    starts with a reduction there instead of at ``onset``.
    """
    found = fold_reduction(model, omega_w, onset, order=order, gamma=gamma, iterations=iterations,
                           speed0=speed0, actuator=actuator)
    return None if found is None else found[0]


def fold_reduction(model: RotorModel, omega_w: float, onset: RotorReduction, *, order: int, gamma: float,
                   iterations: int = 4, speed0: float | None = None,
                   tol_rad_s: float = 1e-8, actuator=None) -> tuple[dict, RotorReduction, float] | None:
    """:func:`locate_fold` plus the reduction at the fold's speed and d Re(lambda_1)/d Omega there."""
    red = onset
    if speed0 is not None:
        red = reduce_rotor(model, speed0, order=order, gamma=gamma, x0=onset.equilibrium.x, sigma=onset.param.lam,
                           actuator=actuator)
    fold = fold_of_cycles(red.param.amplitude_coefficients)
    if fold is None:
        return None
    speed = red.speed_rad_s
    slope = _b1_slope(model, speed, gamma, red)
    for _ in range(iterations):
        s_f, b1_f = fold
        # the speed at which b1 = Re(lambda_1) reaches b1_f (b1 is monotone near omega_w)
        speed_new = speed + (b1_f - red.param.lam.real) / slope
        if not np.isfinite(speed_new) or speed_new <= 0 or abs(speed_new - omega_w) > 0.5 * omega_w:
            return None
        step, speed = abs(speed_new - speed), speed_new
        red = reduce_rotor(model, speed, order=order, gamma=gamma, x0=red.equilibrium.x, sigma=red.param.lam,
                           actuator=actuator)
        fold = fold_of_cycles(red.param.amplitude_coefficients)
        if fold is None:
            return None
        if step < tol_rad_s:
            break
        slope = _b1_slope(model, speed, gamma, red)
    s_f, _ = fold
    cyc = red.cycle(np.sqrt(s_f), stable=False)
    return {
        "speed_offset_rpm": (speed - omega_w) * RPM,
        "speed_rad_s": speed,
        "amplitude_rms_bearing1": cyc.amplitude_rms(0),
        "eccentricity_max_bearing1": cyc.eccentricity_max(0),
        "normal_form_amplitude": float(np.sqrt(s_f)),
        "order": red.order,
    }, red, slope


def _b1_slope(model: RotorModel, speed: float, gamma: float, red: RotorReduction) -> float:
    h = 1e-4 * speed
    from plant.linear import growth_rate

    hi, _, _ = growth_rate(model, speed + h, red.equilibrium.x, gamma)
    lo, _, _ = growth_rate(model, speed - h, red.equilibrium.x, gamma)
    return (hi - lo) / (2 * h)


def cmr_study(model: RotorModel, *, order: int | None = None, gamma: float | None = None,
              offsets_rpm: np.ndarray | None = None, omega_w: float | None = None,
              control: OrderControl | None = None, actuator=None) -> CMRStudy:
    """The CMR at omega_w, the predicted branch over ``offsets_rpm`` and the fold of cycles.

    ``order=None`` (default) adapts the order to the fold and to every cycle until they stop moving
    (:mod:`plant.cmr_convergence`, tolerances and time budget in ``control``); an integer fixes it.
    ``actuator``: the cubic force through a sampled, delayed actuator (plant.sampled_control).
    """
    gamma = model.gamma if gamma is None else float(gamma)
    if omega_w is None:
        omega_w = instability_speed(model).speed_rad_s
    if offsets_rpm is None:
        offsets_rpm = np.arange(-20.0, 20.5, 1.0)
    offsets_rpm = np.asarray(offsets_rpm, dtype=float)
    if order is None:
        from plant.cmr_convergence import adaptive_study

        return adaptive_study(model, omega_w, offsets_rpm, gamma=gamma, control=control or OrderControl(),
                              actuator=actuator)
    onset = reduce_rotor(model, omega_w, order=order, gamma=gamma, actuator=actuator)
    branch = predicted_branch(model, omega_w, offsets_rpm, order=order, gamma=gamma, x0=onset.equilibrium.x,
                              actuator=actuator)
    fold = locate_fold(model, omega_w, onset, order=order, gamma=gamma, actuator=actuator)
    return CMRStudy(order, gamma, omega_w, onset, branch, fold)


# ---- control design (Sect. 2.2, Eq. 10) ---------------------------------------------------------
def coefficients_vs_gamma(model: RotorModel, omega_w: float, gammas: np.ndarray, *, order: int = 5,
                          actuator=None) -> np.ndarray:
    """c1 and d1 at omega_w for each gamma, shape (len(gammas), 2)."""
    out = []
    x0 = sigma = None
    for g in gammas:
        red = reduce_rotor(model, omega_w, order=order, gamma=float(g), x0=x0, sigma=sigma, actuator=actuator)
        x0, sigma = red.equilibrium.x, red.param.lam
        nf = red.normal_form()
        out.append((nf["c1"], nf.get("d1", np.nan)))
    return np.array(out)


def gamma_for_type_change(model: RotorModel, omega_w: float, *, order: int = 5, actuator=None) -> float:
    """The gamma at which c1 = 0 (sub- <-> super-critical). c1 is affine in gamma (gamma enters at cubic order)."""
    c = coefficients_vs_gamma(model, omega_w, np.array([0.0, -1e13]), order=order, actuator=actuator)[:, 0]
    slope = (c[1] - c[0]) / -1e13
    if slope == 0:
        raise CMRError("the control force does not change c1 for this model")
    return float(-c[0] / slope)


def gamma_for_target_amplitude(model: RotorModel, omega_w: float, offset_rpm: float, target_rms: float, *,
                               order: int = 5, gamma_max: float = -1e16, actuator=None) -> dict:
    """The weakest gamma (closest to 0) whose stable predicted cycle at ``offset_rpm`` has RMS <= target.

    Returns the gamma, the predicted cycle and its peak actuator force. Larger |gamma| always helps
    for a hardening (negative) gamma, so the amplitude is monotone and a bracketing root-find works.
    """
    if not 0 < target_rms < 1:
        raise CMRError(f"target amplitude {target_rms!r} must be in (0, 1) of the clearance")
    speed = omega_w + offset_rpm / RPM

    def amplitude(g: float) -> float:
        red = reduce_rotor(model, speed, order=order, gamma=g, actuator=actuator)
        stable = [c for c in red.cycles() if c.stable]
        return min((c.amplitude_rms(0) for c in stable), default=np.inf) if stable else np.inf

    if amplitude(0.0) <= target_rms:
        g = 0.0
    else:
        lo, hi = 0.0, -1e11
        while amplitude(hi) > target_rms:
            lo, hi = hi, hi * 4
            if hi < gamma_max:
                raise CMRError(f"no gamma down to {gamma_max:g} N/m^3 reaches RMS {target_rms} at {offset_rpm} rpm")
        g = brentq(lambda x: (amplitude(x) if np.isfinite(amplitude(x)) else 10.0) - target_rms, hi, lo, rtol=1e-6)
    red = reduce_rotor(model, speed, order=order, gamma=g, actuator=actuator)
    stable = [c for c in red.cycles() if c.stable]
    cyc = min(stable, key=lambda c: c.amplitude_rms(0)) if stable else None
    return {
        "gamma": float(g),
        "speed_offset_rpm": offset_rpm,
        "target_amplitude_rms_bearing1": target_rms,
        "cycle": None if cyc is None else cyc.to_dict(),
        "peak_control_force_n": None if cyc is None else cyc.peak_control_force_n(),
    }
