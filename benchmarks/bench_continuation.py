"""Benchmark of plant.continuation on a scalable stiff synthetic problem.

Problem: a supercritical Hopf normal form (cycle frequency ``omega0`` rad/s) driving
``(n-2)/2`` damped oscillators whose natural frequencies are log-spaced from
``fmin`` to ``fmax`` rad/s (damping ratio ``zeta``), with a weak back-coupling; for
``--jac dense`` the state is mixed by a random orthogonal matrix so that ``f_x`` is
a full ``n x n`` matrix (like a modal rotor model), for ``--jac sparse`` it is left
block-sparse.  Eigenvalues spread from ~1 to ~1e4 rad/s, as on the rotor.

Run (the script pins OpenBLAS to one thread unless OPENBLAS_NUM_THREADS is set):

    .venv/bin/python benchmarks/bench_continuation.py --n 80 --jac dense --points 100
    .venv/bin/python benchmarks/bench_continuation.py --n 400 --jac sparse --points 30
    .venv/bin/python benchmarks/bench_continuation.py --rotor 0.0175 --points 20 --meshes 40,60,80

``--rotor L_B`` times the rotor's own continuation instead (CPU time per step, medians, the amplitude
against the finest mesh).

Reports the median over ``--repeats`` runs of the wall time of the periodic branch
(Hopf switch included), time per point, and linearizations per point.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small dense blocks: threads only hurt

import argparse  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402

from plant.continuation import (  # noqa: E402
    EquilibriumOptions,
    PeriodicOptions,
    continue_equilibria,
    continue_periodic_orbits,
)


class StiffSynthetic:
    """Hopf normal form + damped modes (1 .. 1e4 rad/s), optionally densely mixed."""

    def __init__(self, n: int = 80, *, omega0: float = 100.0, zeta: float = 0.05,
                 fmin: float = 1.0, fmax: float = 1e4, coupling: float = 0.3,
                 dense: bool = True, seed: int = 0):
        if n < 4 or n % 2:
            raise ValueError("n must be even and >= 4")
        rng = np.random.default_rng(seed)
        self.n, self.w0, self.dense = n, omega0, dense
        k = (n - 2) // 2
        wm = np.geomspace(fmin, fmax, k)
        self.k = k
        self.Bf = coupling * rng.standard_normal(k) * wm  # forcing of the modes by u1 u2
        self.Cb = 0.1 * coupling * rng.standard_normal((2, k))  # back-coupling
        L = np.zeros((n, n))
        for i in range(k):
            a = 2 + 2 * i
            L[a, a + 1] = 1.0
            L[a + 1, a] = -wm[i] ** 2
            L[a + 1, a + 1] = -2 * zeta * wm[i]
        self.L = L
        self.Ls = sp.csr_matrix(L)
        self.Q = np.linalg.qr(rng.standard_normal((n, n)))[0] if dense else None

    def _core(self, Z: np.ndarray, p: float) -> np.ndarray:
        u1, u2 = Z[0], Z[1]
        g = p - (u1**2 + u2**2)
        F = np.asarray(self.Ls @ Z)
        d = Z[2::2]
        F[0] += self.w0 * (g * u1 - u2 + self.Cb[0] @ d)
        F[1] += self.w0 * (u1 + g * u2 + self.Cb[1] @ d)
        F[3::2] += self.Bf[:, None] * (u1 * u2)[None, :]
        return F

    def _core_jac(self, Z: np.ndarray, p: float) -> np.ndarray:
        M, n, w0 = Z.shape[1], self.n, self.w0
        u1, u2 = Z[0], Z[1]
        g = p - (u1**2 + u2**2)
        A = np.broadcast_to(self.L, (M, n, n)).copy()
        A[:, 0, 0] += w0 * (g - 2 * u1**2)
        A[:, 0, 1] += w0 * (-1 - 2 * u1 * u2)
        A[:, 1, 0] += w0 * (1 - 2 * u1 * u2)
        A[:, 1, 1] += w0 * (g - 2 * u2**2)
        A[:, 0, 2::2] += w0 * self.Cb[0]
        A[:, 1, 2::2] += w0 * self.Cb[1]
        A[:, 3::2, 0] += self.Bf[None, :] * u2[:, None]
        A[:, 3::2, 1] += self.Bf[None, :] * u1[:, None]
        return A

    def _sparse_jac(self, X: np.ndarray, p: float) -> sp.coo_matrix:
        """Block-diagonal sparse matrix of the M point Jacobians (no dense n x n)."""
        M, n, w0, k = X.shape[1], self.n, self.w0, self.k
        u1, u2 = X[0], X[1]
        g = p - (u1**2 + u2**2)
        Lc = self.Ls.tocoo()
        odd = np.arange(3, n, 2)
        even = np.arange(2, n, 2)
        r = np.concatenate([Lc.row, [0, 0, 1, 1], np.zeros(k, int), np.ones(k, int), odd, odd])
        c = np.concatenate([Lc.col, [0, 1, 0, 1], even, even, np.zeros(k, int), np.ones(k, int)])
        data = np.concatenate([
            np.broadcast_to(Lc.data, (M, Lc.nnz)),
            np.stack([w0 * (g - 2 * u1**2), w0 * (-1 - 2 * u1 * u2),
                      w0 * (1 - 2 * u1 * u2), w0 * (g - 2 * u2**2)], axis=1),
            np.broadcast_to(w0 * self.Cb[0], (M, k)), np.broadcast_to(w0 * self.Cb[1], (M, k)),
            self.Bf[None, :] * u2[:, None], self.Bf[None, :] * u1[:, None]], axis=1)
        off = np.arange(M)[:, None] * n
        return sp.coo_matrix((data.ravel(), ((off + r).ravel(), (off + c).ravel())),
                             shape=(M * n, M * n))

    def f_batch(self, X: np.ndarray, p: float) -> np.ndarray:
        if self.Q is None:
            return self._core(X, p)
        return self.Q @ self._core(self.Q.T @ X, p)

    def f(self, x: np.ndarray, p: float) -> np.ndarray:
        return self.f_batch(np.asarray(x)[:, None], p)[:, 0]

    def jac_batch(self, X: np.ndarray, p: float):
        if self.Q is None:
            return self._sparse_jac(X, p)
        return self.Q @ self._core_jac(self.Q.T @ X, p) @ self.Q.T

    def jac(self, x: np.ndarray, p: float):
        X = np.asarray(x)[:, None]
        if self.Q is None:
            return self._sparse_jac(X, p).tocsr()
        return self.jac_batch(X, p)[0]


def run_once(n: int, jac: str, points: int, ntst: int, ncol: int,
             floquet: str | int = "all") -> dict[str, float]:
    prob = StiffSynthetic(n, dense=jac == "dense")
    t0 = time.perf_counter()
    eq = continue_equilibria(prob.f, prob.jac, np.zeros(n), -0.2, 0.2,
                             options=EquilibriumOptions(step=0.05, step_max=0.1))
    t_eq = time.perf_counter() - t0
    (hopf,) = eq.hopf_points
    opts = PeriodicOptions(ntst=ntst, ncol=ncol, max_steps=points - 1, step=0.02,
                           step_max=0.5, hopf_amplitude=1e-3, floquet=floquet)
    t0 = time.perf_counter()
    br = continue_periodic_orbits(prob.f, prob.jac, hopf, f_batch=prob.f_batch,
                                  jac_batch=prob.jac_batch, options=opts)
    t_po = time.perf_counter() - t0
    k = len(br.points)
    return {"t_eq": t_eq, "t_branch": t_po, "points": k, "per_point": t_po / k,
            "lin_per_point": br.n_linearizations / k, "p_end": float(br.p[-1]),
            "amp_end": float(br.amplitude[-1]),
            "trivial_err": max(abs(q.trivial - 1) for q in br.points)}


def _monotone_head(p: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The branch up to its first turn in p (where amplitude is a function of p), sorted by p."""
    dp = np.sign(np.diff(p))
    k = int(np.argmax(dp != dp[0])) + 1 if np.any(dp != dp[0]) else p.size
    order = np.argsort(p[:k])
    return p[:k][order], a[:k][order]


def run_rotor(length: float, steps: int, meshes: list[int], repeats: int) -> None:
    """The rotor's continuation (``rotor-cosim continue``'s path) per mesh: CPU time per step (median of
    ``repeats``, so other jobs on the machine do not count) and the amplitude against the finest mesh."""
    from plant.linear import instability_speed
    from plant.model import build_model
    from plant.rotor_continuation import continue_rotor_cycles
    from plant.scenario import resolve_scenario

    model = build_model(resolve_scenario(None, [f"bearing.length={length}"]))
    w = instability_speed(model).speed_rad_s
    results = {}
    for ntst in meshes:
        cpu, wall = [], []
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            br = continue_rotor_cycles(model, omega_w=w, max_steps=steps, ntst=ntst)
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        pts = br.points
        p = np.array([q["speed_offset_rpm"] for q in pts])
        a = np.array([q["amplitude_rms_bearing1"] for q in pts])
        results[ntst] = (statistics.median(cpu) / len(pts), statistics.median(wall) / len(pts),
                         br.raw.n_linearizations / len(pts), p, a, cpu)
    fine = max(meshes)
    pf, af = _monotone_head(results[fine][3], results[fine][4])
    load = os.getloadavg()
    print(f"rotor L_b = {length} m, {steps} steps, repeats {repeats}, load average {load[0]:.1f} "
          f"{load[1]:.1f} {load[2]:.1f}, OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")
    for ntst in meshes:
        cpu_step, wall_step, lin, p, a, cpu = results[ntst]
        pc, ac = _monotone_head(p, a)
        inside = (pc >= pf[0]) & (pc <= pf[-1])
        diff = float(np.max(np.abs(ac[inside] - np.interp(pc[inside], pf, af)))) if np.any(inside) else np.nan
        print(f"NTST {ntst:3d}: CPU {cpu_step * 1e3:.0f} ms/step (runs {', '.join(f'{c:.1f}' for c in cpu)} s), "
              f"wall {wall_step * 1e3:.0f} ms/step, {lin:.2f} Jacobians/step, "
              f"max |RMS - RMS(NTST {fine})| = {diff:.1e} c_r, CPU ratio to NTST {fine} "
              f"{cpu_step / results[fine][0]:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rotor", type=float, metavar="L_B",
                    help="time the rotor (bearing length L_B, m) instead of the synthetic problem")
    ap.add_argument("--meshes", default="60,80", help="--rotor: NTST values, the largest is the reference")
    ap.add_argument("--n", type=int, default=80)
    ap.add_argument("--jac", choices=("dense", "sparse"), default="dense")
    ap.add_argument("--points", type=int, default=100)
    ap.add_argument("--ntst", type=int, default=40)
    ap.add_argument("--ncol", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--floquet", default="all",
                    help="'all', 'none' or k (ARPACK, k largest multipliers)")
    a = ap.parse_args()
    if a.rotor is not None:
        run_rotor(a.rotor, a.points, [int(v) for v in a.meshes.split(",")], a.repeats)
        return
    floquet = a.floquet if a.floquet in ("all", "none") else int(a.floquet)
    runs = [run_once(a.n, a.jac, a.points, a.ntst, a.ncol, floquet) for _ in range(a.repeats)]
    med = {key: statistics.median(r[key] for r in runs) for key in runs[0]}
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, "
          f"python {platform.python_version()}, numpy {np.__version__}, "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")
    print(f"n={a.n} jac={a.jac} ntst={a.ntst} ncol={a.ncol} points={a.points} "
          f"floquet={a.floquet} repeats={a.repeats}")
    print("runs (branch s): " + ", ".join(f"{r['t_branch']:.2f}" for r in runs))
    print(f"median: equilibria {med['t_eq']:.3f} s | branch {med['t_branch']:.2f} s for "
          f"{med['points']:.0f} cycles | {med['per_point'] * 1e3:.0f} ms/cycle | "
          f"{med['lin_per_point']:.2f} Jacobians/cycle | p_end {med['p_end']:.4g} | "
          f"amplitude_end {med['amp_end']:.4g} | max |trivial-1| {med['trivial_err']:.1e}")


if __name__ == "__main__":
    main()
