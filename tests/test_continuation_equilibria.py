"""Equilibrium continuation: Hopf and fold detection against closed-form oracles."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from test_continuation_systems import HiddenNormalForm, NormalForm

from plant.continuation import EquilibriumOptions, Status, continue_equilibria


def brusselator(A: float):
    def f(x, B):
        return np.array([A - (B + 1) * x[0] + x[0] ** 2 * x[1], B * x[0] - x[0] ** 2 * x[1]])

    def jac(x, B):
        return np.array([[-(B + 1) + 2 * x[0] * x[1], x[0] ** 2],
                         [B - 2 * x[0] * x[1], -x[0] ** 2]])

    return f, jac


@pytest.mark.parametrize("A", [1.0, 2.0])
def test_brusselator_hopf_point(A):
    """Oracle: Brusselator equilibrium (A, B/A) has its Hopf point at B = 1 + A^2, omega = A."""
    f, jac = brusselator(A)
    br = continue_equilibria(f, jac, [A, 1.0 / A], 1.0, 2.0 + A**2,
                             options=EquilibriumOptions(step=0.1, step_max=0.3))
    assert br.status is Status.UPPER_BOUND
    assert br.p[-1] == pytest.approx(2.0 + A**2, abs=1e-12)
    hopf = br.hopf_points
    assert len(hopf) == 1
    H = hopf[0]
    assert H.p == pytest.approx(1 + A**2, abs=1e-9)
    assert H.omega == pytest.approx(A, abs=1e-9)
    np.testing.assert_allclose(H.x, [A, (1 + A**2) / A], atol=1e-9)
    # q is an eigenvector for i omega, normalised as documented
    Jh = jac(H.x, H.p)
    np.testing.assert_allclose(Jh @ H.q, 1j * H.omega * H.q, atol=1e-8)
    assert np.linalg.norm(H.q) == pytest.approx(1.0)
    assert abs(H.q.real @ H.q.imag) < 1e-12
    assert np.linalg.norm(H.q.real) >= np.linalg.norm(H.q.imag)
    # stability: stable before, unstable after
    assert br.stable[0] and not br.stable[-1]
    assert np.all(br.n_unstable[br.p > 1 + A**2 + 1e-6] == 2)


def test_fold_of_equilibria_located():
    """Oracle: x' = p - x^2 has a fold at p = 0, x = 0 (p decreasing from 1 turns back)."""
    br = continue_equilibria(lambda x, p: np.array([p - x[0] ** 2, -x[1]]), None,
                             [1.0, 0.0], 1.0, -1.0,
                             options=EquilibriumOptions(step=0.05, step_max=0.2, max_steps=60))
    folds = br.folds
    assert len(folds) == 1
    assert folds[0].p == pytest.approx(0.0, abs=1e-10)
    assert abs(folds[0].x[0]) < 1e-5
    assert not br.hopf_points
    assert br.p.min() > -1e-9  # the branch turned back


def test_hopf_in_hidden_50d_system_sparse_and_dense():
    """Oracle: normal form hidden by an orthogonal change of coordinates: Hopf at p = 0,
    omega = 2, with 48 extra stable modes whose complex eigenvalues are closer to the
    imaginary axis than the Hopf pair before the crossing (tracking must not be fooled)."""
    nf = NormalForm(2.0, -1.0)
    for sparse in (False, True):
        sysm = HiddenNormalForm(50, nf, seed=2, sparse=sparse)
        br = continue_equilibria(sysm.f, sysm.jac, np.zeros(50), -0.5, 0.3,
                                 options=EquilibriumOptions(step=0.1, step_max=0.2))
        (H,) = br.hopf_points
        assert H.p == pytest.approx(0.0, abs=1e-10)
        assert H.omega == pytest.approx(2.0, abs=1e-10)
        J = sysm.jac(H.x, H.p)
        J = J.toarray() if sp.issparse(J) else J
        np.testing.assert_allclose(J @ H.q, 2j * H.q, atol=1e-8)


def test_no_false_hopf_when_real_pair_turns_complex():
    """Oracle: A(p) = [[1, 1], [-p, 1]] has eigenvalues 1 +- sqrt(-p): a real unstable pair
    that becomes a complex unstable pair at p = 0 without crossing the imaginary axis,
    so no Hopf point may be reported."""

    def f(x, p):
        return np.array([x[0] + x[1], -p * x[0] + x[1]])

    br = continue_equilibria(f, None, [0.0, 0.0], -0.5, 0.5,
                             options=EquilibriumOptions(step=0.05, step_max=0.1))
    assert br.status is Status.UPPER_BOUND
    assert not br.hopf_points
    assert np.all(br.n_unstable == 2)


def test_equilibrium_option_errors_name_the_option():
    """Oracle: the documented validation messages."""
    with pytest.raises(ValueError, match="step_min"):
        EquilibriumOptions(step_min=-1.0)
    with pytest.raises(ValueError, match="step must lie in"):
        EquilibriumOptions(step=1.0, step_max=0.1)
    with pytest.raises(ValueError, match="newton"):
        EquilibriumOptions(newton="quasi")
    with pytest.raises(ValueError, match="max_steps"):
        EquilibriumOptions(max_steps=0)
    with pytest.raises(ValueError, match="p_end"):
        continue_equilibria(lambda x, p: -x, None, [0.0], 1.0, 1.0)
