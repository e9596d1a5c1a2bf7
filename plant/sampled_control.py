"""The sampled actuator in the reduction: zero-order hold and an N-sample delay on the cubic force (Eq. 10).

A digital controller samples u_yf at t_k = k T (T = 1/f_s), computes gamma u_yf(t_{k-N})^3 and holds it
over [t_k, t_k + T). For a signal e^{s t} this sample-delay-hold chain has the describing function

    H(s) = e^{-s N T} (1 - e^{-s T}) / (s T),        H(i w) = e^{-i w tau} sinc(w T / 2),  tau = (N + 1/2) T,

(the hold's own T/2 lag plus the N-sample delay; aliases of the force's harmonics fall far from the
whirl frequency at kHz rates and are left out). On the center manifold (Eq. 17) every monomial
p1^k1 p2^k2 of the force evolves, under the linear flow, as e^{Lambda_k t} with
Lambda_k = k1 lambda + k2 conj(lambda), so the sampled force is the continuous one with each monomial
coefficient multiplied by H(Lambda_k). At cubic order this is exact: the linear part carries no gamma
(u_yf = 0 at equilibrium), and the control's share of R_{1,(2,1)} (Eq. 23a) is

    R_21 = R_21(gamma = 0) + gamma kappa H(Lambda_21),   kappa = sum_b conj(psi_{v,fy_b}) 3 phi_fy_b^2 conj(phi_fy_b),

so c1 = Re R_21 stays affine in gamma, its slope turned by the phase factor at the whirl frequency.
At order 5 and above the linear-flow timing p(t - tau) = e^{-lambda tau} p(t) neglects the
amplitude-dependent frequency shift over one lag, a relative error O(c2 a^2 tau).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plant.cmr import HopfProblem, Nonlinearity, critical_eigentriplet, solve_invariance, solve_invariance_many
from plant.equilibrium import Equilibrium, solve_equilibrium
from plant.jets import JetSpace
from plant.linear import critical_eigenvalue, eigenvalues, first_order_pencil, normalize_mode
from plant.model import RotorModel
from plant.rotor_cmr import RotorReduction, reduce_rotor, rotor_nonlinearity

SAMPLE_RATE_RANGE_HZ = (10.0, 1e6)
DELAY_SAMPLES_MAX = 100_000


@dataclass(frozen=True)
class SampledActuator:
    """A digital actuator: sample rate f_s [Hz] and N whole samples of delay before the hold."""

    sample_rate_hz: float
    delay_samples: int = 0

    def __post_init__(self) -> None:
        lo, hi = SAMPLE_RATE_RANGE_HZ
        f = self.sample_rate_hz
        if isinstance(f, bool) or not isinstance(f, int | float) or not math.isfinite(f) or not lo <= f <= hi:
            raise ValueError(f"sample rate = {f!r} Hz is outside its allowed range [{lo:g}, {hi:g}] Hz")
        n = self.delay_samples
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or not 0 <= n <= DELAY_SAMPLES_MAX:
            raise ValueError(f"delay samples = {n!r} must be an integer in [0, {DELAY_SAMPLES_MAX}]")

    @property
    def period_s(self) -> float:
        return 1.0 / self.sample_rate_hz

    @property
    def lag_s(self) -> float:
        """tau = (N + 1/2) / f_s: the delay plus the hold's mean lag."""
        return (self.delay_samples + 0.5) / self.sample_rate_hz

    def transfer(self, s: complex | np.ndarray) -> complex | np.ndarray:
        """H(s) = e^{-s N T} (1 - e^{-s T}) / (s T), with H(0) = 1 (vectorized over s)."""
        s = np.asarray(s, dtype=complex)
        x = s * self.period_s
        small = np.abs(x) < 1e-6
        hold = np.where(small, 1.0 - x / 2 + x * x / 6, -np.expm1(-x) / np.where(small, 1.0, x))
        out = np.exp(-s * self.delay_samples * self.period_s) * hold
        return complex(out) if out.ndim == 0 else out

    def phase_factor(self, omega_rad_s: float) -> complex:
        """H(i w): the factor on the control's share of the resonant cubic coefficient at whirl frequency w."""
        return complex(self.transfer(1j * omega_rad_s))

    def to_dict(self) -> dict:
        return {"sample_rate_hz": self.sample_rate_hz, "delay_samples": int(self.delay_samples),
                "lag_s": self.lag_s}


def monomial_transfer(actuator: SampledActuator | None, space: JetSpace, lam: complex) -> np.ndarray:
    """H(Lambda_k) for every monomial k of ``space`` (ones for an ideal, continuous actuator)."""
    if actuator is None:
        return np.ones(space.size, dtype=complex)
    ex = space.exponents
    return np.asarray(actuator.transfer(ex[:, 0] * lam + ex[:, 1] * np.conj(lam)), dtype=complex).reshape(-1)


def sampled_control_nonlinearity(model: RotorModel, eq: Equilibrium, gamma: float, lam: complex,
                                 actuator: SampledActuator | None) -> Nonlinearity:
    """F(W(p)) of Eq. (3): bearing forces plus the cubic force through ``actuator`` (rotor_nonlinearity's)."""
    return rotor_nonlinearity(model, eq, gamma, actuator=actuator, lam=lam)


@dataclass
class CriticalPair:
    """The gamma-independent linear part at one speed: equilibrium, pencil and critical eigentriplet.

    The cubic actuator adds nothing to it (u_yf = 0 at equilibrium), so one CriticalPair serves every
    gamma and every actuator at that speed.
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
        """kappa = dR_21/dgamma for a continuous actuator: the control's share of R_{1,(2,1)} per unit gamma."""
        m = self.model
        fy = m.foundation_dofs[:, 0]
        u = self.phi[fy]
        return complex(np.sum(np.conj(self.psi[m.n_dof + fy]) * 3.0 * u * u * np.conj(u)))

    def reductions(self, gammas, order: int, actuator: SampledActuator | None = None) -> list[RotorReduction]:
        """:meth:`reduction` at each of ``gammas``, sharing the shifted systems' LU factorizations."""
        Fs = [sampled_control_nonlinearity(self.model, self.equilibrium, float(g), self.lam, actuator) for g in gammas]
        problem = HopfProblem(self.A, self.B, Fs[0], self.lam, self.phi, self.psi)
        return [RotorReduction(self.model, self.equilibrium, float(g), param, actuator)
                for g, param in zip(gammas, solve_invariance_many(problem, Fs, order), strict=True)]

    def reduction(self, gamma: float, order: int, actuator: SampledActuator | None = None) -> RotorReduction:
        """The CMR (Eqs. 18-23) at this speed for control gain ``gamma`` applied through ``actuator``."""
        F = sampled_control_nonlinearity(self.model, self.equilibrium, float(gamma), self.lam, actuator)
        problem = HopfProblem(self.A, self.B, F, self.lam, self.phi, self.psi)
        return RotorReduction(self.model, self.equilibrium, float(gamma), solve_invariance(problem, order), actuator)


def critical_pair(model: RotorModel, speed_rad_s: float, *, x0: np.ndarray | None = None,
                  sigma: complex | None = None) -> CriticalPair:
    """Equilibrium, pencil and critical eigentriplet at ``speed_rad_s`` (as plant.rotor_cmr.reduce_rotor)."""
    eq = solve_equilibrium(model, speed_rad_s, x0)
    A, B = first_order_pencil(model, eq, 0.0)
    if sigma is None:
        sigma = critical_eigenvalue(eigenvalues(model, eq, gamma=0.0))
    lam, phi, psi = critical_eigentriplet(A, B, sigma * (1 + 1e-7) + 1e-9j)
    phi_n = normalize_mode(model, phi)
    psi = psi / np.conj(np.conj(psi) @ (B @ phi_n))
    return CriticalPair(model, eq, A, B, lam, phi_n, psi)


def reduce_rotor_sampled(model: RotorModel, speed_rad_s: float, *, gamma: float, order: int = 11,
                         actuator: SampledActuator | None = None, x0: np.ndarray | None = None) -> RotorReduction:
    """The CMR of the rotor with the cubic force applied through a sampled, delayed actuator."""
    return reduce_rotor(model, speed_rad_s, order=order, gamma=gamma, actuator=actuator, x0=x0)


def sampled_reference_cycle(model: RotorModel, speed_rad_s: float, gamma: float, *, order: int = 11,
                            sample_rate_hz: float | None = None, delay_samples: int = 0):
    """The reference limit cycle of a run whose controller samples at ``sample_rate_hz`` with N samples delay.

    Returns (chosen cycle or None, all predicted cycles), chosen like cosim.run.reference.reference_cycle:
    the smallest stable cycle, else the smallest one. ``sample_rate_hz=None`` is the continuous actuator.
    """
    act = None if sample_rate_hz is None else SampledActuator(float(sample_rate_hz), int(delay_samples))
    cycles = reduce_rotor_sampled(model, speed_rad_s, gamma=gamma, order=order, actuator=act).cycles()
    stable = [c for c in cycles if c.stable]
    chosen = min(stable, key=lambda c: c.a) if stable else (min(cycles, key=lambda c: c.a) if cycles else None)
    return chosen, cycles
