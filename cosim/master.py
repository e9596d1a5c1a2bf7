"""The co-simulation master: fmpy steps the plant FMU, the controller answers over CAN, MCAP logs it all.

One controller sample is one communication step:
1. The plant's horizontal foundation displacements go out as a Measurement frame.
2. The controller's Command frame comes back. In lock-step the master waits for exactly this
   answer; in real-time mode it takes the latest one it has (zero-order hold).
3. The forces go into the FMU's inputs, and the FMU advances by 1/sample_rate.
4. Everything is logged with log_time = simulated time.

Faults (controller death or hang, contact, Ctrl-C) end the run with an event in the log, and the
log is always finalized.
"""

from __future__ import annotations

import contextlib
import os
import signal
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

from cosim.cdr import encode_f64_block
from cosim.messages import CAN_FRAME, CHANNELS, CONTROLLER, EVENT, PLANT, PLANT_BLOCK, TIMING
from cosim.plant_fmu import PlantError, PlantFMU
from cosim.reference import Reference, reference_message
from cosim.runlog import RunLog
from cosim.tapbus import FaultPlan, TapBus


class RunError(RuntimeError):
    """A run could not start (bus, FMU or controller unavailable)."""


@dataclass(frozen=True)
class LoopOptions:
    """How the master talks to the controller."""

    sample_rate_hz: float = 1000.0
    mode: str = "lockstep"  # or "realtime"
    command_timeout_s: float = 0.25  # lock-step: a command later than this is a missed sample
    max_missed: int = 20  # consecutive missed commands before the controller counts as dead or hung
    on_controller_failure: str = "stop"  # or "open-loop": go on with zero actuator force
    faults: FaultPlan = field(default_factory=FaultPlan)


@dataclass
class RunRecord:
    """What the loop measured, kept in memory for the summary (the log holds the same and more)."""

    t: np.ndarray
    relative1: np.ndarray  # (2, n) bearing 1 journal-minus-foundation, m
    u_yf: np.ndarray  # (2, n) foundation horizontal displacement, m
    force: np.ndarray  # (2, n) applied actuator force, N
    saturated: np.ndarray  # (2, n) bool
    failsafe: np.ndarray  # (n,) bool
    eccentricity: np.ndarray  # (2, n)
    cycle_wall_s: np.ndarray
    fmu_wall_s: np.ndarray
    bus_wall_s: np.ndarray
    log_wall_s: np.ndarray  # logging this sample, done while the controller computes the next one
    n: int = 0
    end_reason: str = "completed"
    end_detail: str = ""
    missed_commands: int = 0
    deadline_misses: int = 0
    wall_s: float = 0.0

    @classmethod
    def allocate(cls, n: int) -> RunRecord:
        z2 = np.zeros((2, n))
        return cls(np.zeros(n), z2.copy(), z2.copy(), z2.copy(), np.zeros((2, n), bool), np.zeros(n, bool),
                   z2.copy(), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n))

    def trimmed(self) -> RunRecord:
        n = self.n
        return RunRecord(self.t[:n], self.relative1[:, :n], self.u_yf[:, :n], self.force[:, :n],
                         self.saturated[:, :n], self.failsafe[:n], self.eccentricity[:, :n], self.cycle_wall_s[:n],
                         self.fmu_wall_s[:n], self.bus_wall_s[:n], self.log_wall_s[:n], n, self.end_reason,
                         self.end_detail, self.missed_commands, self.deadline_misses, self.wall_s)


class _Interrupted(Exception):
    pass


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


def drain(tap: TapBus, frames: FrameLog | None = None, quiet_s: float = 0.2) -> int:
    """Receive (and so log) what is still on the bus until it is quiet for ``quiet_s``."""
    n = 0
    try:
        while tap.recv(quiet_s) is not None:
            n += 1
    finally:
        if frames is not None:
            frames.flush()
    return n


def run_loop(plant: PlantFMU, link, tap: TapBus, controller_alive, log: RunLog, *, speed_rad_s: float,
             duration_s: float, opts: LoopOptions, frames: FrameLog) -> RunRecord:
    """Step plant and controller for ``duration_s``; returns the in-memory record. The log is written as it goes.

    ``controller_alive()`` tells whether the controller process still runs (None: not ours to watch).
    """
    from buscontract.messages import Measurement

    dt = 1.0 / opts.sample_rate_hz
    n_steps = int(round(duration_s * opts.sample_rate_hz))
    rec = RunRecord.allocate(n_steps)

    # Ctrl-C and SIGTERM end the loop between samples, so the log is finished cleanly
    stop = {"sig": None}
    previous = {}

    def handler(signum, _frame):
        stop["sig"] = signum

    for s in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(ValueError):  # not the main thread: the caller handles signals
            previous[s] = signal.signal(s, handler)

    sample = plant.read()
    pbuf = np.zeros(PLANT_BLOCK)
    force = (0.0, 0.0)
    saturated = (False, False)
    failsafe = False
    consecutive_missed = 0
    open_loop = False
    t_start = time.perf_counter()
    next_deadline = t_start
    pending: list = []  # the last sample, logged during the next exchange (or at the end)

    def flush() -> None:
        """Log the pending sample: /plant, /controller and /timing, and the in-memory record."""
        l0 = time.perf_counter()
        frames.flush()
        if not pending:
            return
        t1, raw, f, sat, fs, st, c0, b0, f0, f1, late, misses = pending
        pending.clear()
        pbuf[0], pbuf[1] = t1, speed_rad_s
        pbuf[2:26] = raw
        pbuf[26:28] = f
        log.write_raw("/plant", t1, encode_f64_block(pbuf))
        rejected = 0 if st is None else (st.rejected_dlc + st.rejected_id + st.rejected_crc + st.rejected_counter
                                         + st.rejected_format)
        log.write("/controller", t1, t1, f, bool(sat[0]), bool(sat[1]), bool(fs),
                  rejected % (1 << 32), 0 if st is None else st.lost_frames % (1 << 32))
        i = rec.n
        rec.t[i] = t1
        rec.relative1[:, i] = raw[0:2] - raw[4:6]
        rec.u_yf[:, i] = raw[4], raw[6]
        rec.force[:, i] = f
        rec.saturated[:, i] = sat
        rec.failsafe[i] = fs
        rec.eccentricity[:, i] = raw[16:18]
        rec.fmu_wall_s[i] = f1 - f0
        rec.bus_wall_s[i] = f0 - b0
        rec.cycle_wall_s[i] = f1 - c0
        rec.n += 1
        wall = f1 - t_start
        rec.log_wall_s[i] = time.perf_counter() - l0  # frames, /plant, /controller; not the /timing write itself
        log.write("/timing", t1, t1, f1 - f0, f0 - b0, f1 - c0, t1 / wall if wall > 0 else 0.0,
                  late, misses)

    newest_event = [0.0]

    def last_time() -> float:
        """The simulated time of the newest logged message (after flushing the pending sample)."""
        flush()
        return max(frames.t, float(rec.t[rec.n - 1]) if rec.n else 0.0, newest_event[0])

    def event(t: float, kind: str, detail: str) -> None:
        """An /events message at ``t``, after everything queued before it (log_time never decreases)."""
        frames.flush()
        log.write("/events", t, t, kind, detail)
        newest_event[0] = max(newest_event[0], t)

    try:
        for k in range(n_steps):
            if stop["sig"] is not None:
                raise _Interrupted(signal.Signals(stop["sig"]).name)
            t = k * dt
            frames.t = t
            c0 = time.perf_counter()
            if opts.mode == "realtime":
                lateness = c0 - next_deadline
                if lateness > 0.5 * dt:
                    rec.deadline_misses += 1
                elif lateness < 0:
                    time.sleep(-lateness)
                    c0 = time.perf_counter()
                next_deadline += dt
            u = (float(sample.foundation[0]), float(sample.foundation[2]))
            b0 = time.perf_counter()
            if not open_loop:
                meas = Measurement(k % (1 << 32), u, speed_rad_s)
                try:
                    link.send_measurement(meas)
                    flush()  # log the previous sample while the controller computes this one
                    if opts.mode == "lockstep":
                        cmd = link.wait_command(meas.sample_index, timeout=opts.command_timeout_s)
                    else:
                        cmd = _latest_command(link)
                    if cmd is not None:
                        force, saturated, failsafe = cmd.force, cmd.saturated, cmd.failsafe
                        consecutive_missed = 0
                except TimeoutError:
                    rec.missed_commands += 1
                    consecutive_missed += 1
                    event(t, "missed_command", f"sample {k}: no command within {opts.command_timeout_s} s; "
                          "holding the last force")
                dead = controller_alive is not None and not controller_alive()
                if consecutive_missed >= opts.max_missed or dead:
                    why = "controller process exited" if dead else f"controller silent for {consecutive_missed} samples"
                    event(t, "controller_failure", why)
                    if opts.on_controller_failure == "open-loop":
                        open_loop = True
                        force, saturated, failsafe = (0.0, 0.0), (False, False), True
                        event(t, "open_loop", "continuing with zero actuator force")
                    else:
                        rec.end_reason, rec.end_detail = "controller_failure", why
                        break
            else:
                flush()
            f0 = time.perf_counter()
            try:
                sample = plant.step(t, dt, force)
            except PlantError as exc:
                kind = "contact" if plant.contact() or "wall" in str(exc) or "contact" in str(exc) else "plant_error"
                event(t + dt, kind, str(exc))
                rec.end_reason, rec.end_detail = kind, str(exc)
                break
            f1 = time.perf_counter()
            late = max(0.0, c0 - (next_deadline - dt)) if opts.mode == "realtime" else 0.0
            pending[:] = (t + dt, sample.raw, force, saturated, failsafe, link.last_status, c0, b0, f0, f1, late,
                          rec.deadline_misses)
    except _Interrupted as exc:
        rec.end_reason, rec.end_detail = "interrupted", str(exc)
        event(last_time(), "interrupted", str(exc))
    finally:
        flush()
        for s, h in previous.items():
            signal.signal(s, h)
    rec.wall_s = time.perf_counter() - t_start
    if opts.mode == "lockstep":
        rec.deadline_misses = int(np.sum(rec.cycle_wall_s[: rec.n] > dt))  # cycles slower than real time
    frames.t = last_time()  # frames drained after the loop carry the time of the last sample
    event(frames.t, "run_finished", f"{rec.end_reason}: {rec.end_detail}")
    return rec


def _latest_command(link):
    """Real-time mode: drain what has arrived and keep the newest command (None if nothing new)."""
    from buscontract.messages import Command, ControllerStatus

    latest = None
    while True:
        payload = link.endpoint.receive(0.0)
        if payload is None:
            return latest
        if isinstance(payload, Command):
            latest = payload
        elif isinstance(payload, ControllerStatus):
            link.last_status = payload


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


def open_log(path: Path, *, metadata: dict[str, dict[str, str]], attachments: dict[str, tuple[str, bytes]]) -> RunLog:
    return RunLog(path, CHANNELS, metadata=metadata, attachments=attachments)


__all__ = ["CAN_FRAME", "CONTROLLER", "EVENT", "PLANT", "TIMING", "LoopOptions", "RunError", "RunRecord",
           "git_revision", "open_log", "run_loop", "versions"]
