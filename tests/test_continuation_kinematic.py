"""Elimination of the positions (q' = K v) from the collocation blocks: the same solution as the general path."""

from __future__ import annotations

import numpy as np
import pytest

from plant.continuation import PeriodicOptions, continue_equilibria, continue_periodic_orbits
from plant.continuation.collocation import Collocation
from plant.continuation.kinematic import KinematicIntervals, kinematic_coupling


def _interval_blocks(coll: Collocation, A: np.ndarray, hT: np.ndarray) -> np.ndarray:
    """The dense interval blocks D[k,i] I - hT L[k,i] A_k, assembled entry by entry (the oracle's matrix)."""
    N, m, n, _ = A.shape
    B = np.zeros((N, m * n, (m + 1) * n))
    for j in range(N):
        for k in range(m):
            for i in range(m + 1):
                B[j, k * n:(k + 1) * n, i * n:(i + 1) * n] = coll.D[k, i] * np.eye(n) - hT[j] * coll.L[k, i] * A[j, k]
    return B


@pytest.mark.parametrize(("ncol", "nq", "nv"), [(4, 5, 5), (3, 2, 4), (7, 3, 3)])
def test_interval_solve_equals_the_dense_lu_to_rounding(ncol, nq, nv):
    """Oracle: numpy's dense LU of the assembled interval block (the uncondensed path), random Jacobians
    with position rows [0, K] and a random non-identity K."""
    rng = np.random.default_rng(ncol)
    N, n = 4, nq + nv
    coll = Collocation(N, ncol)
    K = rng.standard_normal((nq, nv))
    A = 3 * rng.standard_normal((N, ncol, n, n))
    A[:, :, :nq, :nq] = 0.0
    A[:, :, :nq, nq:] = K
    hT = rng.uniform(0.05, 0.5, N)
    assert np.array_equal(kinematic_coupling(A, nq), K)
    B = _interval_blocks(coll, A, hT)
    ki = KinematicIntervals(coll.D, coll.L, A, hT, nq, K)
    r = rng.standard_normal((N, ncol * n, 3))
    ref = np.array([np.linalg.solve(B[j, :, n:], r[j]) for j in range(N)])
    assert np.max(np.abs(ki.solve(r) - ref)) < 1e-12 * np.max(np.abs(ref))
    assert np.max(np.abs(ki.solve(r[:, :, 0]) - ref[:, :, 0])) < 1e-12 * np.max(np.abs(ref))


def test_coupling_is_rejected_when_the_position_rows_vary():
    """Oracle: the definition: position rows must be [0, K] with the same K at every point."""
    A = np.zeros((2, 3, 4, 4))
    A[:, :, :2, 2:] = np.eye(2)
    assert kinematic_coupling(A, 2) is not None
    B = A.copy()
    B[1, 2, 0, 3] = 1e-3
    assert kinematic_coupling(B, 2) is None
    B = A.copy()
    B[0, 0, 1, 0] = 1.0
    assert kinematic_coupling(B, 2) is None


class Oscillators:
    """A Rayleigh oscillator (Hopf at p = 0) coupled to two damped ones, x = (q, v), q_i' = k_i v_i."""

    k = np.array([1.0, 2.0, 0.5])
    w2 = np.array([1.0, 3.0, 7.0])

    def f(self, x: np.ndarray, p: float) -> np.ndarray:
        q, v = x[:3], x[3:]
        acc = -self.w2 * q - np.array([-p, 0.4, 0.6]) * v
        acc[0] += -v[0] ** 3 + 0.2 * q[1] * v[2]
        acc[1] += 0.5 * q[0] ** 2
        acc[2] += 0.3 * q[0] * v[0]
        return np.concatenate([self.k * v, acc])

    def jac(self, x: np.ndarray, p: float) -> np.ndarray:
        q, v = x[:3], x[3:]
        J = np.zeros((6, 6))
        J[:3, 3:] = np.diag(self.k)
        J[3:, :3] = -np.diag(self.w2)
        J[3:, 3:] = -np.diag([-p, 0.4, 0.6])
        J[3, 3] += -3 * v[0] ** 2
        J[3, 1] += 0.2 * v[2]
        J[3, 5] += 0.2 * q[1]
        J[4, 0] += q[0]
        J[5, 0] += 0.3 * v[0]
        J[5, 3] += 0.3 * q[0]
        return J


def test_branch_with_positions_eliminated_equals_the_general_branch():
    """Oracle: the general condensed solver on the same collocation equations: p, T, amplitudes and
    Floquet multipliers of the two branches agree to rounding; the fold-free branch is stable."""
    s = Oscillators()
    (H,) = continue_equilibria(s.f, s.jac, np.zeros(6), -0.5, 0.5).hopf_points
    assert H.p == pytest.approx(0.0, abs=1e-8)
    out = {}
    for nq in (0, 3):
        out[nq] = continue_periodic_orbits(s.f, s.jac, H, options=PeriodicOptions(
            ntst=12, step=0.05, max_steps=8, hopf_amplitude=1e-2, n_kinematic=nq))
    a, b = out[0], out[3]
    assert len(a.points) == len(b.points) == 9
    np.testing.assert_allclose(b.p, a.p, atol=1e-11)
    np.testing.assert_allclose(b.period, a.period, rtol=1e-11)
    np.testing.assert_allclose(b.amplitude, a.amplitude, rtol=1e-10)
    np.testing.assert_allclose(b.max_multiplier, a.max_multiplier, atol=1e-10)
    assert np.all(b.stable[1:])


def test_a_system_without_the_structure_is_refused():
    """Oracle: the contract: n_kinematic on a system whose first rows are not q' = K v is a ValueError."""
    s = Oscillators()
    (H,) = continue_equilibria(s.f, s.jac, np.zeros(6), -0.5, 0.5).hopf_points
    with pytest.raises(ValueError, match="n_kinematic=4"):
        continue_periodic_orbits(s.f, s.jac, H, options=PeriodicOptions(ntst=8, max_steps=1, n_kinematic=4))
    with pytest.raises(ValueError, match="n_kinematic"):
        continue_periodic_orbits(s.f, s.jac, H, options=PeriodicOptions(ntst=8, max_steps=1, n_kinematic=6))
