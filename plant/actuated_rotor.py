"""The rotor's vector field with the actuator as a run applies it, in the continuation's scaled coordinates.

The run's controller applies ``f_c = sat(gamma u_yf^3, F_max)`` (Eq. 10, limited) to each foundation; through a
digital controller the force of sample k is computed from the measurement N samples earlier and held for one
sample, which for the whirl is a delay of ``tau = (N + 1/2) T`` (:mod:`plant.sampled_control`; the hold's
``sinc(w T/2)`` magnitude, ``1 - (w T)^2/24``, is the part this leaves out). The full model (Eqs. 1-9, in the
first-order form of Eq. 11) with that force is then

- an ODE ``w' = F(w, sat(gamma u_yf(t)^3))`` for a continuous actuator (``tau = 0``), or
- a delay-differential equation ``w' = F(w(t), sat(gamma u_yf(t - tau)^3))`` for a sampled one, the form in which
  DDE-BIFTOOL treats a sampled delay.

:class:`ActuatedRotor` gives both forms, with their Jacobians, in the coordinates of
:mod:`plant.rotor_continuation` (``y = (w - w_ref) / s``, ``s = c_r`` for displacements and ``c_r omega_w`` for
velocities, the parameter ``p`` the speed offset from omega_w in rpm), so that every unknown is O(1). A state
outside the clearance gives NaN (the corrector then shortens its step) instead of raising.

Layer 3 (model): may import layers 0-3 (jets, reduction core, actuator, model).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plant.equilibrium import solve_equilibrium
from plant.model import BearingContact, RotorModel
from plant.units import RPM_PER_RAD_S


@dataclass(frozen=True)
class ActuatorLaw:
    """What the vector field includes of the actuators: gain and force limit per actuator, and one delay.

    ``gamma`` [N/m^3] and ``force_limit_n`` [N] (inf: no limit) per actuator; ``delay_s``: the delay of the force
    behind the displacement it is computed from (0: a continuous actuator)."""

    gamma: tuple[float, ...]
    force_limit_n: tuple[float, ...]
    delay_s: float = 0.0

    def __post_init__(self) -> None:
        if len(self.gamma) != len(self.force_limit_n):
            raise ValueError(f"{len(self.gamma)} gains for {len(self.force_limit_n)} force limits")
        if any(not f > 0 for f in self.force_limit_n):
            raise ValueError(f"force limits {self.force_limit_n} must be > 0 (inf: no limit)")
        if not (np.isfinite(self.delay_s) and self.delay_s >= 0):
            raise ValueError(f"delay {self.delay_s!r} s must be a finite number >= 0")

    @classmethod
    def of(cls, model: RotorModel, gamma, force_limit_n=None, delay_s: float = 0.0) -> ActuatorLaw:
        """One gain (or one per actuator), one force limit (or one per actuator; None: unlimited)."""
        na = model.n_actuators
        g = np.broadcast_to(np.asarray(gamma, dtype=float), (na,))
        f = np.broadcast_to(np.asarray(np.inf if force_limit_n is None else force_limit_n, dtype=float), (na,))
        return cls(tuple(float(v) for v in g), tuple(float(v) for v in f), float(delay_s))

    @property
    def active(self) -> bool:
        return any(g != 0.0 for g in self.gamma)

    @property
    def limited(self) -> bool:
        return any(np.isfinite(f) for f in self.force_limit_n)

    def force(self, u: np.ndarray) -> np.ndarray:
        """sat(gamma u^3, F_max) for displacements ``u`` (n_actuators, ...), N."""
        g = np.asarray(self.gamma).reshape((-1,) + (1,) * (u.ndim - 1))
        f = np.asarray(self.force_limit_n).reshape(g.shape)
        return np.clip(g * u**3, -f, f)

    def slope(self, u: np.ndarray) -> np.ndarray:
        """d f_c / d u: 3 gamma u^2 where the force is below its limit, 0 where it is held at it."""
        g = np.asarray(self.gamma).reshape((-1,) + (1,) * (u.ndim - 1))
        f = np.asarray(self.force_limit_n).reshape(g.shape)
        return np.where(np.abs(g * u**3) < f, 3.0 * g * u**2, 0.0)


class ActuatedRotor:
    """The rotor with ``law`` in scaled coordinates around ``w_ref`` (the equilibrium at omega_w)."""

    def __init__(self, model: RotorModel, omega_w: float, law: ActuatorLaw, w_ref: np.ndarray | None = None):
        self.model, self.omega_w, self.law = model, float(omega_w), law
        n = model.n_dof
        c = model.bearing.clearance
        self.w_ref = solve_equilibrium(model, omega_w).state if w_ref is None else np.asarray(w_ref, dtype=float)
        self.scale = np.concatenate([np.full(n, c), np.full(n, c * omega_w)])
        self.fy = model.actuator_dofs  # the actuated foundation DOFs (u_yf)
        self.delayed = tuple(int(i) for i in self.fy)  # the DDE's delayed components
        unit = np.zeros((n, self.fy.size))
        unit[self.fy, np.arange(self.fy.size)] = 1.0
        self._acc = model.solve_mass(unit)  # M^-1 on each actuator's unit force, (n_dof, n_actuators)

    def speed(self, p: float) -> float:
        return self.omega_w + p / RPM_PER_RAD_S

    def offset_rpm(self, speed_rad_s: float) -> float:
        return (speed_rad_s - self.omega_w) * RPM_PER_RAD_S

    def unscale(self, Y: np.ndarray) -> np.ndarray:
        return self.w_ref[:, None] + self.scale[:, None] * Y

    def scaled(self, W: np.ndarray) -> np.ndarray:
        return (W - self.w_ref[:, None]) / self.scale[:, None]

    def _u(self, Zs: np.ndarray) -> np.ndarray:
        """Physical actuator displacements from their scaled values (n_actuators, M)."""
        return self.w_ref[self.fy][:, None] + self.scale[self.fy][:, None] * Zs

    def _field(self, Y: np.ndarray, Zs: np.ndarray, p: float) -> np.ndarray:
        W = self.unscale(Y)
        try:
            out = self.model.rhs(W, self.speed(p), 0.0, control_force=self.law.force(self._u(Zs)))
        except BearingContact:
            return np.full_like(Y, np.nan)
        return out / self.scale[:, None]

    def _control_columns(self, Zs: np.ndarray) -> np.ndarray:
        """d(scaled field) / d(scaled u_yf) of the control force, (M, n_state, n_actuators)."""
        n = self.model.n_dof
        k = self.law.slope(self._u(Zs)) * self.scale[self.fy][:, None]  # (n_act, M)
        col = np.zeros((2 * n, self.fy.size))
        col[n:] = self._acc / self.scale[n:, None]
        return col[None, :, :] * k.T[:, None, :]

    # -- the ODE form (continuous actuator)
    def f_batch(self, Y: np.ndarray, p: float) -> np.ndarray:
        return self._field(Y, Y[self.fy], p)

    def f(self, y: np.ndarray, p: float) -> np.ndarray:
        return self.f_batch(y[:, None], p)[:, 0]

    def jac_batch(self, Y: np.ndarray, p: float) -> np.ndarray:
        A = self._jx(Y, p)
        A[:, :, self.fy] += self._control_columns(Y[self.fy])
        return A

    def jac(self, y: np.ndarray, p: float) -> np.ndarray:
        return self.jac_batch(y[:, None], p)[0]

    # -- the DDE form (sampled actuator): Z are the delayed scaled u_yf
    def f_delayed(self, Y: np.ndarray, Z: np.ndarray, p: float) -> np.ndarray:
        return self._field(Y, Z, p)

    def jac_delayed(self, Y: np.ndarray, Z: np.ndarray, p: float) -> tuple[np.ndarray, np.ndarray]:
        return self._jx(Y, p), self._control_columns(Z)

    def _jx(self, Y: np.ndarray, p: float) -> np.ndarray:
        """The Jacobian of the field without the control force, (M, n_state, n_state), scaled."""
        J = self.model.jacobian_batch(self.unscale(Y), self.speed(p), 0.0)
        return J * (self.scale[None, None, :] / self.scale[None, :, None])
