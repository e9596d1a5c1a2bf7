"""The verdict of a record -- whirl, whip, decay, contact or undetermined -- from the evidence, never from a guess.

Oil whip is the absence of a stable cycle below the wall (Sect. 1; a sub-critical Hopf point, or a stable cycle
lost at a fold of cycles), so a record can say "whip" only when that absence is shown: the orbit reached the
wall, or the reference (:mod:`plant.exact_cycle`: the branch born at the Hopf point followed to the wall) finds no
stable cycle at the run's speed above the run's amplitude while the run grows. A growth that slows on its way to a
stable reference cycle is whirl, approaching; a growth that cannot yet be told is "undetermined: run longer than
N s", with N from the growth and its change. :func:`label_outcome` is the one test of run, simulate, sweep,
replay (``plant.transient.label_outcome``).

Layer 6 (studies): may import layers 0-6 (everything below, and other studies).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

#: |growth| below this (1/s) counts as a steady cycle; linear rates near omega_w are ~1e-2 1/s
GROWTH_THRESHOLD_PER_S = 2e-3
#: a run within this relative amplitude of a stable reference cycle sits on it
ON_REFERENCE_TOLERANCE = 0.05
#: smaller RMS amplitudes (of c_r) count as decayed to the equilibrium
DECAYED_AMPLITUDE = 1e-4
#: the eccentricity ratio at which a run stops in contact (the FMU's and the transient's limit)
CONTACT_ECCENTRICITY = 0.98


class Measured(Protocol):
    """What the verdict reads of a record (plant.transient.CycleMeasurement)."""

    amplitude_rms_bearing1: float
    eccentricity_max_bearing1: float
    growth_rate_per_s: float
    growth_rate_ci95_per_s: float
    growth_change_per_s2: float
    growth_change_ci95_per_s2: float


@dataclass(frozen=True)
class Outcome:
    """whirl / whip / decay / contact / undetermined, with the evidence behind it."""

    label: str  # e.g. "limit cycle (whirl)", "growing (whip)", "undetermined: run longer than 6 s"
    kind: str  # whirl, whip, decay, contact, undetermined (the short form a sweep tabulates)
    reason: str
    settles_at: float | None = None  # the RMS amplitude (of c_r) a whirl settles at (the reference's when known)
    run_longer_s: float | None = None  # undetermined: the duration that would tell


@dataclass(frozen=True)
class _Evidence:
    """The record's numbers and the reference's, with the tests the rules share."""

    m: Measured
    duration: float
    G: float
    ref_amplitude: float | None  # the stable reference cycle (None: none known)
    stable_cycles: tuple[float, ...]  # every stable cycle the reference knows at this speed
    complete: bool  # those are all the stable cycles on the branch below the wall

    @property
    def a(self) -> float:
        return self.m.amplitude_rms_bearing1

    @property
    def growing(self) -> bool:
        return self.m.growth_rate_per_s - self.m.growth_rate_ci95_per_s > self.G

    @property
    def decaying(self) -> bool:
        return self.m.growth_rate_per_s + self.m.growth_rate_ci95_per_s < -self.G

    @property
    def growth_slowing(self) -> bool:
        return self.m.growth_rate_per_s > 0 and self.m.growth_change_per_s2 + self.m.growth_change_ci95_per_s2 < 0

    @property
    def decay_slowing(self) -> bool:
        return self.m.growth_rate_per_s < 0 and self.m.growth_change_per_s2 - self.m.growth_change_ci95_per_s2 > 0

    def no_stable_cycle_above(self) -> bool:
        """The reference shows that no stable cycle exists at this speed at or above the run's amplitude."""
        return self.complete and all(s < self.a * (1.0 - ON_REFERENCE_TOLERANCE) for s in self.stable_cycles)

    def time_to_wall(self) -> float:
        """Seconds for the orbit to reach contact at the present growth (a circular orbit about its centre)."""
        g = self.m.growth_rate_per_s
        a_wall = self.a + max(CONTACT_ECCENTRICITY - self.m.eccentricity_max_bearing1, 0.0)
        return float(np.log(a_wall / self.a) / g) if g > 0 else float("inf")

    def time_to_settle(self) -> float:
        """Seconds until the growth vanishes at its present rate of change (inf when it is not changing sign)."""
        g, c = self.m.growth_rate_per_s, self.m.growth_change_per_s2
        return float(-g / c) if g * c < 0 else float("inf")


def label_outcome(m: Measured | None, *, duration_s: float, contact: bool = False,
                  reference_amplitude: float | None = None, reference_stable: bool | None = None,
                  reference_frequency_hz: float | None = None,
                  reference_cycles: Sequence[dict] | None = None, reference_complete: bool = False,
                  threshold_per_s: float = GROWTH_THRESHOLD_PER_S) -> Outcome:
    """The one outcome test of run, simulate, sweep and replay (module docstring).

    ``m``: the record's measurement (None: fewer than two whole periods); ``reference_amplitude``,
    ``reference_stable``, ``reference_frequency_hz``: the reference cycle the run is compared with;
    ``reference_cycles``: every cycle the reference knows at this speed (``amplitude_rms_bearing1``, ``stable``);
    ``reference_complete``: they are every cycle on the branch born at the Hopf point below the wall.

    Evidence, in order: contact with the wall; a decayed amplitude; a run within ``ON_REFERENCE_TOLERANCE`` of a
    stable reference cycle that is not significantly growing, or whose growth is slowing (a sampled actuator's
    run converges on a cycle next to the reference), and one that grows there but would need longer than the
    record to leave the band ("undetermined"); a run moving toward a stable reference cycle with its growth (or
    decay) slowing ("whirl, approaching"), or not yet slowing ("undetermined"); a significant growth (95 %
    interval over whole periods above ``threshold_per_s``) is whip only when the reference shows no stable cycle
    above the run's amplitude, else "undetermined" with the time to the wall or to the growth's end; a
    significant decay is decay; a growth rate within +-``threshold_per_s`` is a steady cycle (whirl); an interval
    that straddles a threshold says "undetermined" with the duration at which it would not (the half width
    shrinks as T^-3/2).
    """
    if contact:
        return Outcome("contact (whip)", "contact", "a journal reached the bearing wall")
    if m is None:
        need = 2.0 * duration_s if not reference_frequency_hz else max(2.0 * duration_s, 8.0 / reference_frequency_hz)
        return Outcome(f"undetermined: run longer than {_nice(need)} s", "undetermined",
                       "fewer than two whole periods in the record", run_longer_s=need)
    if m.amplitude_rms_bearing1 < DECAYED_AMPLITUDE:
        return Outcome("decay", "decay", f"RMS {m.amplitude_rms_bearing1:.2g} c_r < {DECAYED_AMPLITUDE:g} c_r")
    known = [c for c in (reference_cycles or []) if c.get("stable") and c.get("amplitude_rms_bearing1")]
    stable = tuple(float(c["amplitude_rms_bearing1"]) for c in known)
    ref_a = reference_amplitude if reference_stable and reference_amplitude else None
    if ref_a is not None:
        stable += (float(ref_a),)
    ev = _Evidence(m, duration_s, threshold_per_s, ref_a, stable, bool(reference_complete))
    if ref_a is not None:
        out = _near_reference(ev)
        if out is not None:
            return out
    return _from_growth(ev)


def _near_reference(ev: _Evidence) -> Outcome | None:
    """On, or on the way to, the stable reference cycle (None: neither)."""
    m, ref_a, tol = ev.m, ev.ref_amplitude, ON_REFERENCE_TOLERANCE
    assert ref_a is not None
    g = m.growth_rate_per_s
    off = ev.a / ref_a - 1.0
    interval = _interval_text(g, m.growth_rate_ci95_per_s)
    where = f"{off * 100:+.2f} % from the stable reference cycle"
    if abs(off) <= tol:
        if g - m.growth_rate_ci95_per_s <= ev.G or ev.growth_slowing:
            why = "" if g - m.growth_rate_ci95_per_s <= ev.G else f", slowing by {-m.growth_change_per_s2:.1e} 1/s^2"
            return Outcome("limit cycle (whirl)", "whirl", f"{where}; {interval}{why}", settles_at=ref_a)
        # growing and not yet visibly slowing, but next to an attracting cycle: a run converging on it
        # (or on a cycle beside it) slows down within a few of its time constants, a whip leaves the band
        t_exit = float(np.log((1.0 + tol) / (1.0 + off)) / g)
        if t_exit > ev.duration:
            need = min(2.0 * ev.duration, t_exit)
            return Outcome(f"undetermined: run longer than {_nice(need)} s", "undetermined",
                           f"{where}; {interval}, not yet slowing; at this rate it would leave the {tol:.0%} band "
                           f"after {_nice(t_exit)} s", run_longer_s=need)
        return None
    toward = (off < 0 < g) or (g < 0 < off)
    if not toward or not (ev.growing or ev.decaying):
        return None
    edge = (1.0 - tol) if off < 0 else (1.0 + tol)
    t_band = float(np.log(edge * ref_a / ev.a) / g)
    if ev.growth_slowing or ev.decay_slowing:
        return Outcome("limit cycle (whirl), approaching", "whirl",
                       f"{where}, moving toward it; {interval}, {'growth' if g > 0 else 'decay'} slowing by "
                       f"{abs(m.growth_change_per_s2):.1e} 1/s^2; within {tol:.0%} of it in about "
                       f"{_nice(t_band)} s at the present rate", settles_at=ref_a)
    need = ev.duration + t_band
    return Outcome(f"undetermined: run longer than {_nice(need)} s", "undetermined",
                   f"{where}, moving toward it; {interval}, not yet slowing: it reaches the {tol:.0%} band in about "
                   f"{_nice(t_band)} s at this rate", run_longer_s=need)


def _from_growth(ev: _Evidence) -> Outcome:
    """The growth rate's verdict, whip only with the reference's evidence (:func:`label_outcome`)."""
    m, G = ev.m, ev.G
    g, h = m.growth_rate_per_s, m.growth_rate_ci95_per_s
    interval = _interval_text(g, h)
    if ev.growing:
        if ev.no_stable_cycle_above():
            return Outcome("growing (whip)", "whip", f"{interval} > {G:g}, and the reference finds no stable cycle "
                           f"at this speed above RMS {ev.a:.3g} c_r below the wall")
        if ev.growth_slowing and np.isfinite(ev.time_to_settle()):
            t = ev.time_to_settle()
            need = ev.duration + 2.0 * t
            return Outcome(f"undetermined: run longer than {_nice(need)} s", "undetermined",
                           f"{interval} > {G:g} but slowing by {-m.growth_change_per_s2:.1e} 1/s^2 (it would vanish "
                           f"in about {_nice(t)} s); no reference says whether a stable cycle is ahead",
                           run_longer_s=need)
        t = ev.time_to_wall()
        need = ev.duration + t
        return Outcome(f"undetermined: run longer than {_nice(need)} s", "undetermined",
                       f"{interval} > {G:g}, not slowing; no reference shows that no stable cycle is ahead, and at "
                       f"this rate the orbit reaches the wall in about {_nice(t)} s", run_longer_s=need)
    if ev.decaying:
        return Outcome("decay", "decay", f"{interval} < {-G:g}")
    if g - h >= -G and g + h <= G:
        return Outcome("limit cycle (whirl)", "whirl", f"{interval} within +-{G:g}", settles_at=ev.a)
    # the fit spans the second half of the record, so its window grows with the duration
    needed = abs(abs(g) - G)
    factor = 4.0 if needed <= 0 or not np.isfinite(h) else float(np.clip((h / needed) ** (2 / 3), 1.5, 100.0))
    tell = "cannot be told from" if not np.isfinite(h) else "straddles"
    return Outcome(f"undetermined: run longer than {_nice(ev.duration * factor)} s", "undetermined",
                   f"{interval} {tell} +-{G:g}", run_longer_s=ev.duration * factor)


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
