"""Controller statistics: counters, saturation duty, JSON and status-frame views."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from buscontract.endpoint import RxCounters
from buscontract.messages import ControllerMode, ControllerState, ControllerStatus


@dataclass
class ControllerStats:
    """Everything the controller counts while running."""

    rx: RxCounters = field(default_factory=RxCounters)
    commands_sent: int = 0
    status_sent: int = 0
    failsafe_commands: int = 0
    control_samples: int = 0
    saturated: list[int] = field(default_factory=lambda: [0, 0])
    deadline_misses: int = 0
    watchdog_trips: int = 0
    watchdog_recoveries: int = 0
    last_sample_index: int = 0
    frame_path: str = "python"  # "compiled": the C receive/answer path (buscontract.fastpath)
    gc_paused: bool = False  # the cyclic garbage collector was kept out of the loop
    scheduling: dict[str, Any] = field(default_factory=dict)  # buscontract.realtime.RealtimeGrant.to_dict()

    @property
    def frames_sent(self) -> int:
        """Command plus status frames sent."""
        return self.commands_sent + self.status_sent

    @property
    def saturation_duty(self) -> tuple[float, float]:
        """Fraction of command frames with each actuator saturated."""
        n = self.commands_sent
        if n == 0:
            return (0.0, 0.0)
        return (self.saturated[0] / n, self.saturated[1] / n)

    def record_command(self, saturated: tuple[bool, bool], failsafe: bool) -> None:
        """Count one command frame sent."""
        self.commands_sent += 1
        if saturated[0]:
            self.saturated[0] += 1
        if saturated[1]:
            self.saturated[1] += 1
        if failsafe:
            self.failsafe_commands += 1

    def to_status(self, state: ControllerState, mode: ControllerMode,
                  contract_version: int = 0) -> ControllerStatus:
        """The ControllerStatus frame payload for these statistics."""
        rej = self.rx.rejected
        duty = self.saturation_duty
        return ControllerStatus(
            state=state,
            mode=mode,
            frames_received=self.rx.received,
            frames_sent=self.frames_sent,
            rejected_dlc=rej["dlc"],
            rejected_id=rej["unknown_id"],
            rejected_crc=rej["crc"],
            rejected_counter=rej["counter"],
            rejected_format=rej["format"],
            lost_frames=self.rx.lost,
            deadline_misses=self.deadline_misses,
            watchdog_trips=self.watchdog_trips,
            last_sample_index=self.last_sample_index,
            saturation_duty=(min(duty[0], 1.0), min(duty[1], 1.0)),
            frames_ignored=self.rx.ignored + self.rx.foreign,
            control_samples=self.control_samples,
            contract_version=contract_version,
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready view."""
        return {
            "frames_received": self.rx.received,
            "frames_accepted": self.rx.accepted,
            "frames_ignored": self.rx.ignored,
            "frames_foreign": self.rx.foreign,
            "foreign_sessions": {f"0x{s:04X}": n for s, n in sorted(self.rx.foreign_sessions.items())},
            "frames_sent": self.frames_sent,
            "commands_sent": self.commands_sent,
            "status_sent": self.status_sent,
            "rejected": dict(self.rx.rejected),
            "rejected_total": self.rx.rejected_total,
            "lost_frames": self.rx.lost,
            "deadline_misses": self.deadline_misses,
            "watchdog_trips": self.watchdog_trips,
            "watchdog_recoveries": self.watchdog_recoveries,
            "failsafe_commands": self.failsafe_commands,
            "control_samples": self.control_samples,
            "saturated_commands": list(self.saturated),
            "saturation_duty": list(self.saturation_duty),
            "last_sample_index": self.last_sample_index,
            "frame_path": self.frame_path,
            "gc_paused": self.gc_paused,
            "scheduling": dict(self.scheduling),
        }
