"""The control gain gamma of the cubic foundation force (Eq. 10) from the CMR (Sect. 2.2): c1 against gamma,
the gamma that turns the bifurcation's type (c1 = 0), the weakest gamma that holds a cycle's amplitude.

All at a fixed order (one reduction per gamma, :func:`plant.rotor_cmr.reduce_rotor`); the chart over a
design parameter and gamma is :mod:`plant.design`.

Layer 6 (studies): may import layers 0-6 (everything below, and other studies).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from plant.cmr import CMRError
from plant.model import RotorModel
from plant.rotor_cmr import RPM, reduce_rotor
from plant.sampled_control import SampledActuator


def coefficients_vs_gamma(model: RotorModel, omega_w: float, gammas: np.ndarray, *, order: int = 5,
                          actuator: SampledActuator | None = None) -> np.ndarray:
    """c1 and d1 at omega_w for each gamma, shape (len(gammas), 2)."""
    out = []
    x0 = sigma = None
    for g in gammas:
        red = reduce_rotor(model, omega_w, order=order, gamma=float(g), x0=x0, sigma=sigma, actuator=actuator)
        x0, sigma = red.equilibrium.x, red.param.lam
        nf = red.normal_form()
        out.append((nf["c1"], nf.get("d1", np.nan)))
    return np.array(out)


def gamma_for_type_change(model: RotorModel, omega_w: float, *, order: int = 5,
                          actuator: SampledActuator | None = None) -> float:
    """The gamma at which c1 = 0 (sub- <-> super-critical). c1 is affine in gamma (gamma enters at cubic order)."""
    c = coefficients_vs_gamma(model, omega_w, np.array([0.0, -1e13]), order=order, actuator=actuator)[:, 0]
    slope = (c[1] - c[0]) / -1e13
    if slope == 0:
        raise CMRError("the control force does not change c1 for this model")
    return float(-c[0] / slope)


def gamma_for_target_amplitude(model: RotorModel, omega_w: float, offset_rpm: float, target_rms: float, *,
                               order: int = 5, gamma_max: float = -1e16,
                               actuator: SampledActuator | None = None) -> dict:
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
