"""Short (Ocvirk) fluid-film bearing with the Gumbel / half-Sommerfeld condition, Eqs. (5)-(7).

The force law is written once, with plain arithmetic, so it evaluates on floats, numpy arrays and
:class:`plant.jets.Jet` objects alike (the latter give the exact Jacobian and the higher-order
terms of Eq. (9) at any order).

Sign convention (physical, see the design notes): y horizontal, z vertical (up), spin about +x so
that rotation turns +y toward +z. With the journal-minus-housing displacement (y, z) = c_r*eps*e_r,
the film force on the journal is ``f_r e_r + f_t e_t`` with e_t = (-sin a, cos a) pointing in the
direction of rotation: f_r < 0 pushes the journal back toward the centre, f_t > 0 acts in the
direction of rotation. (Eqs. (6)-(7) of the paper, read literally with z up, flip the vertical
component; this form is the one that carries load.)

Layer 3 (model): may import layers 0-3 (jets, reduction core, actuator, model).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plant.jets import Jet, JetSpace, sqrt


@dataclass(frozen=True)
class ShortBearing:
    """Geometry and fluid of one short bearing."""

    radius: float  # journal radius R = d_b/2, m
    length: float  # L_b, m
    clearance: float  # c_r, m
    viscosity: float  # mu, Pa s

    @property
    def force_scale(self) -> float:
        """mu R L_b^3 / (2 c_r^2), N s (Eq. 5 prefactor)."""
        return self.viscosity * self.radius * self.length**3 / (2.0 * self.clearance**2)


def film_force(bearing: ShortBearing, y, z, vy, vz, speed_rad_s):
    """Film force (Fy, Fz) on the journal for relative displacement (y, z) and velocity (vy, vz).

    Eqs. (5)-(7) in Cartesian form, smooth wherever 0 < eps < 1:
    eps^2 = q, eps*eps_dot = b, eps^2*alpha_dot = a (all from Eq. 6), and
    f_r/eps = -C [2 (eps*Omega - 2a/eps)/s^2 + pi (1+2q) b / (q s^{5/2})],
    f_t/eps =  C [pi (Omega - 2a/q) / (2 s^{3/2}) + 4 b / (eps s^2)],   s = 1 - q.
    """
    c = bearing.clearance
    scale = bearing.force_scale
    yn, zn = y / c, z / c
    q = yn * yn + zn * zn
    b = (y * vy + z * vz) / (c * c)
    a = (y * vz - z * vy) / (c * c)
    eps = sqrt(q)
    s = 1.0 - q
    s_half = sqrt(s)
    s2 = s * s
    fr_over_eps = -scale * (
        2.0 * (eps * speed_rad_s - 2.0 * a / eps) / s2 + math.pi * (1.0 + 2.0 * q) * b / (q * s2 * s_half)
    )
    ft_over_eps = scale * (
        math.pi * (speed_rad_s - 2.0 * a / q) / (2.0 * s * s_half) + 4.0 * b / (eps * s2)
    )
    fy = fr_over_eps * yn - ft_over_eps * zn
    fz = fr_over_eps * zn + ft_over_eps * yn
    return fy, fz


def eccentricity_ratio(bearing: ShortBearing, y, z):
    return np.hypot(y, z) / bearing.clearance


def film_force_jacobian(bearing: ShortBearing, y, z, vy, vz, speed_rad_s):
    """Exact Jacobian d(Fy, Fz)/d(y, z, vy, vz) by first-order jets; shape (2, 4, *batch)."""
    space = JetSpace(4, 1)
    args = [Jet.variable(space, i, 0.0) + np.asarray(v, dtype=float) for i, v in enumerate((y, z, vy, vz))]
    fy, fz = film_force(bearing, *args, speed_rad_s)
    jac = np.stack([fy.coef[1:5], fz.coef[1:5]])
    return np.asarray(fy.value), np.asarray(fz.value), jac


def ocvirk_load(bearing: ShortBearing, eps: float, speed_rad_s: float) -> float:
    """Closed-form load capacity of the short bearing (Ocvirk): W(eps, Omega), N."""
    s = 1.0 - eps * eps
    return (
        bearing.viscosity * bearing.radius * speed_rad_s * bearing.length**3 / (4.0 * bearing.clearance**2)
        * eps / s**2 * math.sqrt(16.0 * eps * eps + math.pi**2 * s)
    )


def ocvirk_eccentricity(bearing: ShortBearing, load_n: float, speed_rad_s: float) -> float:
    """Solve W(eps) = load for eps in (0, 1) (W is monotone in eps)."""
    from scipy.optimize import brentq

    if load_n <= 0.0:
        return 0.0
    return float(brentq(lambda e: ocvirk_load(bearing, e, speed_rad_s) - load_n, 1e-12, 1 - 1e-12, xtol=1e-15))


def attitude_angle_closed_form(eps: float) -> float:
    """Short-bearing attitude angle phi: tan(phi) = pi sqrt(1-eps^2) / (4 eps), rad."""
    return math.atan2(math.pi * math.sqrt(1.0 - eps * eps), 4.0 * eps)
