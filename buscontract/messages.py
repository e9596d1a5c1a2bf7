"""Typed payloads of the bus contract frames (SI units).

Every frame carries the ``session`` of its master-controller pair (1..65535, chosen by the
master; 0 in a ControllerStatus means "unbound, free to pair"). Receivers drop frames of
another session as foreign (:mod:`buscontract.endpoint`).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum


class PlantState(IntEnum):
    """PlantStatus.PlantState values."""

    INIT = 0
    RUNNING = 1
    PAUSED = 2
    STOP = 3


class ControllerState(IntEnum):
    """ControllerStatus.CtrlState values."""

    INIT = 0
    RUNNING = 1
    FAILSAFE = 2
    SHUTDOWN = 3


class ControllerMode(IntEnum):
    """ControllerStatus.CtrlMode values."""

    LOCKSTEP = 0
    REALTIME = 1


@dataclass(frozen=True, slots=True)
class Measurement:
    """Plant sample k: horizontal foundation displacement per bearing [m], shaft speed [rad/s]."""

    sample_index: int
    u_yf: tuple[float, float]
    shaft_speed: float = 0.0
    session: int = 0


@dataclass(frozen=True, slots=True)
class Command:
    """Actuator forces [N] answering measurement ``sample_index``."""

    sample_index: int
    force: tuple[float, float]
    saturated: tuple[bool, bool] = (False, False)
    failsafe: bool = False
    session: int = 0


@dataclass(frozen=True, slots=True)
class PlantStatus:
    """Master heartbeat: state, plant sample rate [Hz], latest sample index, pairing fields.

    ``pair_request``: an unbound controller may bind to ``session`` (the master waits for an
    external controller). ``contract_version``: the master's bus contract version.
    """

    state: PlantState
    sample_rate: float
    sample_index: int
    session: int = 0
    contract_version: int = 0
    pair_request: bool = False


@dataclass(frozen=True, slots=True)
class ControllerStatus:
    """Controller heartbeat with its running statistics (counts wrap at 2**32 on the wire)."""

    state: ControllerState
    mode: ControllerMode
    frames_received: int = 0
    frames_sent: int = 0
    rejected_dlc: int = 0
    rejected_id: int = 0
    rejected_crc: int = 0
    rejected_counter: int = 0
    rejected_format: int = 0
    lost_frames: int = 0
    deadline_misses: int = 0
    watchdog_trips: int = 0
    last_sample_index: int = 0
    saturation_duty: tuple[float, float] = (0.0, 0.0)
    frames_ignored: int = 0
    control_samples: int = 0
    session: int = 0
    contract_version: int = 0


Payload = Measurement | Command | PlantStatus | ControllerStatus
