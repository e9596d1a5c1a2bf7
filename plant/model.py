"""The assembled rotor-foundation-bearing system, Eqs. (1)-(4), and its vector field.

``build_model(scenario)`` returns a :class:`RotorModel` holding sparse M, C, G, K (rotor plus
foundation; bearings excluded), the gravity load, the DOF maps, and methods for the full
nonlinear first-order vector field w' = F(w; Omega, gamma) with w = (x, x_dot), and its exact
Jacobian. Bearing forces act on the journal-minus-foundation motion (Eq. 6) and react on the
foundation; the control force gamma*u_yf^3 (Eq. 10) acts horizontally on each foundation mass.

Layer 3 (model): may import layers 0-3 (jets, reduction core, actuator, model).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from plant.bearing import ShortBearing, film_force, film_force_jacobian
from plant.fem import (
    DOF_PER_NODE,
    BeamSection,
    assemble_shaft,
    rigid_body_matrices,
    shaft_gravity_load,
)
from plant.layout import RotorLayout
from plant.scenario import Scenario, ScenarioError

DENSE_LIMIT = 800  # DOFs up to which M^-1 is kept dense


class BearingContact(RuntimeError):
    """A journal reached its bearing wall (eccentricity ratio >= 1)."""

    def __init__(self, bearing_index: int, eccentricity: float):
        super().__init__(
            f"journal {bearing_index + 1} reached the bearing wall (eccentricity ratio {eccentricity:.4f} >= 1)"
        )
        self.bearing_index = bearing_index
        self.eccentricity = eccentricity


@dataclass(frozen=True)
class MassBreakdown:
    shaft_kg: float
    disk_kg: float  # all disks
    journal_kg: float  # bearing 1's journal sleeve (each, in the paper's rotor)
    foundation_kg: float  # bearing 1's foundation mass (each, in the paper's rotor; 0 on rigid ground)
    journal_sleeve_length_m: float
    journals_kg: tuple[float, ...] = ()  # every journal sleeve, bearing order
    foundations_kg: tuple[float, ...] = ()  # every foundation mass (0 for rigid ground)

    @property
    def rotor_kg(self) -> float:
        return self.shaft_kg + self.disk_kg + sum(self.journals_kg)


@dataclass(frozen=True)
class FilmArrays:
    """What :func:`plant.bearing.film_force` reads of a bearing, as one array entry per bearing.

    ``force_scale`` is taken from each :class:`ShortBearing` (not recomputed on arrays), so one
    bearing gives the same floating-point force as the scalar law.
    """

    clearance: np.ndarray  # c_r, m
    force_scale: np.ndarray  # mu R L_b^3 / (2 c_r^2), N s


def mesh_nodes(layout: RotorLayout) -> tuple[np.ndarray, list[int]]:
    """Node coordinates (section ends, equal elements per section, a node at every disk and bearing)
    and the section index of every element."""
    xs, x0 = [0.0], 0.0
    for s in layout.sections:
        x1 = x0 + s.length
        xs.extend(np.linspace(x0, x1, s.elements + 1)[1:].tolist())
        x0 = x1
    nodes = np.array(xs)
    tol = 1e-9 * nodes[-1]
    for x in [d.position for d in layout.disks] + [b.position for b in layout.bearings]:
        if np.min(np.abs(nodes - x)) > tol:
            nodes = np.sort(np.append(nodes, x))
    ends = np.cumsum([s.length for s in layout.sections])
    mid = 0.5 * (nodes[:-1] + nodes[1:])
    return nodes, [int(i) for i in np.minimum(np.searchsorted(ends, mid), len(ends) - 1)]


def nearest_node(node_x: np.ndarray, x: float) -> int:
    return int(np.argmin(np.abs(node_x - x)))


class RotorModel:
    """Assembled linear structure + nonlinear bearings of one scenario.

    General API: ``bearings`` (one :class:`ShortBearing` each), ``n_bearings``, ``relative_map``
    (journal-minus-foundation rows, 2 per bearing), ``actuator_bearings`` / ``actuator_dofs`` /
    ``actuator_gamma``. ``journal_dofs`` and ``foundation_dofs`` (shape (n_bearings, 2); -1 for a
    bearing on rigid ground), ``bearing`` (bearing 1) and ``gamma`` are kept for the two-bearing code.
    """

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        lay = scenario.layout
        self.layout = lay
        self.node_x, sec_of_el = mesh_nodes(lay)
        self.n_nodes = len(self.node_x)
        sections = [BeamSection(s.outer_diameter, s.material.youngs_modulus, s.material.poisson_ratio,
                                s.material.density, s.inner_diameter) for s in lay.sections]
        self.element_sections = [sections[i] for i in sec_of_el]
        self.section = sections[0]
        n_shaft = DOF_PER_NODE * self.n_nodes
        self.n_bearings = nb = len(lay.bearings)
        grounded = [b.foundation is None for b in lay.bearings]
        n_found = 2 * (nb - sum(grounded))
        self.n_dof = n_shaft + n_found
        self.disk_nodes = tuple(nearest_node(self.node_x, d.position) for d in lay.disks)
        self.disk_node = self.disk_nodes[0] if self.disk_nodes else nearest_node(self.node_x, lay.length / 2)
        self.bearing_nodes = tuple(nearest_node(self.node_x, b.position) for b in lay.bearings)
        if len(set(self.bearing_nodes)) != nb:
            raise ScenarioError("two bearings share a shaft node; move them apart")
        # DOF maps: journal (y, z) and foundation (y, z) for each bearing (-1: rigid ground)
        self.journal_dofs = np.array([[DOF_PER_NODE * n, DOF_PER_NODE * n + 1] for n in self.bearing_nodes])
        fdofs, k = [], n_shaft
        for g in grounded:
            fdofs.append([-1, -1] if g else [k, k + 1])
            k += 0 if g else 2
        self.foundation_dofs = np.array(fdofs, dtype=int).reshape(nb, 2)
        self.grounded = np.array(grounded)
        self._any_ground = bool(self.grounded.any())
        rel = np.zeros((2 * nb, self.n_dof))  # row 2b+c: journal (b, c) minus its foundation
        for b in range(nb):
            for c in range(2):
                rel[2 * b + c, self.journal_dofs[b, c]] = 1.0
                if not grounded[b]:
                    rel[2 * b + c, self.foundation_dofs[b, c]] = -1.0
        self.relative_map = sp.csr_matrix(rel)

        m_s, k_s, g_s = assemble_shaft(self.element_sections, self.node_x)
        bodies = [(node, d.body) for node, d in zip(self.disk_nodes, lay.disks, strict=True)]
        bodies += [(node, b.sleeve) for node, b in zip(self.bearing_nodes, lay.bearings, strict=True)]
        shaft_m = float(sum(sec.density * sec.area * s.length for sec, s in zip(sections, lay.sections, strict=True)))
        b0 = lay.bearings[0]
        self.masses = MassBreakdown(
            shaft_m, sum(d.body.mass for d in lay.disks), b0.sleeve.mass,
            0.0 if b0.foundation is None else b0.foundation.mass, b0.sleeve_length,
            tuple(b.sleeve.mass for b in lay.bearings),
            tuple(0.0 if b.foundation is None else b.foundation.mass for b in lay.bearings))

        # rigid bodies and foundations as COO triplets added to the banded shaft matrices
        rows, cols, vm, vg, vk, vc = [], [], [], [], [], []
        for node, body in bodies:
            mm, gg = rigid_body_matrices(body.mass, body.polar_inertia, body.diametral_inertia)
            idx = np.arange(DOF_PER_NODE * node, DOF_PER_NODE * node + 4)
            r, c = np.meshgrid(idx, idx, indexing="ij")
            rows.append(r.ravel())
            cols.append(c.ravel())
            vm.append(mm.ravel())
            vg.append(gg.ravel())
            vk.append(np.zeros(16))
            vc.append(np.zeros(16))
        for b, spec in enumerate(lay.bearings):
            f = spec.foundation
            if f is None:
                continue
            fd2 = self.foundation_dofs[b]
            rows.append(fd2)
            cols.append(fd2)
            vm.append(np.full(2, f.mass))
            vg.append(np.zeros(2))
            vk.append(np.array([f.stiffness_y, f.stiffness_z]))
            vc.append(np.array([f.damping_y, f.damping_z]))
        r_a, c_a = np.concatenate(rows), np.concatenate(cols)
        shape = (self.n_dof, self.n_dof)

        def padded(shaft: sp.spmatrix) -> sp.csr_matrix:
            return sp.block_diag([shaft, sp.csr_matrix((n_found, n_found))], format="csr") if n_found else \
                sp.csr_matrix(shaft)

        def total(shaft: sp.csr_matrix, vals: list[np.ndarray]) -> sp.csr_matrix:
            extra = sp.csr_matrix((np.concatenate(vals), (r_a, c_a)), shape=shape)
            return (padded(shaft) + extra).tocsr()

        self.M = total(m_s, vm)
        self.G = total(g_s, vg)
        self.K = total(k_s, vk)
        c_shaft = lay.damping_alpha * m_s + lay.damping_beta * k_s
        self.C = total(sp.csr_matrix(c_shaft), vc)
        # rigid-body inertia on the shaft nodes also gets alpha-proportional damping
        if lay.damping_alpha:
            rotor_m = self.M[:n_shaft, :n_shaft] - m_s
            self.C = self.C + padded(lay.damping_alpha * rotor_m)
        self.C.eliminate_zeros()

        g0 = lay.gravity
        fg = np.zeros(self.n_dof)
        fg[:n_shaft] = shaft_gravity_load(self.element_sections, self.node_x, g0)
        for node, body in bodies:
            fg[DOF_PER_NODE * node + 1] -= body.mass * g0
        for b, spec in enumerate(lay.bearings):
            if spec.foundation is not None:
                fg[self.foundation_dofs[b, 1]] -= spec.foundation.mass * g0
        self.f_gravity = fg

        self.bearings = tuple(ShortBearing(b.journal_diameter / 2, b.length, b.radial_clearance, b.viscosity)
                              for b in lay.bearings)
        self.bearing = self.bearings[0]
        self.clearances = np.array([b.clearance for b in self.bearings])
        self._film = FilmArrays(self.clearances, np.array([b.force_scale for b in self.bearings]))
        self._film_by_ndim: dict[int, FilmArrays] = {}
        self.actuator_bearings = tuple(a.bearing for a in lay.actuators)
        self.n_actuators = na = len(lay.actuators)
        self.actuator_dofs = np.array([self.foundation_dofs[b, 0] for b in self.actuator_bearings], dtype=int)
        self.actuator_gamma = np.array([a.gamma for a in lay.actuators], dtype=float)
        gammas = set(self.actuator_gamma.tolist())
        self.gamma = gammas.pop() if len(gammas) == 1 else (0.0 if not gammas else self.actuator_gamma.copy())
        if self.n_dof <= DENSE_LIMIT:
            self._m_inv = la.inv(self.M.toarray())
            self._m_lu = None
        else:
            self._m_inv = None
            self._m_lu = spla.splu(self.M.tocsc())
        # M^-1 applied once to the loads that rhs() needs: gravity, bearing pairs and actuators
        self._acc_gravity = self.solve_mass(self.f_gravity)
        pair = np.ascontiguousarray(rel.T)  # column 2b+c: +1 on journal (b, c), -1 on its foundation
        act = np.zeros((self.n_dof, na))
        act[self.actuator_dofs, np.arange(na)] = 1.0
        self._acc_bearing = self.solve_mass(pair)
        self._acc_control = self.solve_mass(act)
        self._operator_cache: tuple[float, object] | None = None

    def gamma_vector(self, gamma=None) -> np.ndarray:
        """The cubic gain of every actuator (Eq. 10): the scenario's, or one value (or vector) for all."""
        if gamma is None:
            return self.actuator_gamma
        g = np.asarray(gamma, dtype=float)
        return np.full(self.n_actuators, float(g)) if g.ndim == 0 else g.reshape(self.n_actuators)

    def film_parameters(self, batch_ndim: int = 0) -> FilmArrays:
        """All bearings' film parameters as arrays of shape (n_bearings, 1, ...) broadcasting over a batch."""
        film = self._film_by_ndim.get(batch_ndim)
        if film is None:
            shape = (self.n_bearings,) + (1,) * batch_ndim
            film = FilmArrays(self._film.clearance.reshape(shape), self._film.force_scale.reshape(shape))
            self._film_by_ndim[batch_ndim] = film
        return film

    # ----------------------------------------------------------------------------------------
    @property
    def n_state(self) -> int:
        return 2 * self.n_dof

    def solve_mass(self, rhs: np.ndarray) -> np.ndarray:
        """M^-1 rhs for a vector or a matrix of columns."""
        if self._m_inv is not None:
            return self._m_inv @ rhs
        return self._m_lu.solve(np.asarray(rhs))

    def structural_damping(self, speed_rad_s: float) -> sp.csr_matrix:
        """C + Omega G (rotor and foundation; bearings excluded)."""
        return (self.C + speed_rad_s * self.G).tocsr()

    def relative(self, x: np.ndarray) -> np.ndarray:
        """Journal-minus-foundation (y, z) at each bearing of a displacement (or velocity) vector,
        shape (n_bearings, 2[, batch]); a bearing on rigid ground gives the journal's own motion."""
        j, f = self.journal_dofs, self.foundation_dofs
        if not self._any_ground:
            return x[j] - x[f]
        r = np.array(x[j])
        live = ~self.grounded
        r[live] = r[live] - x[f[live]]
        return r

    def relative_motion(self, x: np.ndarray, v: np.ndarray):
        """Journal-minus-foundation displacement and velocity at each bearing, each shape (n_b, 2[, batch])."""
        return self.relative(x), self.relative(v)

    def eccentricity(self, x: np.ndarray) -> np.ndarray:
        """Eccentricity ratio of every journal, shape (n_bearings[, batch])."""
        r = self.relative(x)
        c = self.clearances.reshape((-1,) + (1,) * (r.ndim - 2))
        return np.hypot(r[:, 0], r[:, 1]) / c

    def bearing_forces(self, x: np.ndarray, v: np.ndarray, speed_rad_s: float, *, check: bool = True):
        """Film forces on the journals, shape (n_bearings, 2 [y, z][, batch]); BearingContact at eps >= 1."""
        r, rd = self.relative_motion(x, v)
        nb = self.n_bearings
        if check:
            c = self.clearances.reshape((-1,) + (1,) * (r.ndim - 2))
            eps = np.hypot(r[:, 0], r[:, 1]) / c
            worst = int(np.argmax(np.max(eps.reshape(nb, -1), axis=1)))
            if np.any(eps >= 1.0) or not np.all(np.isfinite(eps)):
                raise BearingContact(worst, float(np.max(eps.reshape(nb, -1)[worst])))
        fy, fz = film_force(self.film_parameters(r.ndim - 2), r[:, 0], r[:, 1], rd[:, 0], rd[:, 1], speed_rad_s)
        return np.stack([fy, fz], axis=1)

    def nonlinear_load(self, x: np.ndarray, v: np.ndarray, speed_rad_s: float, gamma: float | None = None,
                       control_force: np.ndarray | None = None) -> np.ndarray:
        """Bearing forces (journal and reaction), control force and gravity as a nodal load vector."""
        g = self.gamma_vector(gamma).reshape((-1,) + (1,) * (x.ndim - 1))
        fb = self.bearing_forces(x, v, speed_rad_s)
        load = np.zeros((self.n_dof, *x.shape[1:]))
        j, f = self.journal_dofs, self.foundation_dofs
        load[j] += fb
        live = ~self.grounded
        load[f[live]] -= fb[live]
        fy_dofs = self.actuator_dofs
        if np.any(g != 0.0):
            load[fy_dofs] += g * x[fy_dofs] ** 3
        if control_force is not None:
            load[fy_dofs] += np.asarray(control_force).reshape(self.n_actuators, *x.shape[1:])
        load += self.f_gravity.reshape((-1,) + (1,) * (x.ndim - 1))
        return load

    def linear_operator(self, speed_rad_s: float):
        """-M^-1 [K, C + Omega G] (bearings excluded), cached for the last speed: dense, or a callable."""
        if self._operator_cache is not None and self._operator_cache[0] == speed_rad_s:
            return self._operator_cache[1]
        if self._m_inv is not None:
            op = -self._m_inv @ sp.hstack([self.K, self.structural_damping(speed_rad_s)]).toarray()
        else:
            KD = sp.hstack([self.K, self.structural_damping(speed_rad_s)]).tocsr()
            op = lambda w: -self.solve_mass(KD @ w)  # noqa: E731
        self._operator_cache = (speed_rad_s, op)
        return op

    def rhs(self, w: np.ndarray, speed_rad_s: float, gamma: float | None = None,
            control_force: np.ndarray | None = None) -> np.ndarray:
        """w' = F(w): the full nonlinear vector field (Eq. 11 before linearization).

        ``w`` may have trailing batch columns, shape (n_state[, m]). Raises BearingContact at eps >= 1.
        """
        n = self.n_dof
        x, v = w[:n], w[n:]
        g = self.gamma_vector(gamma).reshape((-1,) + (1,) * (x.ndim - 1))
        na = self.n_actuators
        op = self.linear_operator(speed_rad_s)
        acc = op @ w if isinstance(op, np.ndarray) else op(w)
        fb = self.bearing_forces(x, v, speed_rad_s)  # (n_bearings, 2 [y, z][, m])
        acc = acc + self._acc_bearing @ fb.reshape(2 * self.n_bearings, *x.shape[1:])
        cubic = bool(g.any())
        if cubic or control_force is not None:
            fc = np.zeros((na, *x.shape[1:]))
            if cubic:
                fc = fc + g * x[self.actuator_dofs] ** 3
            if control_force is not None:
                fc = fc + np.asarray(control_force, dtype=float).reshape(na, *x.shape[1:])
            acc = acc + self._acc_control @ fc
        acc = acc + self._acc_gravity.reshape((-1,) + (1,) * (x.ndim - 1))
        return np.concatenate([v, acc])

    def bearing_tangent(self, x: np.ndarray, v: np.ndarray, speed_rad_s: float):
        """Bearing stiffness S and damping R as sparse N x N matrices (Eq. 1 sign: on the left side)."""
        r, rd = self.relative_motion(x, v)
        _, _, jac = film_force_jacobian(self.film_parameters(), r[:, 0], r[:, 1], rd[:, 0], rd[:, 1], speed_rad_s)
        # jac[comp, var, bearing]; the force on the journal is +f, on the foundation -f
        rows, cols, sv, rv = [], [], [], []
        for b in range(self.n_bearings):
            kb = jac[:, :2, b]
            cb = jac[:, 2:, b]
            jd, fd = self.journal_dofs[b], self.foundation_dofs[b]
            ends = ((jd, -1.0, 1.0),) if self.grounded[b] else ((jd, -1.0, 1.0), (fd, 1.0, -1.0))
            for (ri, si, _) in ends:
                for (ci, _, sj) in ends:
                    rr, cc = np.meshgrid(ri, ci, indexing="ij")
                    rows.append(rr.ravel())
                    cols.append(cc.ravel())
                    sv.append((si * sj * kb).ravel())
                    rv.append((si * sj * cb).ravel())
        rows_a, cols_a = np.concatenate(rows), np.concatenate(cols)
        shape = (self.n_dof, self.n_dof)
        S = sp.csr_matrix((np.concatenate(sv), (rows_a, cols_a)), shape=shape)
        R = sp.csr_matrix((np.concatenate(rv), (rows_a, cols_a)), shape=shape)
        return S, R

    def control_tangent(self, x: np.ndarray, gamma: float | None = None) -> sp.csr_matrix:
        """d(-f_c)/dx: the tangent stiffness of the cubic control force (zero at u_yf = 0)."""
        g = self.gamma_vector(gamma)
        fy = self.actuator_dofs
        return sp.csr_matrix((-3.0 * g * x[fy] ** 2, (fy, fy)), shape=(self.n_dof, self.n_dof))

    def second_order_matrices(self, w: np.ndarray, speed_rad_s: float, gamma: float | None = None):
        """Tangent M, D, K of Eq. (4) at state w: D = C + Omega G + R, K = K + S (+ control)."""
        n = self.n_dof
        S, R = self.bearing_tangent(w[:n], w[n:], speed_rad_s)
        D = (self.structural_damping(speed_rad_s) + R).tocsr()
        K = (self.K + S + self.control_tangent(w[:n], gamma)).tocsr()
        return self.M, D, K

    def jacobian(self, w: np.ndarray, speed_rad_s: float, gamma: float | None = None,
                 sparse: bool = False):
        """Exact Jacobian dF/dw of :meth:`rhs` (dense, or sparse first-order form when ``sparse``)."""
        n = self.n_dof
        _, D, K = self.second_order_matrices(w, speed_rad_s, gamma)
        if sparse and self._m_inv is None:
            raise ValueError("sparse state Jacobian needs M^-1; use the generalized form instead")
        mk = self.solve_mass(K.toarray())
        md = self.solve_mass(D.toarray())
        top = np.hstack([np.zeros((n, n)), np.eye(n)])
        return np.vstack([top, np.hstack([-mk, -md])])


    def jacobian_batch(self, W: np.ndarray, speed_rad_s: float, gamma: float | None = None) -> np.ndarray:
        """Exact Jacobians at every column of W (n_state, m), shape (m, n_state, n_state), vectorised.

        Only the bearings (and the control force) vary from point to point, so each Jacobian is the
        fixed linear part plus a rank-4 update M^-1 P dF_b(r, r') P^T.
        """
        if self._m_inv is None:
            raise ValueError("jacobian_batch needs a dense M^-1 (models up to DENSE_LIMIT DOFs)")
        n = self.n_dof
        m = W.shape[1]
        g = self.gamma_vector(gamma)
        base = np.zeros((2 * n, 2 * n))
        base[:n, n:] = np.eye(n)
        base[n:] = self.linear_operator(speed_rad_s)
        out = np.broadcast_to(base, (m, 2 * n, 2 * n)).copy()
        r, rd = self.relative_motion(W[:n], W[n:])
        _, _, jac = film_force_jacobian(self.film_parameters(1), r[:, 0], r[:, 1], rd[:, 0], rd[:, 1], speed_rad_s)
        # jac: (2 comps, 4 vars, n_bearings, m); the force pair column 2b+c acts through _acc_bearing
        for b in range(self.n_bearings):
            cols = np.concatenate([self.journal_dofs[b], n + self.journal_dofs[b]])
            fcols = np.concatenate([self.foundation_dofs[b], n + self.foundation_dofs[b]])
            for c in range(2):
                gb = jac[c, :, b, :].T  # (m, 4): d f_bc / d (ry, rz, vy, vz)
                acc = self._acc_bearing[:, 2 * b + c]  # (n,)
                upd = acc[None, :, None] * gb[:, None, :]  # (m, n, 4)
                out[:, n:, :][:, :, cols] += upd
                if not self.grounded[b]:
                    out[:, n:, :][:, :, fcols] -= upd
        if np.any(g != 0.0):
            fy = self.actuator_dofs
            for a in range(self.n_actuators):
                k = 3.0 * g[a] * W[fy[a]] ** 2  # (m,)
                out[:, n:, fy[a]] += self._acc_control[:, a][None, :] * k[:, None]
        return out


def build_model(scenario: Scenario) -> RotorModel:
    """Assemble the rotor-foundation-bearing model of a scenario."""
    return RotorModel(scenario)
