"""Timoshenko shaft elements in two planes, rigid disks/journals, sparse assembly (Eqs. 1, 4).

DOFs per shaft node: (u_y, u_z, theta_y, theta_z), with theta_z = du_y/dx and theta_y = -du_z/dx
(right-handed rotations about +y and +z). Element matrices are integrated by Gauss quadrature of
the interdependent Timoshenko shape functions (Friswell et al. 2010, Sect. 5.4), which reproduce
the closed-form element stiffness EI/(L^3(1+Phi)) [12, 6L, ...] exactly.

Layer 3 (model): may import layers 0-3 (jets, reduction core, actuator, model).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

DOF_PER_NODE = 4
# indices of the two planes inside an 8-DOF element vector (node 1 then node 2)
_PLANE_Y = np.array([0, 3, 4, 7])  # (u_y, theta_z) = (w, psi)
_PLANE_Z = np.array([1, 2, 5, 6])  # (u_z, theta_y) = (w, -psi)
_SIGN_Z = np.array([1.0, -1.0, 1.0, -1.0])


@dataclass(frozen=True)
class BeamSection:
    """A uniform circular shaft section, solid or hollow (``diameter`` is the outer diameter)."""

    diameter: float
    youngs_modulus: float
    poisson_ratio: float
    density: float
    inner_diameter: float = 0.0

    @property
    def area(self) -> float:
        if self.inner_diameter == 0.0:
            return np.pi * self.diameter**2 / 4.0
        return np.pi * (self.diameter**2 - self.inner_diameter**2) / 4.0

    @property
    def second_moment(self) -> float:
        if self.inner_diameter == 0.0:
            return np.pi * self.diameter**4 / 64.0
        return np.pi * (self.diameter**4 - self.inner_diameter**4) / 64.0

    @property
    def shear_modulus(self) -> float:
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))

    @property
    def shear_coefficient(self) -> float:
        """Cowper's coefficient: 6(1+nu)/(7+6nu) solid; with m = d_i/d_o for a hollow circle
        6(1+nu)(1+m^2)^2 / ((7+6nu)(1+m^2)^2 + (20+12nu) m^2) (Cowper 1966, Table 1)."""
        nu = self.poisson_ratio
        if self.inner_diameter == 0.0:
            return 6.0 * (1.0 + nu) / (7.0 + 6.0 * nu)
        m2 = (self.inner_diameter / self.diameter) ** 2
        return 6.0 * (1.0 + nu) * (1 + m2) ** 2 / ((7.0 + 6.0 * nu) * (1 + m2) ** 2 + (20.0 + 12.0 * nu) * m2)


def shape_functions(xi: np.ndarray, length: float, phi: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Timoshenko displacement N(xi), rotation Psi(xi) and their x-derivatives, shape (4, nq).

    Plane DOFs (w1, psi1, w2, psi2); ``phi`` = 12 EI / (kappa G A L^2).
    """
    L = length
    d = 1.0 / (1.0 + phi)
    x, x2, x3 = xi, xi**2, xi**3
    n = d * np.array([
        1 - 3 * x2 + 2 * x3 + phi * (1 - x),
        L * (x - 2 * x2 + x3 + phi / 2 * (x - x2)),
        3 * x2 - 2 * x3 + phi * x,
        L * (-x2 + x3 - phi / 2 * (x - x2)),
    ])
    dn = d / L * np.array([
        -6 * x + 6 * x2 - phi + 0 * x,
        L * (1 - 4 * x + 3 * x2 + phi / 2 * (1 - 2 * x)),
        6 * x - 6 * x2 + phi + 0 * x,
        L * (-2 * x + 3 * x2 - phi / 2 * (1 - 2 * x)),
    ])
    psi = d * np.array([
        6 / L * (-x + x2),
        1 - 4 * x + 3 * x2 + phi * (1 - x),
        6 / L * (x - x2),
        -2 * x + 3 * x2 + phi * x,
    ])
    dpsi = d / L * np.array([
        6 / L * (-1 + 2 * x),
        -4 + 6 * x - phi + 0 * x,
        6 / L * (1 - 2 * x),
        -2 + 6 * x + phi + 0 * x,
    ])
    return n, dn, psi, dpsi


def timoshenko_element(section: BeamSection, length: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mass, stiffness and gyroscopic (per unit speed) 8x8 matrices of one element."""
    E, I, A, rho = section.youngs_modulus, section.second_moment, section.area, section.density
    kGA = section.shear_coefficient * section.shear_modulus * A
    phi = 12.0 * E * I / (kGA * length**2)
    xg, wg = np.polynomial.legendre.leggauss(6)
    xi = 0.5 * (xg + 1.0)
    w = 0.5 * wg * length
    n, dn, psi, dpsi = shape_functions(xi, length, phi)
    gamma = dn - psi  # shear strain shape
    m_plane = rho * A * (n * w) @ n.T + rho * I * (psi * w) @ psi.T
    k_plane = E * I * (dpsi * w) @ dpsi.T + kGA * (gamma * w) @ gamma.T
    m = np.zeros((8, 8))
    k = np.zeros((8, 8))
    sz = np.outer(_SIGN_Z, _SIGN_Z)
    m[np.ix_(_PLANE_Y, _PLANE_Y)] = m_plane
    k[np.ix_(_PLANE_Y, _PLANE_Y)] = k_plane
    m[np.ix_(_PLANE_Z, _PLANE_Z)] = m_plane * sz
    k[np.ix_(_PLANE_Z, _PLANE_Z)] = k_plane * sz
    # gyroscopic: G = rho*J * int(N_thy^T N_thz - N_thz^T N_thy), J = 2I (rigid-disk form Ip[[0,1],[-1,0]])
    n_thz = np.zeros((8, len(xi)))
    n_thy = np.zeros((8, len(xi)))
    n_thz[_PLANE_Y] = psi
    n_thy[_PLANE_Z] = -(psi * _SIGN_Z[:, None])
    cross = (n_thy * w) @ n_thz.T
    g = rho * 2.0 * I * (cross - cross.T)
    return m, k, g


def rigid_body_matrices(mass: float, polar: float, diametral: float) -> tuple[np.ndarray, np.ndarray]:
    """4x4 nodal mass and gyroscopic (per unit speed) matrices of a rigid disk or sleeve."""
    m = np.diag([mass, mass, diametral, diametral])
    g = np.zeros((4, 4))
    g[2, 3], g[3, 2] = polar, -polar
    return m, g


def element_sections(section: BeamSection | Sequence[BeamSection], n_el: int) -> list[BeamSection]:
    """One section per element: a single section for all, or one given per element."""
    if isinstance(section, BeamSection):
        return [section] * n_el
    out = list(section)
    if len(out) != n_el:
        raise ValueError(f"{len(out)} sections given for {n_el} elements")
    return out


def assemble_shaft(section: BeamSection | Sequence[BeamSection],
                   node_x: np.ndarray) -> tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix]:
    """Sparse (banded) global M, K, G of the shaft for nodes at ``node_x`` (one section, or one per element)."""
    n_el = len(node_x) - 1
    lengths = np.diff(node_x)
    sections = element_sections(section, n_el)
    ndof = DOF_PER_NODE * len(node_x)
    rows, cols, vm, vk, vg = [], [], [], [], []
    cache: dict[tuple[float, BeamSection], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    for e in range(n_el):
        key = (round(float(lengths[e]), 15), sections[e])
        if key not in cache:
            cache[key] = timoshenko_element(sections[e], float(lengths[e]))
        m, k, g = cache[key]
        idx = np.arange(DOF_PER_NODE * e, DOF_PER_NODE * e + 8)
        r, c = np.meshgrid(idx, idx, indexing="ij")
        rows.append(r.ravel())
        cols.append(c.ravel())
        vm.append(m.ravel())
        vk.append(k.ravel())
        vg.append(g.ravel())
    rows_a, cols_a = np.concatenate(rows), np.concatenate(cols)

    def build(vals: list[np.ndarray]) -> sp.csr_matrix:
        return sp.csr_matrix((np.concatenate(vals), (rows_a, cols_a)), shape=(ndof, ndof))

    return build(vm), build(vk), build(vg)


def shaft_gravity_load(section: BeamSection | Sequence[BeamSection], node_x: np.ndarray,
                       gravity: float) -> np.ndarray:
    """Consistent nodal load of the shaft's own weight (acting along -z)."""
    ndof = DOF_PER_NODE * len(node_x)
    f = np.zeros(ndof)
    sections = element_sections(section, len(node_x) - 1)
    for e, L in enumerate(np.diff(node_x)):
        q = -sections[e].density * sections[e].area * gravity
        # consistent load of a uniform q on a beam element: (qL/2, qL^2/12, qL/2, -qL^2/12) in (w, psi)
        plane = q * np.array([L / 2, L**2 / 12, L / 2, -(L**2) / 12])
        f[DOF_PER_NODE * e + _PLANE_Z] += plane * _SIGN_Z
    return f
