"""Drive a lock-step controller on a bus through one scripted sequence and record every answer.

Used to compare the C example controller with the built-in one: the same sequence (random displacements
across saturation, a bad-CRC frame, a repeated counter, a pause beyond the watchdog timeout) must give the
same commands bit for bit and the same statistics.
"""

from __future__ import annotations

import math
import time

import can
import numpy as np

from buscontract.endpoint import PlantLink
from buscontract.messages import Command, ControllerStatus, Measurement, PlantState

GAMMA, FMAX, DELAY, WATCHDOG, RATE = -8e13, 1.0, 3, 1.5, 5000.0  # a watchdog beyond scheduling stalls
SESSION = 0x5A17  # both controllers are bound to it (--session), as by a master that starts them
HEARTBEAT_EVERY = 20  # samples between PlantStatus RUNNING frames: a count, not a clock, so the stats match


def controller_args(watchdog: float = WATCHDOG, heartbeat: float | None = None) -> list[str]:
    """The command line of both controllers (the C one and ``rotor-cosim controller``); ``heartbeat``: their
    --heartbeat-timeout (default theirs, 3 s)."""
    args = ["--gamma", str(GAMMA), "--force-limit", str(FMAX), "--delay-samples", str(DELAY),
            "--watchdog-timeout", str(watchdog), "--sample-rate", str(RATE), "--session", str(SESSION)]
    return args + (["--heartbeat-timeout", str(heartbeat)] if heartbeat is not None else [])


# statistics that do not depend on wall-clock time (status frames are periodic)
TIMELESS_STATS = ("commands_sent", "control_samples", "deadline_misses", "failsafe_commands", "frames_accepted",
                  "frames_ignored", "frames_received", "last_sample_index", "lost_frames", "rejected",
                  "rejected_total", "saturated_commands", "saturation_duty", "stop_reason", "watchdog_recoveries",
                  "watchdog_trips")


def drive(bus: can.BusABC, n: int = 240, seed: int = 7, startup_s: float = 20.0,
          reply_s: float = 5.0, watchdog: float = WATCHDOG) -> list[Command]:
    """Run the sequence; returns the commands received in order (the failsafe one included), then STOP."""
    rng = np.random.default_rng(seed)
    u_sat = (FMAX / -GAMMA) ** (1 / 3)
    u = rng.uniform(-3 * u_sat, 3 * u_sat, (n, 2))
    link = PlantLink(bus, session=SESSION, heartbeat_period=math.inf)  # heartbeats by count only (above)
    # A bound controller announces itself at start; waiting for that (instead of heartbeating INIT
    # meanwhile) keeps the frames it receives independent of how fast it starts.
    deadline = time.monotonic() + startup_s
    while not isinstance(link.endpoint.receive(max(deadline - time.monotonic(), 0.0)), ControllerStatus):
        if time.monotonic() >= deadline:
            raise TimeoutError(f"no ControllerStatus of session 0x{SESSION:04X} within {startup_s:g} s")
    out: list[Command] = []
    for k in range(n):
        m = Measurement(k, (float(u[k, 0]), float(u[k, 1])), 300.0)
        if k == n // 3:  # a corrupted copy first: must be dropped
            msg = link.endpoint.encode(m)
            msg.data[0] ^= 0xFF
            bus.send(msg)
        if k % HEARTBEAT_EVERY == 0:  # the master's heartbeat (the controller ends without it)
            link.send_status(PlantState.RUNNING, RATE, k)
        if k == n // 2:  # measurements stop beyond the watchdog timeout: one failsafe command
            time.sleep(watchdog * 1.6)
            link.send_status(PlantState.RUNNING, RATE, k)
        msg = link.endpoint.encode(m)
        bus.send(msg)
        out.append(link.wait_command(k, timeout=reply_s))
        if link.last_unsolicited is not None:
            out.insert(-1, link.last_unsolicited)
            link.last_unsolicited = None
        if k == 2 * n // 3:  # the same frame again (repeated counter): must be dropped
            bus.send(msg)
    link.send_status(PlantState.STOP, RATE, n)
    return out
