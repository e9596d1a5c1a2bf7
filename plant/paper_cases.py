"""The numerics behind the paper's Figs. 3-8, as data (reports/paper.py draws and writes them).

Each function takes a model (or scenario) and returns plain arrays and dicts; nothing here writes a
file or draws.

Layer 6 (studies): may import layers 0-6 (everything below, and other studies).
"""

from __future__ import annotations

import numpy as np

from plant.bearing import film_force
from plant.fold import locate_fold
from plant.model import RotorModel
from plant.operating_point import OperatingPoint, rpm_to_rad_s
from plant.rotor_cmr import reduce_rotor
from plant.rotor_continuation import continue_rotor_cycles
from plant.transient import measure_cycle, simulate_transient, start_state_at


def cmr_vs_continuation(model: RotorModel, omega_w: float, max_cycles: int) -> dict:
    """Fig. 3: the continued branch, the CMR (P = 11) at a dozen of its speeds, folds, and their agreement.

    ``agree`` rows: (|dOmega| rpm, relative amplitude error, same stability, within the series radius).
    Each continued point is matched with the CMR cycle of its own stability when the CMR has one
    (else the nearest, and the row counts as a stability disagreement).
    """
    br = continue_rotor_cycles(model, omega_w=omega_w, max_steps=max_cycles, p_range_rpm=(-15.0, 15.0))
    cmr_rows, agree = [], []
    x0 = sigma = None
    for q in br.points[:: max(1, len(br.points) // 12)]:
        red = reduce_rotor(model, omega_w + rpm_to_rad_s(q["speed_offset_rpm"]), order=11, x0=x0, sigma=sigma)
        x0, sigma = red.equilibrium.x, red.param.lam
        cyc = red.cycles()
        if not cyc:
            continue
        # the CMR cycle on the continued point's branch: the same stability first, then the nearest amplitude
        same = [c for c in cyc if c.stable == q["stable"]] or cyc
        c = min(same, key=lambda c: abs(c.amplitude_rms(0) - q["amplitude_rms_bearing1"]))
        cmr_rows.append((q["speed_offset_rpm"], c.amplitude_rms(0), c.eccentricity_max(0), c.stable))
        agree.append((abs(q["speed_offset_rpm"]), abs(c.amplitude_rms(0) / q["amplitude_rms_bearing1"] - 1),
                      c.stable == q["stable"], c.within_series_radius is not False))
    onset = reduce_rotor(model, omega_w, order=11)
    fold = locate_fold(model, omega_w, onset, order=11, gamma=0.0)
    return {"branch": br, "cmr": cmr_rows, "agree": agree, "onset": onset,
            "folds": [s for s in br.special_points if s["type"] == "fold"],
            "cmr_fold_rpm": None if fold is None else fold["speed_offset_rpm"]}


def transients_near_cycles(model: RotorModel, omega_w: float, offset_rpm: float, duration_s: float,
                           factors: tuple[float, ...] = (0.7, 1.3)) -> list[dict]:
    """Figs. 4-5: transients started at ``factors`` times the CMR cycle's RMS at one speed offset."""
    op = OperatingPoint.at(model, speed_offset_rad_s=rpm_to_rad_s(offset_rpm), omega_w_rad_s=omega_w)
    cycles = op.reduction(None, 11).cycles()
    ref = min(cycles, key=lambda q: q.a).amplitude_rms(0) if cycles else 0.06
    c = model.bearing.clearance
    out = []
    for factor in factors:
        amp = factor * ref
        w0, _ = start_state_at(op, "cycle" if cycles else "perturbed", amp, order=11)
        tr = simulate_transient(model, op.speed_rad_s, w0, duration_s)
        r = tr.relative_bearing(model, 0)
        meas = measure_cycle(tr.t, r, op.relative_offset_m[0], c)
        out.append({"start_rms": amp, "t": tr.t, "eccentricity": np.hypot(*r) / c,
                    "cmr_cycles": [round(q.amplitude_rms(0), 5) for q in cycles],
                    "final_rms": meas.amplitude_rms_bearing1, "growth_rate_per_s": meas.growth_rate_per_s,
                    "contact": tr.contact is not None})
    return out


def control_branch(model: RotorModel, omega_w: float, gamma: float, offsets_rpm: np.ndarray) -> dict:
    """Fig. 6: the CMR cycles inside the series radius over speed offsets, and the type at omega_w."""
    pts = []
    x0 = sigma = None
    for off in offsets_rpm:
        red = reduce_rotor(model, omega_w + rpm_to_rad_s(off), order=11, gamma=gamma, x0=x0, sigma=sigma)
        x0, sigma = red.equilibrium.x, red.param.lam
        pts += [(float(off), cyc.eccentricity_max(0), cyc.amplitude_rms(0), cyc.stable) for cyc in red.cycles()
                if cyc.within_series_radius is not False]
    onset = reduce_rotor(model, omega_w, order=11, gamma=gamma)
    return {"points": pts, "classification": onset.classification(), "c1": onset.normal_form()["c1"]}


def cycle_forces(model: RotorModel, speed_rad_s: float, gamma: float) -> dict | None:
    """Figs. 7-8: one stable cycle's control force, vertical bearing force and displacements (None: none)."""
    red = reduce_rotor(model, speed_rad_s, order=11, gamma=gamma)
    stable = [c for c in red.cycles() if c.stable]
    if not stable:
        return None
    cyc = stable[0]
    rel = cyc.relative[0]
    vrel = cyc.journal_velocity[0] - cyc.foundation_velocity[0]
    _fy, fz = film_force(model.bearing, rel[0], rel[1], vrel[0], vrel[1], speed_rad_s)
    fc = cyc.control_force()[0]
    return {"t": cyc.theta / (2 * np.pi) / cyc.frequency_hz, "control_force_n": fc, "vertical_bearing_force_n": fz,
            "foundation_y1_m": cyc.foundation[0, 0], "journal_z1_m": cyc.journal[0, 1],
            "amplitude_rms_bearing1": cyc.amplitude_rms(0),
            "peak_control_force_n": float(np.max(np.abs(fc))), "vertical_bearing_force_range_n": float(np.ptp(fz)),
            "peak_force_fraction_of_rotor_weight": float(np.max(np.abs(fc)) / (model.masses.rotor_kg * 9.81))}
