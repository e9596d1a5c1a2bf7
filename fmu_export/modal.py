"""Model data for the FMU: the assembled plant (Eqs. 1-4) in a real block-modal basis.

The C integrator works in the coordinates z of ``w = w_k + V_k z``, where ``w_k`` is the static
equilibrium (Eq. 2) at a *basis speed* Omega_k and the columns of ``V_k`` are the real and
imaginary parts of the eigenvectors of the linearization A_k (structure plus the bearings' tangent
at w_k, Eqs. 11-12). There ``V_k^-1 A_k V_k`` is block diagonal with 2x2 blocks (block i couples
coordinates i and i + n_dof), so the linear part costs O(n) per evaluation. Everything that is
not in A_k is added back exactly:

    z' = Lambda_k z + U_k [g(y) - J_k C_k z] + e_k + (Omega - Omega_k) Ug_k Rv_k z,
    y  = y_k + C_k z,

with y the 4 n_b + n_a bearing/control coordinates (journal-minus-foundation displacement and
velocity at every bearing, Eq. 6, and the horizontal displacement of every actuated foundation),
g(y) the 2 n_b + n_a nonlinear forces (the short-bearing film forces, Eqs. 5-7, and
gamma u_yf^3 + f_c at the actuators, Eq. 10),
J_k the bearing tangent at y_k, and Ug_k Rv_k the gyroscopic term -M^-1 G (Eq. 1) for a speed
off the basis speed. The vector field is therefore the plant's, for any Omega, gamma and input.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as la

from plant.bearing import film_force_jacobian
from plant.equilibrium import solve_equilibrium
from plant.linear import normalize_mode, state_matrix
from plant.model import RotorModel

N_Y = 10  # the paper's rotor: ry1 rz1 ry2 rz2 vy1 vz1 vy2 vz2 uyf1 uyf2 (n_y(model) in general)
N_G = 6  # the paper's rotor: Fy1 Fz1 Fy2 Fz2 (film force on journal b), F_c1 F_c2 (n_g(model))
N_OUT = 16  # the paper's rotor: journal y z, foundation y z per bearing, then velocities (n_out(model))


def n_y(model: RotorModel) -> int:
    """Bearing/control coordinates: relative (y, z) per bearing, their velocities, u_yf per actuator."""
    return 4 * model.n_bearings + model.n_actuators


def n_g(model: RotorModel) -> int:
    """Nonlinear forces: film force (y, z) per bearing, then the control force per actuator."""
    return 2 * model.n_bearings + model.n_actuators


def n_out(model: RotorModel) -> int:
    """Motion outputs: journal (y, z) and foundation (y, z) per bearing, then the same velocities."""
    return 8 * model.n_bearings


class ModalBasisError(RuntimeError):
    """The linearization at a basis speed is not (well) diagonalizable."""


@dataclass(frozen=True)
class BasisPoint:
    """Modal data at one basis speed Omega_k (see the module docstring for the symbols)."""

    speed_rad_s: float
    w_eq: np.ndarray  # (n_state,) equilibrium state (x_e, 0) at this speed
    blocks: np.ndarray  # (n_state // 2, 2, 2): block i couples modal coordinates i and i + n_state // 2
    V: np.ndarray  # (n_state, n_state)
    V_inv: np.ndarray  # (n_state, n_state)
    U: np.ndarray  # (n_state, n_g) = V^-1 B_n
    C: np.ndarray  # (n_y, n_state) = Q V
    y_eq: np.ndarray  # (n_y,) y at w_eq
    O: np.ndarray  # (n_out, n_state) output rows of V (zero rows for a foundation on rigid ground)
    e: np.ndarray  # (n_state,) V^-1 (A_lin(Omega_k) w_k + M^-1 f_g part)
    J: np.ndarray  # (n_g, n_y) bearing tangent at y_eq (inside Lambda_k)
    Ug: np.ndarray  # (n_state, n_rot) V^-1 [0; -M^-1 G[:, rot]]
    Rv: np.ndarray  # (n_rot, n_state) rows of V for the rotational velocities
    mode: np.ndarray  # (n_state,) complex critical mode, plant.linear.critical_mode scaling
    eigenvalues: np.ndarray  # (n_state,) complex, block order
    condition: float  # condition number of the scaled eigenvector matrix


def output_dofs(model: RotorModel) -> np.ndarray:
    """State indices of the 8 n_b outputs: journal (y, z) per bearing, foundation (y, z) per bearing; x
    then v. A foundation on rigid ground has index -1 (its outputs are 0)."""
    n = model.n_dof
    disp = np.concatenate([model.journal_dofs.ravel(), model.foundation_dofs.ravel()])
    return np.concatenate([disp, np.where(disp < 0, -1, disp + n)])


def output_matrix(model: RotorModel, V: np.ndarray) -> np.ndarray:
    """The output rows of V (zero rows for -1 entries of output_dofs)."""
    idx = output_dofs(model)
    O = V[np.maximum(idx, 0), :].copy()
    O[idx < 0] = 0.0
    return O


def output_values(model: RotorModel, w: np.ndarray) -> np.ndarray:
    """The outputs of a state w (0 for a foundation on rigid ground)."""
    idx = output_dofs(model)
    return np.where(idx < 0, 0.0, w[np.maximum(idx, 0)])


def coordinate_map(model: RotorModel) -> np.ndarray:
    """Q (n_y x n_state): y = Q w (relative displacement/velocity per bearing, actuated foundation y)."""
    n, nb = model.n_dof, model.n_bearings
    Q = np.zeros((n_y(model), 2 * n))
    rel = model.relative_map.toarray()
    Q[: 2 * nb, :n] = rel
    Q[2 * nb : 4 * nb, n:] = rel
    Q[4 * nb + np.arange(model.n_actuators), model.actuator_dofs] = 1.0
    return Q


def force_map(model: RotorModel) -> np.ndarray:
    """P (n_dof x n_g): nodal load of the nonlinear forces (+f on journal, -f on foundation, f_c on u_yf)."""
    nb = model.n_bearings
    P = np.zeros((model.n_dof, n_g(model)))
    P[:, : 2 * nb] = model.relative_map.toarray().T
    P[model.actuator_dofs, 2 * nb + np.arange(model.n_actuators)] = 1.0
    return P


def rotational_dofs(model: RotorModel) -> np.ndarray:
    """DOFs that the gyroscopic matrix G touches (its nonzero rows and columns)."""
    G = model.G.tocoo()
    return np.unique(np.concatenate([G.row[G.data != 0], G.col[G.data != 0]]))


def bearing_tangent_y(model: RotorModel, y: np.ndarray, speed_rad_s: float) -> np.ndarray:
    """d g / d y (n_g x n_y) of the film forces at y (the control rows are left zero)."""
    k = 2 * model.n_bearings
    _, _, jac = film_force_jacobian(model.film_parameters(), y[0:k:2], y[1:k:2], y[k:2 * k:2], y[k + 1:2 * k:2],
                                    speed_rad_s)
    J = np.zeros((n_g(model), n_y(model)))
    for b in range(model.n_bearings):
        J[2 * b : 2 * b + 2, 2 * b : 2 * b + 2] = jac[:, :2, b]
        J[2 * b : 2 * b + 2, k + 2 * b : k + 2 * b + 2] = jac[:, 2:, b]
    return J


def linear_structure(model: RotorModel, speed_rad_s: float) -> np.ndarray:
    """A_lin(Omega): the first-order matrix of the structure alone (no bearings, no control)."""
    n = model.n_dof
    K = model.K.toarray()
    D = model.structural_damping(speed_rad_s).toarray()
    top = np.hstack([np.zeros((n, n)), np.eye(n)])
    return np.vstack([top, -np.hstack([model.solve_mass(K), model.solve_mass(D)])])


def _real_blocks(lam: np.ndarray, vec: np.ndarray, tol: float = 1e-9):
    """Pair eigenvalues into real 2x2 blocks: complex pairs as [[a, b], [-b, a]], reals two by two."""
    cplx = np.flatnonzero(lam.imag > tol * np.maximum(1.0, np.abs(lam)))
    real = np.flatnonzero(np.abs(lam.imag) <= tol * np.maximum(1.0, np.abs(lam)))
    n = len(lam)
    if 2 * len(cplx) + len(real) != n or len(real) % 2:
        raise ModalBasisError("eigenvalues do not split into complex pairs and an even number of reals")
    real = real[np.argsort(lam[real].real)]
    cplx = cplx[np.argsort(np.abs(lam[cplx]))]
    cols, blocks, order = [], [], []
    for i in cplx:
        a, b = lam[i].real, lam[i].imag
        cols += [vec[:, i].real, vec[:, i].imag]
        blocks.append([[a, b], [-b, a]])
        order += [lam[i], np.conj(lam[i])]
    for i, j in zip(real[0::2], real[1::2], strict=True):
        cols += [vec[:, i].real, vec[:, j].real]
        blocks.append([[lam[i].real, 0.0], [0.0, lam[j].real]])
        order += [lam[i].real + 0j, lam[j].real + 0j]
    return np.array(cols).T, np.array(blocks), np.array(order)


def basis_point(model: RotorModel, speed_rad_s: float, x0: np.ndarray | None = None,
                *, max_condition: float = 1e9) -> BasisPoint:
    """Equilibrium, linearization and real block-modal basis at one speed."""
    n = model.n_dof
    eq = solve_equilibrium(model, speed_rad_s, x0)
    w_k = eq.state
    A = state_matrix(model, eq, gamma=0.0)  # structure + bearing tangent (no control tangent)
    lam, vec = la.eig(A)
    c = model.bearing.clearance
    scale = np.concatenate([np.full(n, 1.0 / c), np.full(n, 1.0 / (c * max(speed_rad_s, 1.0)))])
    V, blocks, order = _real_blocks(lam, vec)
    # de-interleave: pair i couples coordinates i and i + n (contiguous vectors in the C loops)
    perm = np.concatenate([np.arange(0, 2 * n, 2), np.arange(1, 2 * n, 2)])
    V, order = V[:, perm], order[perm]
    norms = np.linalg.norm(scale[:, None] * V, axis=0)
    pair_norm = np.sqrt(norms[:n] ** 2 + norms[n:] ** 2)
    V = V / np.tile(pair_norm, 2)[None, :]
    cond = float(np.linalg.cond(scale[:, None] * V))
    if not np.isfinite(cond) or cond > max_condition:
        raise ModalBasisError(
            f"the linearization at {speed_rad_s:.6g} rad/s is nearly defective "
            f"(scaled eigenvector condition {cond:.3g}); choose another basis speed"
        )
    V_inv = np.linalg.inv(V)
    lam_mat = np.zeros((2 * n, 2 * n))
    for i, blk in enumerate(blocks):
        lam_mat[np.ix_([i, i + n], [i, i + n])] = blk
    resid = np.abs(V_inv @ A @ V - lam_mat).max() / np.abs(lam).max()
    if resid > 1e-8:
        raise ModalBasisError(f"block diagonalization at {speed_rad_s:.6g} rad/s is inaccurate ({resid:.2e})")

    Q = coordinate_map(model)
    P = force_map(model)
    B_n = np.vstack([np.zeros((n, P.shape[1])), model.solve_mass(P)])
    y_k = Q @ w_k
    J_k = bearing_tangent_y(model, y_k, speed_rad_s)
    const = np.concatenate([np.zeros(n), model.solve_mass(model.f_gravity)])
    e_k = V_inv @ (linear_structure(model, speed_rad_s) @ w_k + const)
    rot = rotational_dofs(model)
    G_rot = model.G.toarray()[:, rot]
    Ug = V_inv @ np.vstack([np.zeros((n, len(rot))), -model.solve_mass(G_rot)])
    Rv = V[n + rot, :]

    # critical mode: the complex pair of largest real part, scaled as plant.linear.critical_mode
    cplx = np.flatnonzero(lam.imag > 1e-9)
    i_c = cplx[np.argmax(lam[cplx].real)]
    mode = normalize_mode(model, vec[:, i_c])
    return BasisPoint(
        speed_rad_s=float(speed_rad_s), w_eq=w_k, blocks=blocks, V=V, V_inv=V_inv,
        U=V_inv @ B_n, C=Q @ V, y_eq=y_k, O=output_matrix(model, V), e=e_k, J=J_k,
        Ug=Ug, Rv=Rv, mode=mode, eigenvalues=order, condition=cond,
    )
