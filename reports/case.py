"""The case line of figure titles: bearing length, speed (and its offset from omega_w), control coefficient."""

from __future__ import annotations

import math

from plant.units import RPM_PER_RAD_S


def case_label(*, bearing_length_m: float | None = None, speed_rad_s: float | None = None,
               omega_w_rad_s: float | None = None, gamma: float | None = None) -> str:
    """E.g. 'L_b = 20 mm, 2517.9 rpm (ω_w +5.0 rpm), γ = −8e13 N/m³'; unknown parts are left out."""
    parts = []
    if bearing_length_m is not None and math.isfinite(bearing_length_m):
        parts.append(f"L_b = {bearing_length_m * 1e3:g} mm")
    if speed_rad_s is not None:
        s = f"{speed_rad_s * RPM_PER_RAD_S:.1f} rpm"
        if omega_w_rad_s is not None:
            s += f" (ω_w {(speed_rad_s - omega_w_rad_s) * RPM_PER_RAD_S:+.1f} rpm)"
        parts.append(s)
    if gamma is not None:
        parts.append(gamma_label(gamma))
    return ", ".join(parts)


def gamma_label(gamma: float) -> str:
    """A control gain for titles and legends: 'γ = 0 N/m³' or 'γ = −8e13 N/m³' (typeset minus)."""
    if gamma == 0:
        return "γ = 0 N/m³"
    return f"γ = {gamma:.3g}".replace("e+", "e").replace("-", "−") + " N/m³"


def titled(what: str, case: str) -> str:
    """A title: what the figure shows, and the case on a second line when it is known."""
    return f"{what}\n{case}" if case else what
