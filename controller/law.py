"""The control law: f_c = sat(gamma * u_yf**3, +-F_max) per actuator slot, delayed by N samples.

The bus carries two actuator slots. Both use ``gamma``, ``force_limit`` and ``delay_samples``
unless slot 2 has its own (``gamma2``, ``force_limit2``, ``delay_samples2``; None: as slot 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Largest force the ActuatorCommand frame can carry [N] (28-bit signed, 1e-6 N steps).
FORCE_LIMIT_MAX = 134.217727
GAMMA_MIN = -1e16
DELAY_MAX = 100_000


@dataclass(frozen=True)
class LawParams:
    """Cubic law parameters: gamma [N/m^3] (<= 0, hardening), F_max [N], delay N [samples].

    ``gamma``, ``force_limit``, ``delay_samples``: slot 1, and slot 2 unless it has its own.
    """

    gamma: float
    force_limit: float
    delay_samples: int = 0
    gamma2: float | None = None
    force_limit2: float | None = None
    delay_samples2: int | None = None

    def __post_init__(self) -> None:
        _check(self.gamma, self.force_limit, self.delay_samples, "")
        _check(self.slot_gamma[1], self.slot_force_limit[1], self.slot_delay[1], "2")

    @property
    def slot_gamma(self) -> tuple[float, float]:
        return self.gamma, self.gamma if self.gamma2 is None else self.gamma2

    @property
    def slot_force_limit(self) -> tuple[float, float]:
        return self.force_limit, self.force_limit if self.force_limit2 is None else self.force_limit2

    @property
    def slot_delay(self) -> tuple[int, int]:
        return self.delay_samples, self.delay_samples if self.delay_samples2 is None else self.delay_samples2


def _check(gamma: float, force_limit: float, delay_samples: int, slot: str) -> None:
    """ValueError naming the parameter (``slot`` "2": slot 2's own) outside its range."""
    if not (math.isfinite(gamma) and GAMMA_MIN <= gamma <= 0.0):
        raise ValueError(
            f"gamma{slot} must be a finite number in [{GAMMA_MIN:g}, 0] N/m^3 "
            f"(negative = hardening), got {gamma!r}"
        )
    if not (math.isfinite(force_limit) and 0.0 < force_limit <= FORCE_LIMIT_MAX):
        raise ValueError(
            f"force_limit{slot} must be in (0, {FORCE_LIMIT_MAX}] N, got {force_limit!r}"
        )
    if not (isinstance(delay_samples, int) and 0 <= delay_samples <= DELAY_MAX):
        raise ValueError(
            f"delay_samples{slot} must be an integer in [0, {DELAY_MAX}], "
            f"got {delay_samples!r}"
        )


@dataclass(frozen=True, slots=True)
class LawOutput:
    """Forces [N] of both actuators and whether each was clipped to +-F_max."""

    force: tuple[float, float]
    saturated: tuple[bool, bool]


_ZERO = LawOutput((0.0, 0.0), (False, False))


class CubicLaw:
    """Pure, deterministic law with an N-sample delay line (no clock, no I/O).

    :meth:`step` takes the displacements of sample k and returns the output computed
    from sample k - N (zero force for k < N). With N = 0 it returns the output of sample k.
    Slots with different delays each take their force from their own sample k - N_s.
    """

    __slots__ = ("params", "_line", "_pos", "_g1", "_g2", "_fmax1", "_fmax2", "_d1", "_d2", "_split")

    def __init__(self, params: LawParams) -> None:
        self.params = params
        self._g1, self._g2 = params.slot_gamma
        self._fmax1, self._fmax2 = params.slot_force_limit
        self._d1, self._d2 = params.slot_delay
        self._split = self._d1 != self._d2
        self.reset()

    def evaluate(self, u1: float, u2: float) -> LawOutput:
        """Undelayed law for one sample."""
        fmax1, fmax2 = self._fmax1, self._fmax2
        f1 = self._g1 * u1 * u1 * u1
        f2 = self._g2 * u2 * u2 * u2
        s1 = s2 = False
        if f1 > fmax1:
            f1, s1 = fmax1, True
        elif f1 < -fmax1:
            f1, s1 = -fmax1, True
        if f2 > fmax2:
            f2, s2 = fmax2, True
        elif f2 < -fmax2:
            f2, s2 = -fmax2, True
        return LawOutput((f1, f2), (s1, s2))

    def step(self, u1: float, u2: float) -> LawOutput:
        """Feed sample k, return the output for sample k - N (per slot when the delays differ)."""
        out = self.evaluate(u1, u2)
        line = self._line
        if not line:
            return out
        pos = self._pos
        n = len(line)
        if self._split:  # the line holds samples k - max(N_s) .. k
            line[pos] = out
            a, b = line[(pos - self._d1) % n], line[(pos - self._d2) % n]
            self._pos = (pos + 1) % n
            return LawOutput((a.force[0], b.force[1]), (a.saturated[0], b.saturated[1]))
        delayed = line[pos]
        line[pos] = out
        self._pos = (pos + 1) % n
        return delayed

    def reset(self) -> None:
        """Empty the delay line (the next N outputs are zero)."""
        n = max(self._d1, self._d2) + 1 if self._split else self._d1
        self._line = [_ZERO] * n
        self._pos = 0
