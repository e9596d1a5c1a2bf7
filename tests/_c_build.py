"""Build the C sources of the bus contract and the example controller with gcc, for the tests."""

from __future__ import annotations

import functools
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CONTRACT_C = ROOT / "buscontract" / "c"
CONTROLLER_DIR = ROOT / "examples" / "c_controller"
CODEC_SOURCES = ("e2e_p5.c", "rotor_dbc.c", "rotor_frames.c")
# the flags of examples/c_controller/Makefile: strict C99, no fused multiply-add (same doubles as Python)
CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-ffp-contract=off")


def have_gcc() -> bool:
    """True when gcc and make are on PATH."""
    return shutil.which("gcc") is not None and shutil.which("make") is not None


def build_codec_library(out_dir: Path) -> Path:
    """The codec, E2E and tests/c_codec_harness.c as one shared library."""
    lib = out_dir / "librotor_codec_harness.so"
    sources = [str(CONTRACT_C / s) for s in CODEC_SOURCES] + [str(ROOT / "tests" / "c_codec_harness.c")]
    flags = [f for f in CFLAGS if f != "-O2"] + ["-O1"]  # quicker to build; same IEEE arithmetic
    subprocess.run(["gcc", *flags, "-shared", "-fPIC", "-I", str(CONTRACT_C), *sources, "-lm", "-o", str(lib)],
                   check=True, capture_output=True, text=True)
    return lib


def build_controller(out_dir: Path) -> Path:
    """``make -C examples/c_controller BUILD=out_dir``; returns the controller binary."""
    subprocess.run(["make", "-s", "-C", str(CONTROLLER_DIR), f"BUILD={out_dir}"], check=True,
                   capture_output=True, text=True)
    return out_dir / "rotor_ctrl"


CONTROLLER_SOURCES = ("main.c", "ctrl_core.c", "can_io.c")


@functools.cache
def controller_with_defect(defect: str) -> Path:
    """The example controller with one deliberate E2E defect of tests/c_defects.c (``DEFECT_<defect>``), built once
    per test session: buscontract/c's e2e_p5_protect is compiled renamed, the defective one takes its place."""
    out = Path(tempfile.mkdtemp(prefix=f"rotor-ctrl-{defect.lower()}-"))
    flags = [*CFLAGS, "-I", str(CONTRACT_C)]
    renamed = out / "e2e_p5_real.o"
    subprocess.run(["gcc", *flags, "-De2e_p5_protect=e2e_p5_protect_real", "-c", str(CONTRACT_C / "e2e_p5.c"),
                    "-o", str(renamed)], check=True, capture_output=True, text=True)
    sources = [str(CONTROLLER_DIR / s) for s in CONTROLLER_SOURCES] + [str(CONTRACT_C / s) for s in
                                                                       ("rotor_frames.c", "rotor_dbc.c")]
    binary = out / "rotor_ctrl"
    subprocess.run(["gcc", *flags, f"-DDEFECT_{defect}", *sources, str(ROOT / "tests" / "c_defects.c"), str(renamed),
                    "-lm", "-o", str(binary)], check=True, capture_output=True, text=True)
    return binary


@functools.cache
def controller_binary() -> Path:
    """The controller built once per test session (in a private temporary directory).

    ``$ROTOR_CTRL_BINARY`` names a prebuilt one instead (e.g. built on the host before a test VM boots,
    where gcc under emulation takes minutes).
    """
    prebuilt = os.environ.get("ROTOR_CTRL_BINARY")
    if prebuilt:
        return Path(prebuilt)
    return build_controller(Path(tempfile.mkdtemp(prefix="rotor-ctrl-build-")))
