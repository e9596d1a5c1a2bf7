"""The co-simulation master's parts around the loop: the frame log, the final drain, provenance.

The lock-step loop itself is :func:`cosim.loop.run_lockstep`; :func:`run_loop` drives it over the
bus to the controller process.
"""

from __future__ import annotations

import os
import time
from collections import deque
from pathlib import Path

import can

from cosim.errors import RunFailed
from cosim.loop import BusExchange, LoopOptions, RunRecord, run_lockstep
from cosim.messages import CHANNELS
from cosim.reference import Reference, reference_message
from cosim.runlog import RunLog
from cosim.tapbus import TapBus


class RunError(RunFailed, RuntimeError):
    """A run could not start (bus, FMU or controller unavailable)."""

class FrameLog:
    """Every frame the tap sees, stamped with the simulated time, written to ``/can`` on :meth:`flush`.

    The master flushes while it waits for the controller, so the frames' log writes stay off the
    critical path of a lock-step cycle; write order (and so ``log_time``) never decreases.
    """

    def __init__(self, log: RunLog) -> None:
        self.log = log
        self.t = 0.0  # the simulated time that stamps frames now
        self._queue: deque[tuple[float, can.Message, bool]] = deque()

    def on_frame(self, msg: can.Message, is_rx: bool) -> None:
        self._queue.append((self.t, msg, is_rx))

    def flush(self) -> None:
        """Write the queued frames in order; a frame leaves the queue once written."""
        queue, write = self._queue, self.log.write
        while queue:
            t, msg, is_rx = queue[0]
            write("/can", t, t, msg.arbitration_id, msg.is_extended_id, msg.is_fd, is_rx, msg.dlc, bytes(msg.data))
            queue.popleft()


def attach_log(log: RunLog, tap: TapBus, reference: Reference, detail: str) -> FrameLog:
    """Write the first chunk (run_started + reference) and route every frame through the log.

    Returns the frame log whose ``t`` stamps the frames; attach it before the controller starts, so its
    first status frame is logged too, and flush it after the last receive.
    """
    frames = FrameLog(log)
    log.started("/events", 0.0, 0.0, "run_started", detail)
    log.write("/reference", 0.0, *reference_message(reference))
    tap.on_frame = frames.on_frame
    return frames


def drain(tap: TapBus, frames: FrameLog | None = None, quiet_s: float = 0.2, max_s: float = 2.0,
          clock=time.monotonic) -> int:
    """Receive (and so log) what is still on the bus until it is quiet for ``quiet_s``, for ``max_s`` at most.

    The bound matters on a shared bus: another node sending more often than ``quiet_s`` would
    otherwise hold the end of the run forever.
    """
    n = 0
    deadline = clock() + max_s
    try:
        while (left := deadline - clock()) > 0 and tap.recv(min(quiet_s, left)) is not None:
            n += 1
    finally:
        if frames is not None:
            frames.flush()
    return n


def run_loop(plant, link, tap: TapBus, controller_alive, log: RunLog, *, speed_rad_s: float,
             duration_s: float, opts: LoopOptions, frames: FrameLog, progress=None) -> RunRecord:
    """Step plant and controller over the bus for ``duration_s``; returns the in-memory record.

    ``controller_alive()`` tells whether the controller process still runs (None: not ours to watch).
    """
    exchange = BusExchange(link, mode=opts.mode, command_timeout_s=opts.command_timeout_s,
                           controller_alive=controller_alive)
    return run_lockstep(plant, exchange, log, speed_rad_s=speed_rad_s, duration_s=duration_s, opts=opts,
                        frames=frames, progress=progress)


def git_revision() -> str:
    import subprocess

    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5,
                             cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def versions() -> dict[str, str]:
    import importlib.metadata as md
    import platform

    out = {"python": platform.python_version()}
    for pkg in ("rotor-cosim", "numpy", "scipy", "fmpy", "python-can", "cantools", "mcap"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def open_log(path: Path, *, metadata: dict[str, dict[str, str]], attachments: dict[str, tuple[str, bytes]],
             types: dict | None = None) -> RunLog:
    """The run's log; ``types``: its channels (default the paper rotor's, cosim.messages.channels(nb, na))."""
    return RunLog(path, CHANNELS if types is None else types, metadata=metadata, attachments=attachments)


__all__ = ["FrameLog", "LoopOptions", "RunError", "RunRecord", "attach_log", "drain", "git_revision", "open_log",
           "run_loop", "versions"]
