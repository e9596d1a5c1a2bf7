"""Center Manifold Reduction by the parameterization method, normal-form style (Sect. 2.2).

The first-order system is written as the pencil ``B z' = A z + F(z)`` (z = w - w_e; for the rotor
A = [[0, I], [-K, -D]], B = diag(I, M), F = (0, f_nl)), which is Eq. (11) multiplied by B. The
invariance equation (18) in physical coordinates,

    B DW(p) R(p) = A W(p) + F(W(p)),

is solved order by order (Eqs. 19-21) for W(p) = sum_k W_k p^k and R(p) = sum_k R_k p^k. At each
multi-index k = (k1, k2) of order m:

    (A - Lambda_k B) W_k = B (phi_j R_{j,k} + mixed_k) - F_k,   Lambda_k = k1 lambda_1 + k2 lambda_2,

with F_k the order-m Taylor coefficient of F(W_{<m}(p)), obtained with jets (no coefficient
tables). Terms with k1 - k2 = 1 are (near-)resonant (Eq. 22): they go into the reduced dynamics
through a bordered system [[A - Lambda_k B, -B phi], [psi^H B, 0]], which stays regular at exact
resonance; all others go into W. Only sparse shifted solves in physical coordinates are used
(as in SSMTool), never a full modal matrix. Conjugate symmetry halves the work.

Layer 1 (reduction core): may import layer 0 (jets); it knows nothing of the rotor (the pencil,
the nonlinearity and the critical pair are given).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from plant.jets import JetSpace

# F(space, w_coef) -> F coefficients, both shape (n, space.size): the nonlinearity as a jet map
Nonlinearity = Callable[[JetSpace, np.ndarray], np.ndarray]


class CMRError(RuntimeError):
    """The reduction could not be computed (bad order, no critical pair, singular solve)."""


@dataclass(frozen=True)
class HopfProblem:
    """A pencil with a critical complex pair: A phi = lambda B phi, psi^H A = lambda psi^H B, psi^H B phi = 1."""

    A: sp.csc_matrix
    B: sp.csc_matrix
    nonlinearity: Nonlinearity
    lam: complex
    phi: np.ndarray
    psi: np.ndarray


@dataclass
class Parameterization:
    """W(p) and the reduced dynamics r(p) in Hopf normal form (Eq. 23) up to ``order``."""

    order: int
    space: JetSpace
    W: np.ndarray  # (n, space.size) complex coefficients, W[:, index(k)] = W_k
    lam: complex
    resonant: list[complex]  # R_{1,(n+1,n)} for n = 1 .. (order-1)/2 (R21, R32, R43, ...)
    warnings: list[str] = field(default_factory=list)

    @property
    def amplitude_coefficients(self) -> np.ndarray:
        """[b1, c1, d1, ...] of Eq. (24a): a' = b1 a + c1 a^3 + d1 a^5 + ..."""
        return np.array([self.lam.real] + [r.real for r in self.resonant])

    @property
    def phase_coefficients(self) -> np.ndarray:
        """[b2, c2, d2, ...] of Eq. (24b): theta' = b2 + c2 a^2 + d2 a^4 + ..."""
        return np.array([self.lam.imag] + [r.imag for r in self.resonant])

    def truncated(self, order: int) -> Parameterization:
        """The same expansion cut at ``order`` (odd, <= self.order): W and r of that order, for free.

        The invariance equation is solved order by order and no coefficient of degree m depends on
        higher ones, so the truncation equals a reduction computed at ``order`` directly.
        """
        order = check_order(order)
        if order > self.order:
            raise CMRError(f"cannot truncate an order-{self.order} expansion at order {order}")
        space = JetSpace(2, order)
        return Parameterization(order, space, self.W[:, : space.size].copy(), self.lam,
                                list(self.resonant[: (order - 1) // 2]), list(self.warnings))

    def monomials(self, p1: np.ndarray) -> np.ndarray:
        """p^k for p = (p1, conj(p1)) for every basis monomial, shape (size, len(p1))."""
        p1 = np.atleast_1d(p1)
        ex = self.space.exponents
        return p1[None, :] ** ex[:, 0:1] * np.conj(p1)[None, :] ** ex[:, 1:2]

    def evaluate(self, p1: np.ndarray, rows: np.ndarray | slice | None = None) -> np.ndarray:
        """Real state deviation W(p) at p = (p1, conj p1) (Eq. 17a), shape (n_rows, len(p1))."""
        W = self.W if rows is None else self.W[rows]
        return np.real(W @ self.monomials(p1))

    def reduced_rhs(self, p1: np.ndarray) -> np.ndarray:
        """r_1(p) of Eq. (23a)."""
        p1 = np.asarray(p1, dtype=complex)
        s = np.abs(p1) ** 2
        out = self.lam * p1
        for n, r in enumerate(self.resonant, start=1):
            out = out + r * p1 * s**n
        return out

    def time_derivative(self, p1: np.ndarray, rows: np.ndarray | slice | None = None) -> np.ndarray:
        """d/dt W(p(t)) along the reduced flow: DW(p) r(p), shape (n_rows, len(p1))."""
        p1 = np.atleast_1d(np.asarray(p1, dtype=complex))
        p2 = np.conj(p1)
        r1 = self.reduced_rhs(p1)
        r2 = np.conj(r1)
        ex = self.space.exponents
        k1, k2 = ex[:, 0:1], ex[:, 1:2]
        with np.errstate(divide="ignore", invalid="ignore"):
            d1 = np.where(k1 > 0, k1 * p1[None, :] ** np.maximum(k1 - 1, 0) * p2[None, :] ** k2, 0)
            d2 = np.where(k2 > 0, k2 * p1[None, :] ** k1 * p2[None, :] ** np.maximum(k2 - 1, 0), 0)
        W = self.W if rows is None else self.W[rows]
        return np.real(W @ (d1 * r1[None, :] + d2 * r2[None, :]))


@dataclass(frozen=True)
class OrderControl:
    """How the adaptive order works: raise P from ``first_order`` by ``order_step`` (up to ``max_order``)
    until the fold moves less than ``fold_tol_rpm`` and every valid cycle's RMS amplitude less than
    ``amplitude_tol`` (fraction of c_r), or until ``time_budget_s`` (CPU seconds) would be exceeded."""

    fold_tol_rpm: float = 1e-3
    amplitude_tol: float = 1e-4
    first_order: int = 11
    order_step: int = 4
    max_order: int = 41
    time_budget_s: float = 60.0

    def __post_init__(self) -> None:
        for name in ("fold_tol_rpm", "amplitude_tol", "time_budget_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and np.isfinite(v) and v > 0):
                raise CMRError(f"{name} = {v!r} must be a finite number > 0")
        check_order(self.first_order)
        check_order(self.max_order)
        if self.first_order < 7 or self.max_order < self.first_order:
            raise CMRError(f"orders must satisfy 7 <= first_order <= max_order <= 41, got "
                           f"{self.first_order}, {self.max_order}")
        if not (isinstance(self.order_step, int) and self.order_step >= 2 and self.order_step % 2 == 0):
            raise CMRError(f"order_step = {self.order_step!r} must be an even integer >= 2")


def check_order(order: int) -> int:
    if not isinstance(order, int | np.integer) or isinstance(order, bool) or order < 3 or order % 2 == 0 or order > 41:
        raise CMRError(f"order = {order!r} must be an odd integer in [3, 41]")
    return int(order)


def solve_invariance(problem: HopfProblem, order: int = 5) -> Parameterization:
    """Solve the invariance equation (18) order by order up to ``order`` (odd), normal-form style."""
    return solve_invariance_many(problem, [problem.nonlinearity], order)[0]


def solve_invariance_many(problem: HopfProblem, nonlinearities: list[Nonlinearity],
                          order: int = 5) -> list[Parameterization]:
    """:func:`solve_invariance` for several nonlinearities sharing ``problem``'s linear part (A, B, lambda,
    phi, psi): one sparse LU per shifted system (Eq. 21) serves them all, as a multi-column solve.
    ``problem.nonlinearity`` is not used. Each result is what :func:`solve_invariance` gives alone."""
    order = check_order(order)
    A, B = problem.A.tocsc(), problem.B.tocsc()
    n = A.shape[0]
    lam, phi, psi = problem.lam, problem.phi, problem.psi
    space = JetSpace(2, order)
    nb = len(nonlinearities)
    W = np.zeros((nb, n, space.size), dtype=complex)
    W[:, :, space.index((1, 0))] = phi
    W[:, :, space.index((0, 1))] = np.conj(phi)
    resonant: list[list[complex]] = [[] for _ in range(nb)]
    warnings: list[list[str]] = [[] for _ in range(nb)]
    bphi = B @ phi
    psih_b = np.conj(psi) @ B
    degrees = space.degrees
    for m in range(2, order + 1):
        sub = JetSpace(2, m)
        Fs = []
        for j, nonlinearity in enumerate(nonlinearities):
            w_low = W[j, :, : sub.size].copy()
            w_low[:, degrees[: sub.size] == m] = 0.0
            Fs.append(nonlinearity(sub, w_low))
        for k2 in range(0, m // 2 + 1):
            k1 = m - k2
            k = (k1, k2)
            rhs = np.empty((n, nb), dtype=complex)
            for j in range(nb):
                mixed = np.zeros(n, dtype=complex)
                for nn, r in enumerate(resonant[j], start=1):
                    l1, l2 = k1 - nn, k2 - nn
                    if l2 < 0 or l1 + l2 < 2:
                        continue
                    mixed += W[j, :, space.index((l1, l2))] * (l1 * r + l2 * np.conj(r))
                rhs[:, j] = B @ mixed - Fs[j][:, sub.index(k)]
            shift = k1 * lam + k2 * np.conj(lam)
            L = (A - shift * B).tocsc()
            if k1 - k2 == 1:
                wk, rk = _bordered_solve(L, bphi, psih_b, rhs)
                for j in range(nb):
                    resonant[j].append(complex(rk[j]))
            else:
                wk = _shifted_solve(L, rhs, k, warnings)
            if k1 == k2:
                wk = wk.real.astype(complex)
            W[:, :, space.index(k)] = wk.T
            if k1 != k2:
                W[:, :, space.index((k2, k1))] = np.conj(wk.T)
    return [Parameterization(order, space, W[j], lam, resonant[j], warnings[j]) for j in range(nb)]


def _shifted_solve(L: sp.csc_matrix, rhs: np.ndarray, k: tuple[int, int], warnings: list[list[str]]) -> np.ndarray:
    """Solve L x = rhs for every column of rhs (n, nb); a large residual is a warning of column j's problem."""
    try:
        x = spla.splu(L).solve(rhs)
    except RuntimeError as exc:  # exactly singular: an internal resonance
        raise CMRError(f"shifted system for p^{k} is singular (internal resonance): {exc}") from None
    res = np.linalg.norm(L @ x - rhs, axis=0) / np.maximum(np.linalg.norm(rhs, axis=0), 1e-300)
    for j in np.flatnonzero(res > 1e-6):
        warnings[j].append(f"near-internal resonance at p^{k}: relative residual {res[j]:.1e}")
    return x


def _bordered_solve(L: sp.csc_matrix, bphi: np.ndarray, psih_b: np.ndarray, rhs: np.ndarray):
    """Solve [[L, -B phi], [psi^H B, 0]] [w; r] = [rhs; 0] for every column of rhs (n, nb): regular even
    when L is singular."""
    n = L.shape[0]
    border = sp.bmat([[L, sp.csc_matrix(-bphi.reshape(n, 1))],
                      [sp.csr_matrix(psih_b.reshape(1, n)), None]], format="csc")
    sol = spla.splu(border).solve(np.vstack([rhs, np.zeros((1, rhs.shape[1]))]))
    return sol[:n], sol[n]


# ------------------------------------------------------------------------------------------------
def critical_eigentriplet(A: sp.spmatrix, B: sp.spmatrix, sigma: complex, *, iterations: int = 60,
                          tol: float = 1e-13) -> tuple[complex, np.ndarray, np.ndarray]:
    """Right and left eigenvectors near ``sigma`` by shift-invert (inverse) iteration (Eqs. 14-15).

    One sparse LU of (A - sigma B) serves both: (A - sigma B)^-1 B for the right vector and its
    Hermitian transpose for the left one. Returns (lambda, phi, psi) with psi^H B phi = 1.
    """
    A, B = A.tocsc(), B.tocsc()
    n = A.shape[0]
    lu = spla.splu((A - sigma * B).tocsc().astype(complex))
    rng = np.random.default_rng(12345)
    phi = rng.normal(size=n) + 1j * rng.normal(size=n)
    psi = rng.normal(size=n) + 1j * rng.normal(size=n)
    lam = sigma
    b_h = B.conj().T.tocsr()  # B^H, formed once
    for it in range(iterations):
        phi_new = lu.solve(B @ phi)
        phi_new /= np.linalg.norm(phi_new)
        psi_new = lu.solve(b_h @ psi, trans="H")
        psi_new /= np.linalg.norm(psi_new)
        # converged when both directions stop changing (phase-aligned); a residual test scaled by
        # ||A|| would be far too loose here, since the stiff shaft entries dominate ||A||
        d_phi = np.linalg.norm(phi_new - phi * (np.conj(phi) @ phi_new))
        d_psi = np.linalg.norm(psi_new - psi * (np.conj(psi) @ psi_new))
        phi, psi = phi_new, psi_new
        lam = complex((np.conj(psi) @ (A @ phi)) / (np.conj(psi) @ (B @ phi)))
        if it >= 2 and d_phi < tol and d_psi < tol:
            break
    psi = psi / np.conj(np.conj(psi) @ (B @ phi))
    return lam, phi, psi


def amplitude_roots(coefficients: np.ndarray) -> list[tuple[float, bool]]:
    """Positive roots s = a^2 of b1 + c1 s + d1 s^2 + ... = 0 with their stability (g'(s) < 0)."""
    c = np.asarray(coefficients, dtype=float)
    scale = np.max(np.abs(c[1:])) if len(c) > 1 else 0.0
    while len(c) > 2 and abs(c[-1]) <= 1e-12 * scale:  # rounding-level top terms give spurious roots
        c = c[:-1]
    g = np.polynomial.Polynomial(c)
    dg = g.deriv()
    out = []
    for root in g.roots():
        # s ~ 1e-10 is the Hopf point itself (b1 ~ 0 to rounding), not a cycle
        if abs(root.imag) <= 1e-9 * max(1.0, abs(root)) and root.real > 1e-10:
            s = float(root.real)
            out.append((s, bool(dg(s) < 0)))
    return sorted(out)


def series_radius(coefficients: np.ndarray) -> float | None:
    """Root-test estimate of the radius (in s = a^2) of the amplitude series b1 + c1 s + d1 s^2 + ...

    From the upper half of the K nonlinear coefficients: (|c_{K-j}| / |c_K|)^(1/j), j = K // 2
    (the ratio test of the last two when K = 3), which is far less erratic than one ratio when
    the coefficients alternate in size. None when fewer than three are known (P < 7).
    """
    nonlin = np.abs(np.asarray(coefficients[1:], dtype=float))
    if len(nonlin) < 3 or nonlin[-1] == 0:
        return None
    j = max(1, len(nonlin) // 2)
    if nonlin[-1 - j] == 0:
        return None
    return float((nonlin[-1 - j] / nonlin[-1]) ** (1.0 / j))


def truncation_error(values: list[float]) -> float:
    """Estimated error of the last of a quantity's values at orders P-4, P-2, P.

    The last change d1, enlarged by the geometric tail d1 r / (1 - r) with r = d1 / d0 (capped at 0.9, so
    a non-contracting sequence counts 9 d1): the series' terms fall roughly geometrically with the order.
    Infinite when a value is missing (the cycle does not exist at a lower order).
    """
    v = np.asarray(values, dtype=float)
    if v.size < 2 or not np.all(np.isfinite(v)):
        return float("inf")
    d1 = abs(v[-1] - v[-2])
    if v.size < 3 or d1 == 0.0:
        return float(d1)
    d0 = abs(v[-2] - v[-3])
    r = 0.9 if d0 == 0.0 else min(d1 / d0, 0.9)
    return float(d1 * max(1.0, r / (1.0 - r)))


def orders_needed(values: list[float], tol: float) -> int | None:
    """How many more steps of 2 in the order should bring the error of ``values`` (at P-4, P-2, P) below
    ``tol``, from the observed contraction r = d1 / d0 (None: not contracting or not known)."""
    v = np.asarray(values, dtype=float)
    if v.size < 3 or not np.all(np.isfinite(v)):
        return None
    d1, d0 = abs(v[-1] - v[-2]), abs(v[-2] - v[-3])
    err = truncation_error(values)
    if err <= tol:
        return 0
    if d0 == 0.0 or not d1 < 0.9 * d0:
        return None
    return int(np.ceil(np.log(tol / err) / np.log(d1 / d0)))


def fold_of_cycles(coefficients: np.ndarray) -> tuple[float, float] | None:
    """The turning point of the amplitude equation: (s_f, b1_f) with g'(s_f) = 0, s_f > 0 smallest."""
    nonlin = np.polynomial.Polynomial(np.concatenate([[0.0], coefficients[1:]]))
    d = nonlin.deriv()
    cands = [r.real for r in d.roots() if abs(r.imag) <= 1e-9 * max(1.0, abs(r)) and r.real > 0]
    if not cands:
        return None
    s_f = min(cands)
    return s_f, float(-nonlin(s_f))
