"""Benchmark of the plant FMU (issue 5): time per 10 kHz communication step and limit-cycle accuracy.

    .venv/bin/python benchmarks/bench_fmu.py                      # speed, about 1 min
    .venv/bin/python benchmarks/bench_fmu.py --accuracy           # + 10 s limit cycle vs scipy (~15 min)
    .venv/bin/python benchmarks/bench_fmu.py --accuracy --out benchmarks/RESULTS_fmu.md

Operating point: the default scenario at Omega = omega_w + 10 rpm with gamma = -8.75e13 N/m^3
(a supercritical, stable whirl cycle of about 0.06 c_r RMS at bearing 1), started from the
critical mode and settled for 0.3 s. Two exports: the default one (Omega is *not* a basis speed:
exact vector field, the gyroscopic difference added explicitly) and one with Omega among the basis
speeds (the fast path). Times are medians over ``--repeats`` runs.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _timing import median_time  # benchmarks/_timing.py, beside this script
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from scipy.integrate import solve_ivp

from fmu_export import variables as V
from fmu_export.build import build_fmu, default_basis_speeds
from fmu_export.modal import output_dofs
from fmu_export.stepper import PlantStepper, initialize
from plant.equilibrium import solve_equilibrium
from plant.linear import instability_speed
from plant.model import BearingContact, build_model
from plant.scenario import load_scenario
from plant.transient import simulate_transient

H = 1e-4
GAMMA = -8.75e13  # N/m^3: makes the Hopf point supercritical with a ~0.06 c_r cycle at +10 rpm
OFFSET_RAD_S = 10.0 * np.pi / 30.0  # +10 rpm
SETTLE_S = 0.3


def machine() -> dict:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        gcc = subprocess.run(["gcc", "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    except (OSError, IndexError):
        gcc = "unknown"
    import fmpy
    import scipy

    return {"nproc": os.cpu_count(), "cpu": cpu, "python": platform.python_version(), "numpy": np.__version__,
            "scipy": scipy.__version__, "fmpy": fmpy.__version__, "gcc": gcc,
            "load": os.getloadavg() if hasattr(os, "getloadavg") else None}


class Plant:
    """One extracted FMU and helpers to start instances at the benchmark's operating point."""

    def __init__(self, path: Path):
        self.md = read_model_description(str(path))
        self.dir = extract(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}

    def start(self, speed: float, state: np.ndarray | None = None, **params) -> FMU2Slave:
        s = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir, modelIdentifier="rotor", instanceName="bench")
        s.instantiate()
        reuse = params.pop("tangent_reuse", None)
        initialize(s, speed, GAMMA, state=state, amplitude=None if state is not None else 0.06,
                   reals={self.vr[k]: v for k, v in params.items()},
                   integers={} if reuse is None else {V.VRI_TANGENT_REUSE: reuse})
        return s

    def settled_state(self, speed: float, n_dof: int) -> np.ndarray:
        s = self.start(speed)
        s.doStep(0.0, SETTLE_S)
        w = np.array(s.getReal([V.VR_X + i for i in range(n_dof)] + [V.VR_V + i for i in range(n_dof)]))
        s.freeInstance()
        return w


C_MASTER = Path(__file__).resolve().parent / "c" / "fmi_master.c"


def build_c_master(tmp: Path) -> Path:
    """Compile benchmarks/c/fmi_master.c (a minimal FMI 2.0 master in C) with the system gcc."""
    import fmpy

    exe = tmp / "fmi_master"
    include = Path(fmpy.__file__).parent / "c-code"
    subprocess.run(["gcc", "-O2", "-std=c99", f"-I{include}", str(C_MASTER), "-o", str(exe), "-ldl"], check=True)
    return exe


def c_master_figures(exe: Path, plant: Plant, speed: float, n_steps: int, reuse: int, runs: int = 5) -> dict:
    """Seconds per 1e-4 s step from a C master: set + doStep + get, doStep only, one long doStep.

    Each figure is the median over ``runs`` processes (each itself the median of 11 repeats): the
    figure varies more between processes (memory placement) than within one.
    """
    so = Path(plant.dir) / "binaries" / "linux64" / "rotor.so"
    uri = (Path(plant.dir) / "resources").as_uri()
    out = {}
    for key, mode in (("c_master_set_step_get", 0), ("c_master_step", 1), ("c_integrator", 2)):
        per = []
        for _ in range(runs):
            r = subprocess.run([str(exe), str(so), uri, plant.md.guid, repr(speed), str(10 * n_steps), repr(H),
                                str(mode), str(reuse)], capture_output=True, text=True, check=True)
            per.append(float(r.stdout) * 1e-9)
        out[key] = statistics.median(per)
    return out


def speed_figures(plant: Plant, speed: float, w0: np.ndarray, n_steps: int, repeats: int, exe: Path) -> dict:
    """Seconds per 1e-4 s communication step: from a C master, preallocated ctypes, fmpy FMU2Slave."""
    out_vrs = list(V.VR_OUTPUTS + V.VR_EPS + V.VR_FB)
    res = c_master_figures(exe, plant, speed, n_steps, V.DEFAULT_TANGENT_REUSE)
    res.update({f"{k}_reuse1": v for k, v in c_master_figures(exe, plant, speed, n_steps, 1).items()})

    s = plant.start(speed, w0)
    st = PlantStepper(s, outputs=out_vrs)
    st.inputs[:] = (0.01, -0.01)
    t = [0.0]

    def stepper_loop():
        tt = t[0]
        for k in range(n_steps):
            st.step(tt + k * H, H)
        t[0] = tt + n_steps * H

    res["ctypes_preallocated"] = median_time(stepper_loop, repeats) / n_steps
    s.freeInstance()

    s = plant.start(speed, w0)
    t = [0.0]

    def fmpy_loop():
        tt = t[0]
        for k in range(n_steps):
            s.setReal(list(V.VR_FC), [0.01, -0.01])
            s.doStep(tt + k * H, H)
            s.getReal(out_vrs)
        t[0] = tt + n_steps * H

    res["fmpy_set_dostep_get"] = median_time(fmpy_loop, repeats) / n_steps
    s.freeInstance()

    s = plant.start(speed, w0)
    dll = s.dll
    fn = dll.fmi2GetVersion
    fn.restype = ctypes.c_char_p

    def empty_calls():  # the floor of one Python -> C call
        for _ in range(n_steps):
            fn()

    res["ctypes_call_floor"] = median_time(empty_calls, repeats) / n_steps
    s.freeInstance()
    return res


def scipy_figures(model, speed: float, w0: np.ndarray) -> dict:
    """Wall seconds per 1e-4 s of simulated time for scipy's Radau on plant.model.rhs."""
    res = {}
    t_end = 0.1
    t0 = time.perf_counter()
    simulate_transient(model, speed, w0, t_end, gamma=GAMMA)  # plant.transient defaults: rtol 1e-6
    res["radau_rtol1e-6"] = (time.perf_counter() - t0) / (t_end / H)
    t_end = 0.01
    t0 = time.perf_counter()
    reference(model, speed, w0, t_end)
    res["radau_rtol1e-10"] = (time.perf_counter() - t0) / (t_end / H)
    return res


def reference(model, speed: float, w0: np.ndarray, t_end: float) -> np.ndarray:
    """scipy Radau, rtol 1e-10 and atol 1e-10 (c_r, c_r Omega), exact Jacobian; states every H."""
    n, c = model.n_dof, model.bearing.clearance
    atol = 1e-10 * np.concatenate([np.full(n, c), np.full(n, c * speed)])

    def f(_t, w):
        try:
            return model.rhs(w, speed, GAMMA)
        except BearingContact:
            return np.full_like(w, np.nan)

    t_eval = np.arange(int(round(t_end / H)) + 1) * H
    sol = solve_ivp(f, (0.0, t_eval[-1]), w0, method="Radau", jac=lambda _t, w: model.jacobian(w, speed, GAMMA),
                    rtol=1e-10, atol=atol, t_eval=t_eval)
    if sol.status != 0:
        raise RuntimeError(sol.message)
    return sol.y.T[:, output_dofs(model)]


def fmu_outputs(plant: Plant, speed: float, w0: np.ndarray, t_end: float, **params) -> np.ndarray:
    s = plant.start(speed, w0, **params)
    st = PlantStepper(s, outputs=V.VR_OUTPUTS)
    rows = [np.array(s.getReal(list(V.VR_OUTPUTS)))]
    for k in range(int(round(t_end / H))):
        rows.append(st.step(k * H, H).copy())
    s.freeInstance()
    return np.array(rows)


def window_amplitude(out: np.ndarray, r_e: np.ndarray, c: float, window: int) -> np.ndarray:
    """RMS of the bearing-1 relative orbit about its equilibrium, per window of one whirl period, / c_r."""
    r = out[:, 0:2] - out[:, 4:6] - r_e
    m = len(r) // window
    d2 = np.sum(r[: m * window] ** 2, axis=1).reshape(m, window)
    return np.sqrt(d2.mean(axis=1)) / c


def _amplitude_setup(model, speed: float) -> tuple[np.ndarray, int]:
    sc = load_scenario().replace(**{"control.gamma": GAMMA})
    eq = solve_equilibrium(build_model(sc), speed)
    r_e = eq.x[model.journal_dofs[0]] - eq.x[model.foundation_dofs[0]]
    omega_cycle = abs(np.imag(instability_speed(model).critical_eigenvalue))
    return r_e, int(round(2 * np.pi / omega_cycle / H))


def reuse_check(plants: dict, model, speed: float, w0: np.ndarray, t_end: float) -> dict:
    """The default tangent_reuse against tangent_reuse = 1 (which equals the Radau-checked integrator)."""
    c = model.bearing.clearance
    r_e, window = _amplitude_setup(model, speed)
    res: dict = {"t_end": t_end}
    for label, plant in plants.items():
        a = fmu_outputs(plant, speed, w0, t_end)
        b = fmu_outputs(plant, speed, w0, t_end, tangent_reuse=1)
        amp_a, amp_b = window_amplitude(a, r_e, c, window), window_amplitude(b, r_e, c, window)
        res[label] = {"amplitude_rel_diff_max": float(np.max(np.abs(amp_a - amp_b) / amp_b)),
                      "displacement_diff_max_per_cr": float(np.abs(a[:, :8] - b[:, :8]).max() / c)}
    return res


def accuracy(plants: dict, model, speed: float, w0: np.ndarray, t_end: float) -> dict:
    c = model.bearing.clearance
    r_e, window = _amplitude_setup(model, speed)
    t0 = time.perf_counter()
    ref = reference(model, speed, w0, t_end)
    wall_ref = time.perf_counter() - t0
    a_ref = window_amplitude(ref, r_e, c, window)
    res = {"t_end": t_end, "window_samples": window, "reference_wall_s": wall_ref,
           "amplitude_start": float(a_ref[0]), "amplitude_end": float(a_ref[-1])}
    for label, (plant, params) in plants.items():
        out = fmu_outputs(plant, speed, w0, t_end, **params)
        a = window_amplitude(out, r_e, c, window)
        res[label] = {
            "amplitude_rel_err_max": float(np.max(np.abs(a - a_ref) / a_ref)),
            "amplitude_rel_err_end": float(abs(a[-1] - a_ref[-1]) / a_ref[-1]),
            "displacement_err_max_per_cr": float(np.abs(out[:, :8] - ref[:, :8]).max() / c),
            "relative_disp_err_max_per_cr": float(
                np.abs((out[:, :4] - out[:, 4:8]) - (ref[:, :4] - ref[:, 4:8])).max() / c),
        }
    return res


def report(info: dict, speed: float, omega_w: float, fig: dict, sci: dict, acc: dict | None, command: str) -> str:
    us = 1e6
    lines = ["# Plant FMU benchmark (issue 5)", "",
             f"Command: `{command}`", "",
             f"Machine: {info['nproc']} cores ({info['cpu']}), load average at start "
             f"{' / '.join(f'{x:.2f}' for x in info['load'] or ())} (1, 5, 15 min); "
             f"Python {info['python']}, numpy {info['numpy']}, scipy {info['scipy']}, fmpy {info['fmpy']}, "
             f"{info['gcc']}.", "",
             f"Operating point: default scenario, Omega = omega_w + 10 rpm = {speed:.6f} rad/s "
             f"(omega_w = {omega_w:.6f} rad/s), gamma = {GAMMA:.3g} N/m^3, settled whirl cycle; "
             "communication step 1e-4 s (10 kHz). Medians over repeated runs.", "",
             "## Time per 1e-4 s communication step", "",
             "| path | Omega a basis speed (fast path) | Omega off the basis speeds (default export) |",
             "|---|---|---|"]
    names = {"c_integrator": "C integrator alone (one doStep over many internal steps, from C)",
             "c_master_step": "C master: doStep(1e-4 s) per step",
             "c_master_set_step_get": "C master: set 2 inputs + doStep(1e-4 s) + get 22 outputs per step",
             "c_integrator_reuse1": "C integrator alone, tangent_reuse = 1 (tangent every step)",
             "c_master_set_step_get_reuse1": "C master: set + doStep + get, tangent_reuse = 1",
             "ctypes_preallocated": "set 2 inputs + doStep + get 22 outputs, preallocated ctypes (PlantStepper)",
             "fmpy_set_dostep_get": "same through fmpy FMU2Slave.setReal/doStep/getReal",
             "ctypes_call_floor": "floor: one empty ctypes call (fmi2GetVersion)"}
    for key, label in names.items():
        a, b = fig["basis"][key], fig["default"][key]
        lines.append(f"| {label} | {a * us:.2f} us ({H / a:.0f}x real time) "
                     f"| {b * us:.2f} us ({H / b:.0f}x real time) |")
    lines += ["", "scipy on the same model (plant.model.rhs, exact Jacobian), wall time per 1e-4 s simulated:", "",
              "| integrator | per 1e-4 s | vs real time | vs the FMU from a C master (set + doStep + get, fast path) |",
              "|---|---|---|---|"]
    for key, label in (("radau_rtol1e-6", "Radau rtol 1e-6 (plant.transient defaults)"),
                       ("radau_rtol1e-10", "Radau rtol 1e-10, atol 1e-10 (c_r, c_r Omega)")):
        v = sci[key]
        lines.append(f"| {label} | {v * 1e3:.2f} ms | {H / v:.3g}x | {v / fig['basis']['c_master_set_step_get']:.0f}x "
                     "slower |")
    if acc and "reuse" in acc:
        r = acc["reuse"]
        lines += ["", f"## tangent_reuse = {V.DEFAULT_TANGENT_REUSE} (default) against tangent_reuse = 1 over "
                  f"{r['t_end']:.0f} s", "",
                  "Both FMUs stepped at 1e-4 s from the same settled state; the per-period amplitude as below.", "",
                  "| Omega | max rel. amplitude difference | max displacement difference / c_r |", "|---|---|---|"]
        for label in ("basis", "default"):
            lines.append(f"| {label} | {r[label]['amplitude_rel_diff_max']:.2e} "
                         f"| {r[label]['displacement_diff_max_per_cr']:.2e} |")
    if acc and "t_end" in acc:
        lines += ["", f"## Limit-cycle accuracy over {acc['t_end']:.0f} s", "",
                  "Reference: scipy Radau on plant.model.rhs, rtol 1e-10, atol 1e-10 (c_r, c_r Omega), "
                  f"{acc['reference_wall_s'] / 60:.1f} min wall. Amplitude: RMS of the bearing-1 relative orbit about "
                  f"its equilibrium per whirl period ({acc['window_samples']} samples), per c_r; it drifts from "
                  f"{acc['amplitude_start']:.5f} to {acc['amplitude_end']:.5f} over the run.", "",
                  "| FMU | max rel. amplitude error | at the end | max displacement error / c_r "
                  "| max journal-minus-foundation error / c_r |", "|---|---|---|---|---|"]
        for label in [k for k in acc if isinstance(acc[k], dict)]:
            r = acc[label]
            lines.append(f"| {label} | {r['amplitude_rel_err_max']:.2e} | {r['amplitude_rel_err_end']:.2e} "
                         f"| {r['displacement_err_max_per_cr']:.2e} | {r['relative_disp_err_max_per_cr']:.2e} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--accuracy", action="store_true", help="also run the 10 s limit-cycle comparison (~15 min)")
    ap.add_argument("--reuse-check", action="store_true",
                    help="also compare the default tangent_reuse with tangent_reuse = 1 over --t-end (~1 min)")
    ap.add_argument("--t-end", type=float, default=10.0, help="accuracy horizon, s (default 10)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--steps", type=int, default=5000, help="communication steps per timed run")
    ap.add_argument("--out", help="write the markdown report here")
    args = ap.parse_args(argv)
    info = machine()
    model = build_model(load_scenario())
    omega_w = instability_speed(model).speed_rad_s
    speed = omega_w + OFFSET_RAD_S
    with tempfile.TemporaryDirectory(prefix="bench_fmu_") as tmp:
        default = Plant(build_fmu(load_scenario(), Path(tmp) / "default.fmu"))
        basis = Plant(build_fmu(load_scenario(), Path(tmp) / "basis.fmu",
                                basis_speeds=(*default_basis_speeds(omega_w), speed)))
        w0 = basis.settled_state(speed, model.n_dof)
        exe = build_c_master(Path(tmp))
        fig = {"basis": speed_figures(basis, speed, w0, args.steps, args.repeats, exe),
               "default": speed_figures(default, speed, w0, args.steps, args.repeats, exe)}
        sci = scipy_figures(model, speed, w0)
        acc = None
        if args.reuse_check:
            acc = {"reuse": reuse_check({"basis": basis, "default": default}, model, speed, w0, args.t_end)}
        if args.accuracy:
            acc = (acc or {}) | accuracy({"fast path (Omega a basis speed)": (basis, {}),
                            "default export (Omega off the basis speeds)": (default, {}),
                            "fast path, max_step 5e-5": (basis, {"max_step": 5e-5})},
                           model, speed, w0, args.t_end)
    command = ".venv/bin/python benchmarks/bench_fmu.py " + " ".join(argv or sys.argv[1:])
    text = report(info, speed, omega_w, fig, sci, acc, command.strip())
    print(text)
    if args.out:
        Path(args.out).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
