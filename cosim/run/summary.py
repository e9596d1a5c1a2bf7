"""The one definition of a run's summary figures: amplitude, frequency, growth, peak force and outcome.

Run, sweep, simulate and replay all call :func:`motion_summary` on the same columns (time, bearing 1's
relative motion, the equilibrium offset, the command force), so a run's summary and ``replay
--compare`` of its log agree to the last digit.
"""

from __future__ import annotations

import numpy as np

from plant.transient import CycleMeasurement, label_outcome, measure_cycle


def motion_summary(t: np.ndarray, relative1: np.ndarray, r_e: np.ndarray, clearance: float, *,
                   force: np.ndarray | None = None, contact: bool = False, reference: dict | None = None) -> dict:
    """Summary figures of one record.

    ``relative1``: bearing 1 journal-minus-foundation (2, n), m; ``r_e``: its equilibrium value (2,),
    m; ``force``: command force (2, n), N; ``reference``: the reference cycle's
    ``amplitude_rms_bearing1``, ``frequency_hz`` and ``stable`` (None: no reference).
    """
    n = len(t)
    steady: CycleMeasurement | None = None
    if n > 10:
        try:
            steady = measure_cycle(t, relative1, r_e, clearance)
        except ValueError:
            steady = None
    duration = float(t[-1] - t[0] + (t[1] - t[0])) if n > 1 else 0.0
    eps_max = float(np.max(np.hypot(*relative1)) / clearance) if n else None
    out = _figures(steady, duration, eps_max, contact, reference)
    if force is not None:
        f = np.asarray(force)
        out["control_force_peak_n"] = float(np.max(np.abs(f))) if n else 0.0
        out["control_force_rms_n"] = float(np.sqrt(np.mean(f * f))) if n else 0.0
    return out


def digest_summary(digest, *, contact: bool = False, reference: dict | None = None) -> dict:
    """:func:`motion_summary` of a run from its digest (cosim.run.digest.RunDigest): the same figures, from
    streaming statistics and the last periods kept at full resolution."""
    steady = digest.cycle(0)
    out = _figures(steady, digest.duration_s, float(digest.eps_max[0]) if digest.n else None, contact, reference)
    out["control_force_peak_n"] = digest.force_peak
    out["control_force_rms_n"] = digest.force_rms
    return out


def digest_bearings(digest) -> list[dict]:
    """:func:`bearing_summaries` from a run's digest."""
    out = []
    for k in range(digest.nb):
        m = digest.cycle(k)
        out.append({"bearing": k + 1, "amplitude_rms": m.amplitude_rms_bearing1 if m else None,
                    "eccentricity_max": float(digest.eps_max[k]) if digest.n else None})
    return out


def _figures(steady: CycleMeasurement | None, duration: float, eps_max: float | None, contact: bool,
             reference: dict | None) -> dict:
    ref = reference or {}
    outcome = label_outcome(steady, duration_s=duration, contact=contact,
                            reference_amplitude=ref.get("amplitude_rms_bearing1"),
                            reference_stable=ref.get("stable"), reference_frequency_hz=ref.get("frequency_hz"))
    return {
        "amplitude_rms_bearing1": steady.amplitude_rms_bearing1 if steady else None,
        "frequency_hz": steady.frequency_hz if steady else None,
        "growth_rate_per_s": steady.growth_rate_per_s if steady else None,
        # None when too few periods for an interval (JSON has no infinity)
        "growth_rate_ci95_per_s": steady.growth_rate_ci95_per_s
        if steady and np.isfinite(steady.growth_rate_ci95_per_s) else None,
        "periods": steady.periods if steady else 0,
        "eccentricity_max_bearing1": eps_max,
        "outcome": outcome.label,
        "outcome_kind": outcome.kind,
        "outcome_reason": outcome.reason,
    }


def bearing_summaries(t: np.ndarray, relative: np.ndarray, r_e: np.ndarray, clearances) -> list[dict]:
    """Per bearing: RMS amplitude about its equilibrium over the last whole periods (of c_r, None when the record
    has too few periods) and the largest eccentricity ratio; ``relative`` (n_bearings, 2, n), ``r_e``
    (n_bearings, 2), m."""
    out = []
    for k in range(relative.shape[0]):
        c = float(clearances[k])
        amp = None
        if len(t) > 10:
            try:
                amp = measure_cycle(t, relative[k], r_e[k], c).amplitude_rms_bearing1
            except ValueError:
                amp = None
        out.append({"bearing": k + 1, "amplitude_rms": amp,
                    "eccentricity_max": float(np.max(np.hypot(*relative[k])) / c) if len(t) else None})
    return out
