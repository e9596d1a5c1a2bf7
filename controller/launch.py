"""Start the controller as a separate process (for the co-simulation master and tests).

Its arguments come from :class:`controller.options.ControllerOptions` (the one option table).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from types import TracebackType
from typing import Any

from controller.options import ControllerOptions

CHILD_HEARTBEAT_TIMEOUT = 60.0  # [s] master heartbeat timeout of a child tied to its master (see child_options)


class ControllerProcess:
    """A controller child process; ``stop()`` ends it cleanly and returns its statistics.

    The child inherits the environment (python-can config, ``ROTORBUS_DIR``) and CPU
    affinity of the caller. Open your own bus *before* starting it, then wait for its
    first ControllerStatus frame (``PlantLink.wait_for_controller``). Unless the options
    name another ``parent_pid``, the child is tied to this process: it ends when this
    process ends, by any signal (the kernel's parent-death signal fires when the *thread*
    that started it ends, so start it from a thread that outlives it, e.g. the main one).
    """

    def __init__(self, options: ControllerOptions, env: dict[str, str] | None = None) -> None:
        self.options = options
        self.env = env
        self.proc: subprocess.Popen[bytes] | None = None
        self.stderr = ""
        self.stats: dict[str, Any] | None = None

    def child_options(self) -> ControllerOptions:
        """The options the child gets: tied to this process unless another ``parent_pid`` is named.

        A tied child ends with this process (parent-death signal), so the master heartbeat is only its second
        line: unless set, its heartbeat timeout is CHILD_HEARTBEAT_TIMEOUT, not the 3 s of a controller
        started on its own, which a master on a loaded machine can exceed while it steps the plant (seen:
        6.4 s between two frames of the first cycle under emulation).
        """
        options = self.options
        if options.parent_pid is None:
            options = replace(options, parent_pid=os.getpid())
            if options.heartbeat_timeout is None:
                options = replace(options, heartbeat_timeout=CHILD_HEARTBEAT_TIMEOUT)
        return options

    def start(self) -> ControllerProcess:
        """Spawn ``python -m controller``."""
        env = dict(os.environ if self.env is None else self.env)
        root = str(Path(__file__).resolve().parent.parent)
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH")
                                    else "")
        options = self.child_options()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "controller", *options.argv()],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
        return self

    @property
    def pid(self) -> int | None:
        """The child's process id once started."""
        return None if self.proc is None else self.proc.pid

    def alive(self) -> bool:
        """True while the child runs."""
        return self.proc is not None and self.proc.poll() is None

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 10.0) -> dict[str, Any]:
        """Send ``sig``, wait for exit, parse and return the JSON statistics."""
        proc = self.proc
        if proc is None:
            raise RuntimeError("controller process was not started")
        if proc.poll() is None:
            proc.send_signal(sig)
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
            raise RuntimeError(f"controller did not stop within {timeout} s; killed") from None
        self.stderr = err.decode(errors="replace")
        if proc.returncode != 0:
            raise RuntimeError(f"controller exited with {proc.returncode}: {self.stderr.strip()}")
        lines = [ln for ln in out.decode().splitlines() if ln.startswith("{")]
        if not lines:
            raise RuntimeError(f"controller printed no statistics: {self.stderr.strip()}")
        self.stats = json.loads(lines[-1])
        return self.stats

    @property
    def returncode(self) -> int | None:
        """Exit code once finished."""
        return None if self.proc is None else self.proc.poll()

    def __enter__(self) -> ControllerProcess:
        return self.start()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        proc = self.proc
        if proc is not None and proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.communicate(timeout=10.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.communicate()
