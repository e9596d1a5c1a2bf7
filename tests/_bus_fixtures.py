"""Shared helpers for the bus and controller tests (import explicitly; not a conftest)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture
def bus_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """A private rotorbus directory for this test.

    After the test, checks (within 5 s) that no ring file of this directory is left behind.
    """
    d = tmp_path / "rotorbus"
    monkeypatch.setenv("ROTORBUS_DIR", str(d))
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    yield d
    deadline = time.monotonic() + 5.0
    while d.exists() and list(d.glob("*.ring")) and time.monotonic() < deadline:
        time.sleep(0.02)
    left = list(d.glob("*.ring")) if d.exists() else []
    assert not left, f"ring files left behind: {left}"


def process_gone(pid: int) -> bool:
    """True when ``pid`` no longer runs (absent, or a zombie awaiting its reaper)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return True
    return state in ("Z", "X")


def wait_gone(pid: int, timeout: float = 5.0) -> bool:
    """Poll until ``pid`` is gone; False on timeout."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process_gone(pid):
            return True
        time.sleep(0.02)
    return process_gone(pid)


def python(code: str, *args: str, **kwargs: object) -> subprocess.Popen[str]:
    """Start ``python -c code args`` in the repo (repo and tests/ importable)."""
    env = dict(os.environ)
    extra = os.pathsep.join((str(REPO), str(REPO / "tests")))
    env["PYTHONPATH"] = extra + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH")
                                 else "")
    return subprocess.Popen([sys.executable, "-c", code, *args], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            **kwargs)  # type: ignore[call-overload]


def finish(proc: subprocess.Popen[str], timeout: float = 20.0) -> tuple[str, str]:
    """Wait for a child we started; kill it (and fail) if it hangs."""
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"child {proc.pid} hung; stderr:\n{err}")
    return out, err


@pytest.fixture(params=["python", "compiled"])
def frame_path(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Run the test on the pure-Python frame path and on the compiled one (``$ROTORBUS_FRAME_PATH``, which
    child processes inherit); the compiled run is skipped where the extension is not built."""
    from buscontract import fastpath

    if request.param == "compiled" and (why := fastpath.unavailable()) is not None:
        pytest.skip(why)
    monkeypatch.setenv("ROTORBUS_FRAME_PATH", request.param)
    return request.param
