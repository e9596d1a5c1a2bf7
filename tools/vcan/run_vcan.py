"""`make test-vcan`: boot a Linux kernel with vcan under emulation and run the SocketCAN checks there.

Usage: python tools/vcan/run_vcan.py [--budget-s 3600] [--keep DIR]

1. Prerequisites: qemu-system-x86_64, a kernel image in /boot, busybox, candump (can-utils) and
   virtme-ng's `vng`. As root, missing ones are installed (apt-get; pip into this Python's
   environment); otherwise the missing pieces and the commands to install them are printed.
2. On the host, the plant FMU of the checks' run is built into the repository's FMU cache
   (`logs/.fmu-cache`), which the VM reads, and the C example controller into SCRATCH/c_controller
   (`make -C examples/c_controller BUILD=...`): a gcc build under emulation takes minutes.
3. `vng --disable-kvm` boots the machine's own kernel and root file system (read-only) with one
   writable scratch directory, loads vcan, creates vcan0 (CAN FD, mtu 72) and runs
   tools/vcan/vm_checks.py there.
4. Each check's result is printed and a pytest-style line closes the output
   (``N passed, M failed in T s``); the exit code is 0 only if every check ran and passed.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
APT_PACKAGES = ["qemu-system-x86", "linux-image-amd64", "busybox-static", "can-utils"]
#: socketcan pytest module, 3 lock-step/candump, 3 HIL, C controller pytest module, 3 HIL with the C controller,
#: real time (see vm_checks.py)
EXPECTED_CHECKS = 12


def _kernel() -> str | None:
    images = sorted(glob.glob("/boot/vmlinuz-*"))
    return images[-1] if images else None


def _vng() -> str | None:
    here = Path(sys.executable).parent / "vng"
    return str(here) if here.exists() else shutil.which("vng")


def missing() -> list[str]:
    """What the VM boot needs and this machine lacks."""
    out = []
    if not shutil.which("qemu-system-x86_64"):
        out.append("qemu-system-x86_64 (apt package qemu-system-x86)")
    if _kernel() is None:
        out.append("a kernel image /boot/vmlinuz-* (apt package linux-image-amd64)")
    if not (shutil.which("busybox") or Path("/bin/busybox").exists()):
        out.append("busybox (apt package busybox-static)")
    if not shutil.which("candump"):
        out.append("candump (apt package can-utils)")
    if _vng() is None:
        out.append("vng (pip package virtme-ng)")
    return out


def install() -> None:
    """Install the prerequisites (root only)."""
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    if any("apt package" in m for m in missing()):
        print("test-vcan: installing " + " ".join(APT_PACKAGES) + " (apt-get, a few minutes)", flush=True)
        subprocess.run(["apt-get", "update", "-q"], check=True, env=env, stdout=subprocess.DEVNULL)
        subprocess.run(["apt-get", "install", "-y", "-q", "--no-install-recommends", *APT_PACKAGES],
                       check=True, env=env, stdout=subprocess.DEVNULL)
    if _vng() is None:
        print("test-vcan: installing virtme-ng (pip)", flush=True)
        subprocess.run([sys.executable, "-m", "pip", "install", "-q", "virtme-ng"], check=True)


def build_fmu_on_host() -> tuple[Path, str]:
    """Build (or find) the FMU of the checks' run in the repository's FMU cache."""
    code = ("from pathlib import Path\n"
            "from cosim.run.setup import RunConfig\n"
            "from cosim.run.plan import fmu_for\n"
            "from plant.model import build_model\n"
            "from plant.scenario import resolve_scenario\n"
            "sc = resolve_scenario(None, [])\n"
            "from plant.operating_point import rad_s_to_rpm\n"
            "model = build_model(sc)\n"
            "rpm = repr(rad_s_to_rpm(RunConfig(speed_offset_rpm=5.0).operating_point(model).speed_rad_s))\n"
            "op = RunConfig(speed_rpm=float(rpm)).operating_point(model)  # as the VM's --speed-rpm run\n"
            "print(rpm)\n"
            "print(fmu_for(sc, op, Path('logs') / '.fmu-cache'))\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=False,
                          env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    if done.returncode != 0:
        raise RuntimeError(f"host FMU build failed: {done.stderr.strip().splitlines()[-1:]}")
    *_, speed_rpm, path = done.stdout.strip().splitlines()
    return Path(path), speed_rpm


def build_c_controller_on_host(scratch: Path) -> Path:
    """The C example controller, built with gcc into SCRATCH/c_controller (the VM runs it from there)."""
    out = scratch / "c_controller"
    done = subprocess.run(["make", "-s", "-C", str(REPO / "examples" / "c_controller"), f"BUILD={out}"],
                          capture_output=True, text=True, check=False)
    if done.returncode != 0 or not (out / "rotor_ctrl").exists():
        raise RuntimeError(f"host build of the C controller failed: {(done.stderr or done.stdout).strip()[-300:]}")
    return out / "rotor_ctrl"


def boot(scratch: Path, budget_s: float) -> int:
    """Boot the VM and run the checks; returns vng's exit code (-1 on timeout)."""
    script = (f"set -e; modprobe vcan; ip link add dev vcan0 type vcan; ip link set vcan0 mtu 72 up; "
              f"mkdir -p {scratch}/tmp; export TMPDIR={scratch}/tmp; cd {REPO}; "
              f"{sys.executable} tools/vcan/vm_checks.py {scratch}")
    cmd = [_vng(), "--disable-kvm", "--cpus", "2", "--memory", "4G", "--rwdir", str(scratch),
           "--run", _kernel(), "--user", "root", "--exec", script]
    env = dict(os.environ, PATH=f"{Path(_vng()).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    with open(scratch / "vm.log", "w") as log:
        proc = subprocess.Popen(cmd, cwd=scratch, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, env=env, start_new_session=True)
        assert proc.stdout is not None
        os.set_blocking(proc.stdout.fileno(), False)
        deadline = time.monotonic() + budget_s
        pending = b""

        def pump() -> None:
            nonlocal pending
            while True:
                try:
                    chunk = os.read(proc.stdout.fileno(), 65536)
                except BlockingIOError:
                    return
                if not chunk:
                    return
                text = chunk.decode(errors="replace")
                log.write(text)
                log.flush()
                pending += chunk
                *lines, pending = pending.split(b"\n")
                for line in lines:
                    if line.startswith(b"[vm]"):
                        print(line.decode(errors="replace"), flush=True)

        try:
            while proc.poll() is None and time.monotonic() < deadline:
                pump()
                time.sleep(0.5)
        except BaseException:  # Ctrl-C: take the VM down with us
            os.killpg(proc.pid, 9)
            proc.wait()
            raise
        if proc.poll() is None:
            os.killpg(proc.pid, 9)
            proc.wait()
            return -1
        pump()
    return proc.returncode


def _terminated(signum: int, _frame) -> None:
    raise SystemExit(128 + signum)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="make test-vcan", description=__doc__.splitlines()[0])
    parser.add_argument("--budget-s", type=float, default=3600.0, help="total time allowed (default 3600 s)")
    parser.add_argument("--keep", metavar="DIR", help="scratch directory to use and keep (default: a temporary one)")
    args = parser.parse_args(argv)
    # SIGTERM (a CI timeout, `kill`) unwinds like Ctrl-C, so the VM's process group is killed with us
    signal.signal(signal.SIGTERM, _terminated)
    t0 = time.monotonic()
    lacking = missing()
    if lacking:
        if os.geteuid() != 0:
            print("test-vcan: cannot boot the vcan VM; missing: " + "; ".join(lacking), file=sys.stderr)
            print("  install as root: apt-get install --no-install-recommends " + " ".join(APT_PACKAGES)
                  + f" && {sys.executable} -m pip install virtme-ng", file=sys.stderr)
            print("0 passed, 1 failed (prerequisites missing)")
            return 1
        try:
            install()
        except (subprocess.CalledProcessError, OSError) as exc:
            print(f"test-vcan: installing the prerequisites failed: {exc}", file=sys.stderr)
            print("0 passed, 1 failed (prerequisites missing)")
            return 1
        if missing():
            print("test-vcan: still missing after install: " + "; ".join(missing()), file=sys.stderr)
            print("0 passed, 1 failed (prerequisites missing)")
            return 1
    scratch = Path(args.keep or tempfile.mkdtemp(prefix="rotor-vcan-")).resolve()
    scratch.mkdir(parents=True, exist_ok=True)
    try:
        # the VM's runs take the host's absolute speed (--speed-rpm): omega_w found on the emulated CPU may
        # differ in its last digits, which would move the FMU cache key and force a build on the read-only root
        fmu, speed_rpm = build_fmu_on_host()
        print(f"test-vcan: FMU on the host: {fmu} (speed {speed_rpm} rpm)", flush=True)
        (scratch / "speed_rpm").write_text(speed_rpm)
        print(f"test-vcan: C controller on the host: {build_c_controller_on_host(scratch)}", flush=True)
    except RuntimeError as exc:
        print(f"test-vcan: {exc}", file=sys.stderr)
        print("0 passed, 1 failed")
        return 1
    print(f"test-vcan: booting {_kernel()} under emulation (scratch {scratch})", flush=True)
    code = boot(scratch, args.budget_s - (time.monotonic() - t0))
    results_path = scratch / "results.json"
    results = json.loads(results_path.read_text()) if results_path.exists() else []
    passed = sum(r["ok"] for r in results)
    failed = len(results) - passed
    notes = []
    if code == -1:
        notes.append(f"VM stopped at the {args.budget_s:.0f} s budget")
    if len(results) < EXPECTED_CHECKS:
        failed += EXPECTED_CHECKS - len(results)
        notes.append(f"{EXPECTED_CHECKS - len(results)} checks did not run (see {scratch}/vm.log)")
    for r in results:
        print(f"{'PASSED' if r['ok'] else 'FAILED'} {r['name']}: {r['detail']}")
    for n in notes:
        print(f"test-vcan: {n}")
    print(f"{passed} passed, {failed} failed in {time.monotonic() - t0:.0f} s")
    if not args.keep and failed == 0:
        shutil.rmtree(scratch, ignore_errors=True)
    return 0 if failed == 0 and passed >= EXPECTED_CHECKS else 1


if __name__ == "__main__":
    sys.exit(main())
