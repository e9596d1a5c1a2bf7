"""Static equilibrium x_e(Omega) of Eq. (1) with zero velocities (Eq. 2), by damped Newton.

Layer 3 (model): may import layers 0-3 (jets, reduction core, actuator, model).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse.linalg as spla

from plant.bearing import attitude_angle_closed_form, ocvirk_eccentricity
from plant.fem import DOF_PER_NODE
from plant.model import BearingContact, RotorModel


class EquilibriumError(RuntimeError):
    """Newton did not converge to a static equilibrium inside the clearance."""


@dataclass(frozen=True)
class BearingState:
    eccentricity_ratio: float
    attitude_angle_deg: float
    load_n: float  # magnitude of the film force at equilibrium
    journal_displacement_m: tuple[float, float]  # relative (y, z)


@dataclass(frozen=True)
class Equilibrium:
    speed_rad_s: float
    x: np.ndarray  # nodal displacements, shape (n_dof,)
    bearings: tuple[BearingState, ...]  # one per bearing
    disk_sag_m: float  # vertical displacement of the (first) disk node (negative = down)
    foundation_sag_m: tuple[float, ...]  # one per bearing (0 on rigid ground)
    iterations: int

    @property
    def state(self) -> np.ndarray:
        """Equilibrium as a first-order state w_e = (x_e, 0)."""
        return np.concatenate([self.x, np.zeros_like(self.x)])


def _residual(model: RotorModel, x: np.ndarray, speed: float) -> np.ndarray:
    zero = np.zeros_like(x)
    return model.K @ x - model.nonlinear_load(x, zero, speed)


def cold_start(model: RotorModel, speed_rad_s: float) -> np.ndarray:
    """Initial guess: rigid-rotor bearing loads by the lever rule, Ocvirk eccentricities, rigid shaft.

    Two bearings (statically determinate) anywhere along the shaft; three or more take
    :func:`cold_start_general`.
    """
    if model.n_bearings != 2:
        return cold_start_general(model, speed_rad_s)
    fz = model.f_gravity[1 : DOF_PER_NODE * model.n_nodes : DOF_PER_NODE]
    x_nodes = model.node_x
    xa, xb = (float(x_nodes[n]) for n in model.bearing_nodes)
    total = -fz.sum()
    w2 = -(fz * (x_nodes - xa)).sum() / (xb - xa)
    loads = (total - w2, w2)
    x = np.zeros(model.n_dof)
    g0 = model.layout.gravity
    journal_abs = []
    for b in range(2):
        found = model.layout.bearings[b].foundation
        brg = model.bearings[b]
        eps = min(ocvirk_eccentricity(brg, max(abs(loads[b]), 1e-9), speed_rad_s), 0.95)
        alpha = (-np.pi / 2 if loads[b] >= 0 else np.pi / 2) + attitude_angle_closed_form(max(eps, 1e-6))
        zf = 0.0
        if found is not None:
            zf = -(found.mass * g0 + loads[b]) / found.stiffness_z
            x[model.foundation_dofs[b, 1]] = zf
        c = brg.clearance
        journal_abs.append((c * eps * np.cos(alpha), zf + c * eps * np.sin(alpha)))
    ja = np.array(journal_abs)
    s = (x_nodes - xa) / (xb - xa)
    for node in range(model.n_nodes):
        y = (1 - s[node]) * ja[0, 0] + s[node] * ja[1, 0]
        z = (1 - s[node]) * ja[0, 1] + s[node] * ja[1, 1]
        x[DOF_PER_NODE * node] = y
        x[DOF_PER_NODE * node + 1] = z
    return x


def cold_start_general(model: RotorModel, speed_rad_s: float) -> np.ndarray:
    """Initial guess for any layout: bearing load shares from the structure on stiff linear springs,
    then each journal placed at its Ocvirk eccentricity and attitude for that load.

    The springs (stiffness: a bearing's share of the weight over half its clearance) make the
    statically indeterminate load sharing of three or more bearings come out of one sparse solve.
    """
    import scipy.sparse as sp

    nb = model.n_bearings
    weight = max(float(-model.f_gravity[1 : DOF_PER_NODE * model.n_nodes : DOF_PER_NODE].sum()), 1e-9)
    P = model.relative_map
    k_s = np.repeat(weight / nb / (0.5 * model.clearances), 2)
    K = (model.K + P.T @ sp.diags(k_s) @ P).tocsc()
    x = spla.spsolve(K, model.f_gravity)
    r_lin = (P @ x).reshape(nb, 2)
    load = k_s.reshape(nb, 2) * r_lin  # force each journal puts on its film, N
    target = np.zeros((nb, 2))
    for b in range(nb):
        w = float(np.hypot(*load[b]))
        eps = min(ocvirk_eccentricity(model.bearings[b], max(w, 1e-9), speed_rad_s), 0.95)
        theta = np.arctan2(load[b, 1], load[b, 0]) if w > 0 else -np.pi / 2
        alpha = theta + attitude_angle_closed_form(max(eps, 1e-6))
        target[b] = model.bearings[b].clearance * eps * np.array([np.cos(alpha), np.sin(alpha)])
    # shift the shaft's translations by the change of relative position, interpolated between journals
    shift = target - r_lin
    xb = model.node_x[list(model.bearing_nodes)]
    order = np.argsort(xb)
    for c in range(2):
        dn = np.interp(model.node_x, xb[order], shift[order, c])
        x[c : DOF_PER_NODE * model.n_nodes : DOF_PER_NODE] += dn
    return x


def solve_equilibrium(model: RotorModel, speed_rad_s: float, x0: np.ndarray | None = None,
                      *, tol: float = 1e-11, max_iter: int = 60) -> Equilibrium:
    """Newton on K x - f_nl(x) - f_g = 0 with backtracking that keeps every journal inside eps < 1.

    Converges from a cold start (``x0=None``) or a warm start from a nearby speed.
    """
    if not np.isfinite(speed_rad_s) or speed_rad_s <= 0:
        raise ValueError(f"speed_rad_s = {speed_rad_s!r} must be a positive finite number")
    x = cold_start(model, speed_rad_s) if x0 is None else np.array(x0, dtype=float)
    zero = np.zeros(model.n_dof)
    abs_k = abs(model.K)
    try:
        res = _residual(model, x, speed_rad_s)
    except BearingContact:
        x = cold_start(model, speed_rad_s)
        res = _residual(model, x, speed_rad_s)
    for it in range(1, max_iter + 1):
        S, _ = model.bearing_tangent(x, zero, speed_rad_s)
        J = (model.K + S + model.control_tangent(x)).tocsc()
        dx = spla.spsolve(J, -res)
        step = 1.0
        norm0 = np.linalg.norm(res)
        while step > 1e-6:
            trial = x + step * dx
            try:
                r_trial = _residual(model, trial, speed_rad_s)
            except BearingContact:
                step *= 0.5
                continue
            if np.linalg.norm(r_trial) < (1 - 1e-4 * step) * norm0 or step < 1e-3:
                break
            step *= 0.5
        else:
            raise EquilibriumError(f"equilibrium line search failed at {speed_rad_s:.6g} rad/s")
        x, res = trial, r_trial
        small_step = np.linalg.norm(step * dx) <= 1e-9 * float(np.min(model.clearances)) + 1e-12 * np.linalg.norm(x)
        # rounding floor: the residual cannot beat eps * |K| |x| (stiff short elements) or the loads
        scale = np.linalg.norm(model.f_gravity) + 1e2 * np.linalg.norm(abs_k @ np.abs(x)) * np.finfo(float).eps / tol
        if np.linalg.norm(res) <= tol * scale and small_step:
            return _describe(model, x, speed_rad_s, it)
    raise EquilibriumError(
        f"equilibrium did not converge at {speed_rad_s:.6g} rad/s (residual {np.linalg.norm(res):.3e} N)"
    )


def _describe(model: RotorModel, x: np.ndarray, speed: float, iterations: int) -> Equilibrium:
    zero = np.zeros_like(x)
    r, _ = model.relative_motion(x, zero)
    fb = model.bearing_forces(x, zero, speed)
    states = []
    for b in range(model.n_bearings):
        ry, rz = r[b]
        eps = float(np.hypot(ry, rz) / model.bearings[b].clearance)
        load_dir = -fb[b] / np.linalg.norm(fb[b])
        e_r = np.array([ry, rz]) / np.hypot(ry, rz)
        phi = np.arctan2(load_dir[0] * e_r[1] - load_dir[1] * e_r[0], load_dir @ e_r)
        states.append(BearingState(eps, float(np.degrees(phi)), float(np.linalg.norm(fb[b])), (float(ry), float(rz))))
    disk_sag = float(x[DOF_PER_NODE * model.disk_node + 1])
    fsag = tuple(0.0 if d < 0 else float(x[d]) for d in model.foundation_dofs[:, 1])
    return Equilibrium(speed, x, tuple(states), disk_sag, fsag, iterations)
