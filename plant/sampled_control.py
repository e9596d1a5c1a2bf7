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

Layer 2 (actuator): may import layers 0-1 (jets, reduction core). The rotor's nonlinearity applies
:func:`monomial_transfer` to its cubic force and kappa is
:meth:`plant.rotor_cmr.CriticalPair.control_cubic_coefficient` (layer 4, rotor reduction).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plant.jets import JetSpace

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
