"""The checks `make test-vcan` runs inside the VM, with vcan0 up; results go to SCRATCH/results.json.

Usage: python tools/vcan/vm_checks.py SCRATCH   (from the repository root, as root, in the VM)

Each check is a named pass/fail with a one-line detail:
- the socketcan pytest module (every test must run: a skip is a failure here);
- a lock-step `rotor-cosim run --bus socketcan:vcan0` against the same run on rotorbus: summary
  and logged /plant and /controller signals equal bit for bit;
- candump's capture of that run decoded by cantools against buscontract/rotor.dbc equals the MCAP
  /can channel frame for frame;
- the HIL pattern: `rotor-cosim controller --bus socketcan:vcan0` alone first, then
  `rotor-cosim run --external-controller` pairs with it, gives the lock-step result, and the
  controller ends on the master's STOP;
- the C example controller (built on the host into SCRATCH/c_controller, $ROTOR_CTRL_BINARY):
  tests/test_c_controller_vcan.py (check-controller passes, the commands equal the built-in
  controller's), and the HIL pattern with it, whose run must equal the lock-step run bit for bit;
- a real-time run reports its deadline misses and realized latency consistently with its log (an emulated
  machine cannot hold 5 kHz: the check is that the run says so).

Runs that pair (a free controller, a master asking with PairRequest) never overlap: a free controller
binds to the first master that asks, whichever it is.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from tools.vcan.canlog import compare, mcap_frames, parse_candump  # noqa: E402

#: The run all checks share (short: Python under emulation is several times slower).
RUN_ARGS = ["--duration", "0.1", "--gamma", "-8e13", "--speed-offset-rpm", "5", "--no-plots", "--json",
            # under emulation: a late answer is waited for, not missed; a controller starts in ~30 s or more
            "--command-timeout", "10", "--controller-start-timeout", "900"]
#: Hang stop of one step (a run, a pytest module): on a loaded host the emulated machine is 10-30 times slower
#: than native, and one run's set-up alone took 5 minutes there.
STEP_TIMEOUT_S = 2400.0
#: Summary keys that depend on the wall clock, the bus or the file names, not on the physics.
VOLATILE = {"log_path", "timing", "bus", "controller", "warnings", "plots", "fmu", "bus_load_percent", "files",
            "reference_cpu_s", "log_bytes", "log_bytes_per_simulated_s", "scheduling"}  # wall-clock dependent


class Checks:
    """Collects named results and writes them after every check (a crash keeps what was done)."""

    def __init__(self, scratch: Path) -> None:
        self.path = scratch / "results.json"
        self.results: list[dict] = []
        self._lock = threading.Lock()

    def add(self, name: str, ok: bool, detail: str = "") -> None:
        with self._lock:
            self.results.append({"name": name, "ok": bool(ok), "detail": detail})
            print(f"[vm] {'PASS' if ok else 'FAIL'} {name}: {detail}", flush=True)
            self.path.write_text(json.dumps(self.results, indent=1))


def cli(*args: str) -> list[str]:
    return [str(REPO / ".venv/bin/rotor-cosim"), *args]


def run(args: list[str], log: Path, timeout: float) -> tuple[int, dict | None, str]:
    """Run a command, stdout JSON parsed; returns (exit code, JSON or None, last stderr line)."""
    t0 = time.monotonic()
    with open(log, "w") as err:
        try:
            proc = subprocess.run(args, stdout=subprocess.PIPE, stderr=err, text=True, timeout=timeout,
                                  cwd=REPO, check=False)
        except subprocess.TimeoutExpired:
            return -1, None, f"timed out after {timeout:.0f} s"
    tail = log.read_text().strip().splitlines()
    print(f"[vm] {' '.join(args[1:4])}... exit {proc.returncode} in {time.monotonic() - t0:.0f} s", flush=True)
    try:
        data = json.loads(proc.stdout)
    except json.JSONDecodeError:
        data = None
    return proc.returncode, data, tail[-1] if tail else ""


def physics(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in VOLATILE}


def signals(path: Path) -> tuple[list, list]:
    """(/plant raw payloads, /controller commands) of a log, for bit-for-bit comparison."""
    from cosim.log.reader import read_messages

    plant, ctrl = [], []
    for m in read_messages(path, ["/plant", "/controller"]):
        if m.topic == "/plant":
            plant.append((m.log_time_s, json.dumps(m.data, sort_keys=True, default=repr)))
        else:
            d = m.data
            ctrl.append((m.log_time_s, tuple(d["command_force"]), d["saturated_1"], d["saturated_2"], d["failsafe"]))
    return plant, ctrl


def same_run(a: dict, pa: Path, b: dict, pb: Path) -> tuple[bool, str]:
    """Summary physics and logged signals equal bit for bit."""
    missed = (a["bus"]["missed_commands"], b["bus"]["missed_commands"])
    if any(missed):
        return False, f"missed commands {missed}: lock-step results are only reproducible without timeouts"
    fa, fb = physics(a), physics(b)
    diff = sorted(k for k in set(fa) | set(fb) if fa.get(k) != fb.get(k))
    if diff:
        return False, "summary differs in " + ", ".join(f"{k}: {fa.get(k)!r} vs {fb.get(k)!r}" for k in diff[:3])
    (plant_a, ctrl_a), (plant_b, ctrl_b) = signals(pa), signals(pb)
    if plant_a != plant_b:
        return False, f"/plant differs ({len(plant_a)} vs {len(plant_b)} messages)"
    if ctrl_a != ctrl_b:
        return False, f"/controller differs ({len(ctrl_a)} vs {len(ctrl_b)} messages)"
    return True, (f"{len(plant_a)} /plant and {len(ctrl_a)} /controller messages equal; outcome "
                  f"{a['outcome']}, peak force {a['control_force_peak_n']:.6g} N")


def pytest_module(checks: Checks, scratch: Path, name: str, targets: list[str], env: dict | None = None) -> None:
    """Run pytest on ``targets``; the check passes only if every test ran and passed (a skip fails it)."""
    out = scratch / f"pytest_{name.split()[0]}.txt"
    cmd = [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "--noconftest", "-q", "-rs", *targets]
    with open(out, "w") as fh:
        try:
            proc = subprocess.run(cmd, cwd=REPO, stdout=fh, stderr=subprocess.STDOUT, timeout=STEP_TIMEOUT_S,
                                  check=False, env=None if env is None else {**os.environ, **env})
        except subprocess.TimeoutExpired:
            checks.add(name, False, f"timed out after {STEP_TIMEOUT_S:.0f} s: {out.read_text().strip()[-200:]}")
            return
    text = out.read_text()
    counts = {k: int(n) for n, k in re.findall(r"(\d+) (passed|failed|skipped|error|errors)", text)}
    ok = proc.returncode == 0 and counts.get("passed", 0) > 0 and not counts.get("skipped") \
        and not counts.get("failed")
    last = text.strip().splitlines()[-1] if text.strip() else "no output"
    checks.add(name, ok, last if ok else f"{last} (see {out.name})")


def socketcan_tests(checks: Checks, scratch: Path) -> None:
    pytest_module(checks, scratch, "socketcan pytest module, none skipped",
                  ["tests/test_socketcan.py", "tests/test_buscontract_rotorbus.py::test_socketcan_vcan0_fd_roundtrip"])


def c_controller_binary(scratch: Path) -> Path | None:
    """The C controller the host built (SCRATCH/c_controller/rotor_ctrl), at a path it runs from here."""
    built = scratch / "c_controller" / "rotor_ctrl"
    if not built.exists():
        return None
    for candidate in (built, Path(tempfile.gettempdir()) / "rotor_ctrl", Path("/dev/shm/rotor_ctrl")):
        try:
            if candidate != built:
                shutil.copy2(built, candidate)
            if subprocess.run([str(candidate), "--help"], capture_output=True, timeout=30).returncode == 0:
                return candidate
        except OSError:
            continue
    return None


def c_controller_tests(checks: Checks, scratch: Path, binary: Path | None) -> None:
    name = "C controller pytest module (check-controller, built-in's commands), none skipped"
    if binary is None:
        checks.add(name, False, "no runnable C controller from the host (SCRATCH/c_controller/rotor_ctrl)")
        return
    pytest_module(checks, scratch, name, ["tests/test_c_controller_vcan.py"], {"ROTOR_CTRL_BINARY": str(binary)})


Reference = tuple[dict, Path]  # a completed run's summary and log, for the runs that must equal it


def lockstep_vs_rotorbus(checks: Checks, scratch: Path) -> Reference | None:
    """The vcan0 run (under candump) and the rotorbus run side by side (they share no bus).

    Returns the reference for the later runs: the vcan0 run, or the rotorbus run if only that one completed.
    """
    dump_path = scratch / "candump.log"
    with open(dump_path, "w") as fh:
        dump = subprocess.Popen(["candump", "-L", "vcan0"], stdout=fh, stderr=subprocess.DEVNULL)
    time.sleep(1.0)
    results: dict[str, tuple] = {}

    def go(name: str, bus: str) -> None:
        results[name] = run(cli("run", "--bus", bus, "--log", str(scratch / f"{name}.mcap"), *RUN_ARGS),
                            scratch / f"run_{name}.err", STEP_TIMEOUT_S)

    threads = [threading.Thread(target=go, args=a) for a in (("vcan", "socketcan:vcan0"), ("rotorbus", "rotorbus"))]
    try:
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        time.sleep(0.5)
        dump.send_signal(signal.SIGINT)
        try:
            dump.wait(10)
        except subprocess.TimeoutExpired:
            dump.kill()
            dump.wait()
    code, vcan, last = results.get("vcan", (-1, None, "did not run"))
    if code != 0 or vcan is None:
        checks.add("lock-step run on socketcan:vcan0", False, f"exit {code}: {last}")
        rb_code, rb, _ = results.get("rotorbus", (-1, None, ""))
        ok = rb_code == 0 and rb is not None and rb["end_reason"] == "completed"
        return (rb, scratch / "rotorbus.mcap") if ok else None
    checks.add("lock-step run on socketcan:vcan0", vcan["end_reason"] == "completed",
               f"{vcan['end_reason']}, {vcan['timing']['cycles']} cycles, {vcan['bus']['missed_commands']} missed, "
               f"setup {vcan['timing']['setup_s']:.0f} s")
    code, rb, last = results.get("rotorbus", (-1, None, "did not run"))
    if code != 0 or rb is None:
        checks.add("socketcan run equals the rotorbus run bit for bit", False, f"rotorbus run exit {code}: {last}")
    else:
        ok, detail = same_run(vcan, scratch / "vcan.mcap", rb, scratch / "rotorbus.mcap")
        checks.add("socketcan run equals the rotorbus run bit for bit", ok, detail)
    try:
        dumped = parse_candump(dump_path.read_text())
        problems = compare(dumped, mcap_frames(scratch / "vcan.mcap"), REPO / "buscontract" / "rotor.dbc",
                           session=vcan["bus"]["session"])
        checks.add("candump decoded by cantools equals the MCAP /can channel", not problems,
                   "; ".join(problems[:3]) if problems else
                   f"{len(dumped)} frames on vcan0, those of session 0x{vcan['bus']['session']:04X} frame for frame")
    except Exception as exc:  # noqa: BLE001 - reported as a failed check
        checks.add("candump decoded by cantools equals the MCAP /can channel", False, f"{type(exc).__name__}: {exc}")
    return (vcan, scratch / "vcan.mcap") if vcan["end_reason"] == "completed" else None


#: The standalone controllers' law (the run's) and a master heartbeat timeout that a stalled emulated machine
#: cannot reach (their default, 3 s, is what a real master must keep; here only the pairing is tested).
STANDALONE_ARGS = ["--gamma", "-8e13", "--force-limit", "1", "--sample-rate", "5000", "--heartbeat-timeout", "300"]


def hil_pattern(checks: Checks, scratch: Path, reference: Reference | None, controller: list[str] | None = None,
                label: str = "HIL", tag: str = "hil", reference_name: str = "the lock-step run") -> Reference | None:
    """A free controller started first (default the built-in one), then `run --external-controller`, whose
    run must equal ``reference`` bit for bit; returns this run as a reference when it completed."""
    err_path = scratch / f"controller_{tag}.err"
    if controller is None:
        controller = cli("controller", "--bus", "socketcan:vcan0", *STANDALONE_ARGS, "--json")
    with open(err_path, "w") as err:
        ctrl = subprocess.Popen(controller, cwd=REPO, stdout=subprocess.PIPE, stderr=err, text=True)
    try:
        code, hil, last = run(cli("run", "--bus", "socketcan:vcan0", "--external-controller",
                                  "--log", str(scratch / f"{tag}.mcap"), *RUN_ARGS), scratch / f"run_{tag}.err",
                              STEP_TIMEOUT_S)
        try:
            out, _ = ctrl.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            ctrl.kill()
            out, _ = ctrl.communicate()
            checks.add(f"{label}: the standalone controller ends on the master's STOP", False,
                       "still running 60 s later")
            out = ""
    finally:
        if ctrl.poll() is None:
            ctrl.kill()
            ctrl.wait()
    if code != 0 or hil is None:
        checks.add(f"{label}: master pairs with a controller started first", False, f"exit {code}: {last}")
        return None
    checks.add(f"{label}: master pairs with a controller started first", hil["end_reason"] == "completed",
               f"{hil['end_reason']}, session {hil['bus'].get('session')}")
    if out:
        lines = [ln for ln in out.splitlines() if ln.startswith("{")]
        stats = json.loads(lines[-1]) if lines else {"stop_reason": "no statistics printed", "commands_sent": 0}
        checks.add(f"{label}: the standalone controller ends on the master's STOP",
                   ctrl.returncode == 0 and "STOP" in stats["stop_reason"],
                   f"exit {ctrl.returncode}, {stats['stop_reason']}, {stats['commands_sent']} commands")
    name = f"{label} run equals {reference_name} bit for bit"
    if reference is not None:
        ok, detail = same_run(hil, scratch / f"{tag}.mcap", reference[0], reference[1])
        checks.add(name, ok, f"{detail} (against {reference[1].name})")
    else:
        checks.add(name, False, "no completed run to compare with")
    return (hil, scratch / f"{tag}.mcap") if hil["end_reason"] == "completed" else None


def c_hil_pattern(checks: Checks, scratch: Path, references: list[Reference | None], binary: Path | None) -> None:
    """The HIL pattern with the C example controller: its run must equal the built-in controller's (the HIL run
    with it, else the lock-step run)."""
    label, versus = "HIL with the C controller", "the built-in controller's run"
    if binary is None:
        for what in ("master pairs with a controller started first", "the standalone controller ends on the "
                     "master's STOP"):
            checks.add(f"{label}: {what}", False, "no runnable C controller from the host")
        checks.add(f"{label} run equals {versus} bit for bit", False, "no runnable C controller")
        return
    reference = next((r for r in references if r is not None), None)
    hil_pattern(checks, scratch, reference, [str(binary), "--bus", "socketcan:vcan0", *STANDALONE_ARGS], label,
                "hil_c", versus)


def realtime(checks: Checks, scratch: Path) -> None:
    from cosim.log.reader import read_messages

    args = [a if a != "0.1" else "0.2" for a in RUN_ARGS]
    code, rt, last = run(cli("run", "--bus", "socketcan:vcan0", "--mode", "realtime",
                             "--log", str(scratch / "rt.mcap"), *args), scratch / "run_rt.err", STEP_TIMEOUT_S)
    if code != 0 or rt is None:
        checks.add("real-time run reports its deadline misses and latency", False, f"exit {code}: {last}")
        return
    t, lat = rt["timing"], rt["latency"]
    logged = [m.data["deadline_misses"] for m in read_messages(scratch / "rt.mcap", ["/timing"])]
    events = sum(1 for m in read_messages(scratch / "rt.mcap", ["/events"]) if m.data["kind"] == "deadline_miss")
    consistent = bool(logged) and logged[-1] == t["deadline_misses"] == lat["deadline_misses"] == events
    # an emulated machine cannot hold the rate: what is checked is that the run says so, not that it keeps it
    said = t["deadline_misses"] == 0 or any("deadlines missed" in w for w in rt["warnings"])
    verdict = rt["result_meaningful"] == (t["deadline_misses"] <= 0.01 * t["cycles"])
    checks.add("real-time run reports its deadline misses and latency", consistent and said and verdict,
               f"{t['deadline_misses']} of {t['cycles']} deadlines missed (log: {logged[-1] if logged else 'none'}, "
               f"{events} events), realized latency {lat['counts_by_samples']} samples against a budget of "
               f"{lat['budget_samples']}, master overruns {t['master_overruns']}, result meaningful "
               f"{rt['result_meaningful']}, real-time factor {t['realtime_factor']:.3f}")


def _ring_dir() -> str:
    """A private rotorbus directory in the VM's memory: the ring is a shared mapping, which the 9p scratch
    folder (the VM's TMPDIR) refuses with EINVAL."""
    base = next((d for d in ("/dev/shm", "/tmp") if os.path.isdir(d) and os.access(d, os.W_OK)), None)
    return tempfile.mkdtemp(prefix="rotorbus-vm-", dir=base)


def main(argv: list[str]) -> int:
    scratch = Path(argv[1]).resolve()
    os.environ.update(OPENBLAS_NUM_THREADS="1", PYTHONDONTWRITEBYTECODE="1", MPLCONFIGDIR=str(scratch / "mpl"),
                      ROTORBUS_DIR=_ring_dir())
    speed_file = scratch / "speed_rpm"  # the host's speed: the FMU cache key must be the host's
    if speed_file.exists():
        i = RUN_ARGS.index("--speed-offset-rpm")
        RUN_ARGS[i:i + 2] = ["--speed-rpm", speed_file.read_text().strip()]
    checks = Checks(scratch)
    t0 = time.monotonic()
    print(f"[vm] vcan0 up; checks start (kernel {os.uname().release})", flush=True)
    # phase 1: the socketcan pytest module next to the two lock-step runs (sessions keep vcan0 traffic apart).
    # Python under emulation is CPU-bound, 2 vCPUs: two jobs at a time.
    reference: list[Reference | None] = [None, None]  # the HIL run with the built-in controller, the lock-step run

    def phase1_runs() -> None:
        reference[1] = lockstep_vs_rotorbus(checks, scratch)

    def phase2_hil() -> None:
        reference[0] = hil_pattern(checks, scratch, reference[1])

    tests = threading.Thread(target=socketcan_tests, args=(checks, scratch))
    runs = threading.Thread(target=phase1_runs)
    for t in (tests, runs):
        t.start()
    for t in (tests, runs):
        t.join()
    print(f"[vm] phase 1 done at {time.monotonic() - t0:.0f} s", flush=True)
    binary = c_controller_binary(scratch)
    # phase 2: the HIL pair (the only pairing) next to the C controller's tests (bound controllers, a checker
    # given their session: no PairRequest); phase 3: the HIL pair with the C controller next to the real-time run
    for phase, jobs in ((2, [(phase2_hil, ()),
                             (c_controller_tests, (checks, scratch, binary))]),
                        (3, [(c_hil_pattern, (checks, scratch, reference, binary)),
                             (realtime, (checks, scratch))])):
        threads = [threading.Thread(target=f, args=a) for f, a in jobs]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        print(f"[vm] phase {phase} done at {time.monotonic() - t0:.0f} s", flush=True)
    print(f"[vm] checks done in {time.monotonic() - t0:.0f} s", flush=True)
    return 0 if all(r["ok"] for r in checks.results) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv))
