"""Start the controller under test and keep what it says when it ends: its exit status and its last stderr lines.

Three kinds, one interface (:class:`ControllerUnderTest`): the built-in controller with the checked law
(:func:`builtin`), any program that finds the bus itself (:class:`ProcessController`; it gets the bus in
python-can's environment variables ``CAN_INTERFACE``/``CAN_CHANNEL``), and a program speaking struct
canfd_frame on stdin/stdout bridged onto the bus by the stdio bridge in a process of its own (:func:`bridged`).
Each child gets the Linux parent-death signal, so none outlives the checker; :meth:`restart` gives a fresh
instance for the checks that end it (contract version, heartbeat loss, SIGTERM).
"""

from __future__ import annotations

import collections
import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Protocol

from controller.law import law_argv
from cosim.conformance.lifetime import die_with_parent
from cosim.conformance.spec import ControllerSpec

ROOT = Path(__file__).resolve().parents[2]


class ControllerUnderTest(Protocol):
    """What the checker needs of a controller it started."""

    description: str

    def start(self) -> None: ...
    def alive(self) -> bool: ...
    def exit_status(self) -> int | None: ...
    def stderr_tail(self, n: int = 5) -> list[str]: ...
    def terminate(self) -> None: ...
    def wait(self, timeout: float) -> int | None: ...
    def stop(self, timeout: float = 5.0) -> int | None: ...
    def restart(self) -> None: ...


def describe_exit(ctrl: ControllerUnderTest, n: int = 5) -> list[str]:
    """``exited with status 1`` (or ``killed by SIGKILL``) and the last ``n`` stderr lines, as detail lines."""
    code = ctrl.exit_status()
    if code is None:
        head = "the controller process is still running"
    elif code < 0:
        head = f"the controller process was killed by {signal.Signals(-code).name}"
    else:
        head = f"the controller process exited with status {code}"
    tail = ctrl.stderr_tail(n)
    return [head + ("; its stderr ends:" if tail else "; it wrote nothing on stderr"), *(f"  | {ln}" for ln in tail)]


class _Lines:
    """The lines a pipe delivers, kept (the last ``keep``) by a reader thread."""

    def __init__(self, keep: int = 400) -> None:
        self.lines: collections.deque[str] = collections.deque(maxlen=keep)
        self.thread: threading.Thread | None = None

    def follow(self, pipe) -> None:  # type: ignore[no-untyped-def]
        def read() -> None:
            with contextlib.suppress(ValueError, OSError):
                for raw in iter(pipe.readline, b""):
                    self.lines.append(raw.decode(errors="replace").rstrip("\n"))
        self.thread = threading.Thread(target=read, daemon=True, name="controller-output")
        self.thread.start()

    def join(self) -> None:
        if self.thread is not None:
            self.thread.join(timeout=2.0)


class ProcessController:
    """A controller program that opens the bus itself; ``env`` adds to the environment (e.g. the bus)."""

    def __init__(self, argv: list[str], env: dict[str, str] | None = None, description: str = "") -> None:
        self.argv = list(argv)
        self.env = env or {}
        self.description = description or " ".join(argv)
        self.proc: subprocess.Popen[bytes] | None = None
        self.started_at = 0.0
        self._stderr = _Lines()
        self._stdout = _Lines()

    def start(self) -> None:
        env = dict(os.environ)
        env.update(self.env)
        self._stderr, self._stdout = _Lines(), _Lines()
        try:
            self.proc = subprocess.Popen(self.argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                         stderr=subprocess.PIPE, env=env, preexec_fn=die_with_parent)
        except OSError as exc:
            raise LaunchError(f"cannot start {self.argv[0]!r}: {exc.strerror}") from None
        self.started_at = time.monotonic()
        self._stderr.follow(self.proc.stderr)
        self._stdout.follow(self.proc.stdout)

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def exit_status(self) -> int | None:
        return None if self.proc is None else self.proc.poll()

    def stderr_tail(self, n: int = 5) -> list[str]:
        if not self.alive():
            self._stderr.join()  # an ended process's last lines may still be in the pipe
        lines = [ln for ln in self._stderr.lines if ln.strip()]
        return lines[-n:]

    def terminate(self) -> None:
        if self.alive():
            self.proc.send_signal(signal.SIGTERM)  # type: ignore[union-attr]

    def stop(self, timeout: float = 5.0) -> int | None:
        """End the process (SIGTERM, then SIGKILL after ``timeout`` s) and return its exit status."""
        proc = self.proc
        if proc is None:
            return None
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        self._stderr.join()
        self._stdout.join()
        for pipe in (proc.stdout, proc.stderr):
            if pipe is not None:
                pipe.close()
        return proc.returncode

    def wait(self, timeout: float) -> int | None:
        """The exit status once the process ends within ``timeout`` s, else None (it keeps running)."""
        if self.proc is None:
            return None
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None

    def restart(self) -> None:
        self.stop()
        self.start()


class LaunchError(RuntimeError):
    """The controller program could not be started (one line)."""


def builtin_argv(spec: ControllerSpec, interface: str | None, channel: str | None) -> list[str]:
    """``python -m controller`` with the checked law and timing, on the checker's bus, tied to this process."""
    args = [sys.executable, "-m", "controller", *law_argv(spec.law), "--mode", spec.mode,
            "--watchdog-timeout", repr(spec.watchdog), "--status-period", repr(spec.status_period),
            "--heartbeat-timeout", repr(spec.heartbeat_timeout), "--parent-pid", str(os.getpid()), "--json"]
    if interface:
        args += ["--bus-interface", interface]
    if channel:
        args += ["--bus-channel", channel]
    if spec.session is not None:
        args += ["--session", str(spec.session)]
    return args


def builtin(spec: ControllerSpec, interface: str | None, channel: str | None) -> ProcessController:
    """The built-in controller configured as ``spec`` says."""
    return ProcessController(builtin_argv(spec, interface, channel), _pythonpath(), "the built-in controller "
                             "(python -m controller)")


def bridged(argv: list[str], interface: str | None, channel: str | None) -> ProcessController:
    """A program speaking struct canfd_frame on stdin/stdout, behind ``python -m cosim.conformance.stdio_bridge``
    in a process of its own (so its timing is not the checker's); the bridge exits with the program's status and
    passes its stderr on when it ends."""
    bus = ["--bus", f"{interface}:{channel}" if channel else interface] if interface else []
    return ProcessController([sys.executable, "-m", "cosim.conformance.stdio_bridge", *bus, "--", *argv],
                             _pythonpath(), " ".join(argv))


def _pythonpath() -> dict[str, str]:
    return {"PYTHONPATH": str(ROOT) + (os.pathsep + os.environ["PYTHONPATH"] if os.environ.get("PYTHONPATH") else "")}


def bus_environment(interface: str | None, channel: str | None) -> dict[str, str]:
    """python-can's environment configuration naming the checker's bus (for a program that reads it)."""
    env = {}
    if interface:
        env["CAN_INTERFACE"] = interface
    if channel:
        env["CAN_CHANNEL"] = channel
    return env
