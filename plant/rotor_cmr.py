"""CMR of the rotor-foundation model at one speed and a fixed order: the reduction and its predicted cycles.

The rotor's nonlinearity F(W(p)) of Eq. (3) (bearing forces, Eqs. 5-9, and the cubic control force of
Eq. 10, through the sampled actuator if one is given) goes into the invariance equation of
:mod:`plant.cmr` (Eqs. 11-24); a :class:`RotorReduction` maps the roots of Eq. (24a) to physical cycles
through h(p) (Eqs. 17a, 13). Everything here is at the order it is given: raising the order until the
cycles converge is :mod:`plant.cmr_convergence`.

Amplitude convention: the critical eigenvector is scaled so that a cycle of normal-form amplitude
``a`` has, at first order, bearing 1 RMS relative motion a*c_r. Hence c1, d1 are in 1/s and
"amplitude_rms_bearing1" (measured through h(p), all orders) is close to a for small cycles.

Layer 4 (rotor reduction): may import layers 0-3 (jets, reduction core, actuator, model).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plant.bearing import film_force
from plant.cmr import (
    HopfProblem,
    Parameterization,
    amplitude_roots,
    check_order,
    critical_eigentriplet,
    series_radius,
    solve_invariance,
    solve_invariance_many,
    truncation_error,
)
from plant.equilibrium import Equilibrium, solve_equilibrium
from plant.jets import Jet, JetSpace
from plant.linear import critical_eigenvalue, eigenvalues, first_order_pencil, normalize_mode
from plant.model import RotorModel
from plant.sampled_control import SampledActuator, monomial_transfer
from plant.units import RPM_PER_RAD_S

RPM = RPM_PER_RAD_S  # rpm per rad/s (plant.units)
N_THETA = 256
FREQUENCY_TOLERANCE = 0.25  # |f / f_whirl - 1| beyond this: a series artefact, not the whirl cycle
UNCONVERGED_FRACTION = 0.1  # an estimated truncation error beyond this fraction of the RMS: not a prediction


def rotor_nonlinearity(model: RotorModel, eq: Equilibrium, gamma: float, *,
                       actuator: SampledActuator | None = None, lam: complex | None = None) -> callable:
    """F(W(p)) of Eq. (3) as jets: bearing forces on the relative motion (Eq. 6) and gamma u_yf^3.

    ``actuator``: the cubic force goes through its zero-order hold and N-sample delay, each monomial of it
    weighted by H(Lambda_k) at the critical eigenvalue ``lam`` (plant.sampled_control); None: a continuous
    actuator.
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
    actuator: SampledActuator | None = None  # what the cubic force went through (None: continuous)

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
        """The largest |gamma u_yf^3| over the cycle and the actuators, N (0 without actuators)."""
        f = self.control_force()
        return float(np.max(np.abs(f))) if f.size else 0.0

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


def reduce_rotor(model: RotorModel, speed_rad_s: float, *, order: int = 5, gamma: float | None = None,
                 x0: np.ndarray | None = None, sigma: complex | None = None,
                 equilibrium: Equilibrium | None = None, actuator: SampledActuator | None = None) -> RotorReduction:
    """The CMR of the rotor at ``speed_rad_s`` (Eqs. 11-24) at the fixed, odd ``order``.

    ``equilibrium``: the one there, if known (else solved from ``x0``); ``sigma``: a guess of the critical
    eigenvalue; ``actuator``: the sampled actuator of the cubic force (None: continuous, Eq. 10). The
    order that makes the cycles converge: :func:`plant.cmr_convergence.converged_reduction`.
    """
    order = check_order(order)  # before any work (None is not "adaptive" here)
    gamma = model.gamma if gamma is None else _gain(gamma)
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
class CriticalPair:
    """The gamma-independent linear part at one speed: equilibrium, pencil and critical eigentriplet.

    The cubic actuator adds nothing to it (u_yf = 0 at equilibrium), so one CriticalPair serves every
    gamma and every actuator at that speed (the design map's reductions, :mod:`plant.design`).
    """

    model: RotorModel
    equilibrium: Equilibrium
    A: object
    B: object
    lam: complex
    phi: np.ndarray  # normalized: bearing 1 RMS c_r per unit normal-form amplitude (plant.linear.normalize_mode)
    psi: np.ndarray  # psi^H B phi = 1

    @property
    def speed_rad_s(self) -> float:
        return self.equilibrium.speed_rad_s

    def control_cubic_coefficient(self) -> complex:
        """kappa = dR_21/dgamma for a continuous actuator: the control's share of R_{1,(2,1)} per unit gamma
        (Eq. 23a; :mod:`plant.sampled_control` multiplies it by H(Lambda_21))."""
        m = self.model
        fy = m.foundation_dofs[:, 0]
        u = self.phi[fy]
        return complex(np.sum(np.conj(self.psi[m.n_dof + fy]) * 3.0 * u * u * np.conj(u)))

    def _nonlinearity(self, gamma: float, actuator: SampledActuator | None):
        return rotor_nonlinearity(self.model, self.equilibrium, gamma, actuator=actuator, lam=self.lam)

    def reductions(self, gammas, order: int, actuator: SampledActuator | None = None) -> list[RotorReduction]:
        """:meth:`reduction` at each of ``gammas``, sharing the shifted systems' LU factorizations."""
        Fs = [self._nonlinearity(float(g), actuator) for g in gammas]
        problem = HopfProblem(self.A, self.B, Fs[0], self.lam, self.phi, self.psi)
        return [RotorReduction(self.model, self.equilibrium, float(g), param, actuator)
                for g, param in zip(gammas, solve_invariance_many(problem, Fs, order), strict=True)]

    def reduction(self, gamma: float, order: int, actuator: SampledActuator | None = None) -> RotorReduction:
        """The CMR (Eqs. 18-23) at this speed for control gain ``gamma`` applied through ``actuator``."""
        problem = HopfProblem(self.A, self.B, self._nonlinearity(float(gamma), actuator), self.lam, self.phi, self.psi)
        return RotorReduction(self.model, self.equilibrium, float(gamma), solve_invariance(problem, order), actuator)


def critical_pair(model: RotorModel, speed_rad_s: float, *, x0: np.ndarray | None = None,
                  sigma: complex | None = None) -> CriticalPair:
    """Equilibrium, pencil and critical eigentriplet at ``speed_rad_s`` (as :func:`reduce_rotor`, gamma = 0)."""
    eq = solve_equilibrium(model, speed_rad_s, x0)
    A, B = first_order_pencil(model, eq, 0.0)
    if sigma is None:
        sigma = critical_eigenvalue(eigenvalues(model, eq, gamma=0.0))
    lam, phi, psi = critical_eigentriplet(A, B, sigma * (1 + 1e-7) + 1e-9j)
    phi_n = normalize_mode(model, phi)
    psi = psi / np.conj(np.conj(psi) @ (B @ phi_n))
    return CriticalPair(model, eq, A, B, lam, phi_n, psi)


def sampled_reference_cycle(model: RotorModel, speed_rad_s: float, gamma: float, *, order: int = 11,
                            sample_rate_hz: float | None = None, delay_samples: int = 0):
    """The reference limit cycle of a run whose controller samples at ``sample_rate_hz`` with N samples delay.

    Returns (chosen cycle or None, all predicted cycles), chosen by the rule of the run's reference
    (cosim's reference_cycle): the smallest stable cycle, else the smallest one. ``sample_rate_hz=None`` is the
    continuous actuator.
    """
    act = None if sample_rate_hz is None else SampledActuator(float(sample_rate_hz), int(delay_samples))
    cycles = reduce_rotor(model, speed_rad_s, order=order, gamma=gamma, actuator=act).cycles()
    stable = [c for c in cycles if c.stable]
    chosen = min(stable, key=lambda c: c.a) if stable else (min(cycles, key=lambda c: c.a) if cycles else None)
    return chosen, cycles
