"""Linearization about equilibrium (S, R of Eq. 1), eigenvalues, instability speed omega_w.

Small models use a dense eigensolver; large ones (n_state > ``DENSE_EIG_LIMIT``) use sparse
shift-invert on the generalized first-order pencil, so nothing dense of size n_state is formed.

Layer 3 (model): may import layers 0-3 (jets, reduction core, actuator, model).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.optimize import brentq

from plant.equilibrium import Equilibrium, EquilibriumError, solve_equilibrium
from plant.model import RotorModel
from plant.units import rad_s_to_rpm

DENSE_EIG_LIMIT = 200  # states; above it, sparse shift-invert (dense eig of 272 states: ~0.3 s here)


def state_matrix(model: RotorModel, eq: Equilibrium, gamma: float | None = None) -> np.ndarray:
    """Dense state matrix A of the linearized system, Eqs. (11)-(12) (A = dF/dw at w_e)."""
    return model.jacobian(eq.state, eq.speed_rad_s, gamma)


def first_order_pencil(model: RotorModel, eq: Equilibrium, gamma: float | None = None):
    """Sparse pencil (A, B) with B w' = A w: A = [[0, I], [-K, -D]], B = diag(I, M)."""
    _, D, K = model.second_order_matrices(eq.state, eq.speed_rad_s, gamma)
    n = model.n_dof
    eye = sp.identity(n, format="csr")
    A = sp.bmat([[None, eye], [-K, -D]], format="csc")
    B = sp.bmat([[eye, None], [None, model.M]], format="csc")
    return A, B


def eigenvalues(model: RotorModel, eq: Equilibrium, *, k: int = 16, gamma: float | None = None) -> np.ndarray:
    """Eigenvalues of the linearized system (all of them for small models, ``k`` lowest otherwise)."""
    if model.n_state <= DENSE_EIG_LIMIT:
        return la.eigvals(state_matrix(model, eq, gamma))
    A, B = first_order_pencil(model, eq, gamma)
    vals = spla.eigs(A, k=min(k, model.n_state - 2), M=B, sigma=0.0, which="LM", return_eigenvectors=False)
    return np.asarray(vals)


def critical_eigenvalue(vals: np.ndarray) -> complex:
    """The eigenvalue of largest real part among those with positive imaginary part."""
    osc = vals[vals.imag > 1e-9]
    return complex(osc[np.argmax(osc.real)])


@dataclass(frozen=True)
class InstabilityResult:
    speed_rad_s: float
    critical_eigenvalue: complex
    equilibrium: Equilibrium

    @property
    def speed_rpm(self) -> float:
        return rad_s_to_rpm(self.speed_rad_s)

    @property
    def whirl_frequency_hz(self) -> float:
        return self.critical_eigenvalue.imag / (2 * np.pi)

    @property
    def whirl_ratio(self) -> float:
        return self.critical_eigenvalue.imag / self.speed_rad_s


class NoInstabilityError(RuntimeError):
    """No Hopf crossing was found in the scanned speed range."""


def growth_rate(model: RotorModel, speed_rad_s: float, x0: np.ndarray | None = None,
                gamma: float | None = None) -> tuple[float, Equilibrium, np.ndarray]:
    """Largest real part of an oscillatory eigenvalue at a speed, with the equilibrium used."""
    eq = solve_equilibrium(model, speed_rad_s, x0)
    vals = eigenvalues(model, eq, gamma=gamma)
    return critical_eigenvalue(vals).real, eq, vals


class _WarmGrowthRate:
    """growth_rate(speed) that warm-starts each equilibrium from the previous one."""

    def __init__(self, model: RotorModel, x0: np.ndarray):
        self.model, self.x = model, x0

    def __call__(self, speed: float) -> float:
        re, eq, _ = growth_rate(self.model, speed, self.x)
        self.x = eq.x
        return re


def instability_speed(model: RotorModel, *, speed_min_rad_s: float = 10.0, speed_max_rad_s: float = 2e4,
                      n_scan: int = 48, rtol: float = 1e-10) -> InstabilityResult:
    """omega_w: the lowest speed where a complex pair crosses into Re > 0 (a Hopf point).

    A geometric scan brackets the first sign change of max Re(lambda); Brent's method then
    locates it to ``rtol`` relative (the issue asks 1e-8).
    """
    speeds = np.geomspace(speed_min_rad_s, speed_max_rad_s, n_scan)
    x_prev = None
    prev = None
    warm: dict[float, np.ndarray] = {}
    for s in speeds:
        try:
            re, eq, _ = growth_rate(model, float(s), x_prev)
        except EquilibriumError:
            x_prev, prev = None, None
            continue
        warm[float(s)] = eq.x
        x_prev = eq.x
        if prev is not None and prev[1] < 0.0 <= re:
            lo, hi = prev[0], float(s)
            tracker = _WarmGrowthRate(model, warm[lo])
            root = brentq(tracker, lo, hi, xtol=rtol * hi * 1e-2, rtol=rtol * 1e-2, maxiter=200)
            eq_c = solve_equilibrium(model, root, tracker.x)
            lam = critical_eigenvalue(eigenvalues(model, eq_c))
            return InstabilityResult(float(root), lam, eq_c)
        prev = (float(s), re)
    raise NoInstabilityError(
        f"no Hopf crossing between {speed_min_rad_s:g} and {speed_max_rad_s:g} rad/s"
    )


def linear_plant(model: RotorModel, eq: Equilibrium, gamma: float | None = None):
    """python-control state-space model of the linearized plant.

    Inputs: horizontal force of actuator 1 .. n_a (N). Outputs: relative journal displacement (y, z)
    at bearing 1 .. n_b (m), then the horizontal foundation displacement under each actuator (m).
    """
    import control

    n, nb, na = model.n_dof, model.n_bearings, model.n_actuators
    A = state_matrix(model, eq, gamma)
    bf = np.zeros((n, na))
    bf[model.actuator_dofs, np.arange(na)] = 1.0
    B = np.vstack([np.zeros((n, na)), model.solve_mass(bf)])
    C = np.zeros((2 * nb + na, 2 * n))
    C[: 2 * nb, :n] = model.relative_map.toarray()
    C[2 * nb + np.arange(na), model.actuator_dofs] = 1.0
    outputs = [f"r{c}{b + 1}" for b in range(nb) for c in "yz"] + [f"uyf{model.actuator_bearings[a] + 1}"
                                                                   for a in range(na)]
    return control.ss(
        A, B, C, np.zeros((2 * nb + na, na)),
        inputs=[f"fc{model.actuator_bearings[a] + 1}" for a in range(na)], outputs=outputs,
    )


def critical_mode(model: RotorModel, eq: Equilibrium, gamma: float | None = None) -> tuple[complex, np.ndarray]:
    """Eigenvalue and right eigenvector (state space, n_state) of the critical whirl mode.

    The eigenvector is scaled so that bearing 1's relative journal motion has RMS |r - r_e| equal
    to c_r over a cycle of w = phi p + conj(phi p) with |p| = 1 (the CMR amplitude convention).
    """
    if model.n_state <= DENSE_EIG_LIMIT:
        vals, vecs = la.eig(state_matrix(model, eq, gamma))
        mask = vals.imag > 1e-9
        i = np.flatnonzero(mask)[np.argmax(vals[mask].real)]
        lam, phi = complex(vals[i]), vecs[:, i]
    else:
        A, B = first_order_pencil(model, eq, gamma)
        vals = eigenvalues(model, eq, gamma=gamma)
        lam0 = critical_eigenvalue(vals)
        v, w = spla.eigs(A, k=1, M=B, sigma=lam0, which="LM")
        lam, phi = complex(v[0]), w[:, 0]
    return lam, normalize_mode(model, phi)


def normalize_mode(model: RotorModel, phi: np.ndarray) -> np.ndarray:
    """Scale a complex state vector so bearing 1's relative motion has unit RMS per c_r (real y-phase)."""
    rel = model.relative(phi[: model.n_dof])[0]
    # w = 2 Re(phi e^{i t}) gives mean |r|^2 = 2 |rel|^2; want sqrt(2)|rel| = c_r
    scale = model.bearing.clearance / (np.sqrt(2.0) * np.linalg.norm(rel))
    phase = np.exp(-1j * np.angle(rel[0]))
    return phi * scale * phase
