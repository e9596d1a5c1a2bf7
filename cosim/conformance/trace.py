"""Everything the checker put on the bus and everything it received, with times: what the checks judge.

A sent frame carries what the contract says the controller must do with it (``effect``: accepted, or the
reason it must be dropped); a received frame carries what the checker's own receive checks made of it
(``reason`` None: accepted). The trace-judging checks (status counters, one answer per measurement,
deadlines, the controller's own E2E) read only this record.
"""

from __future__ import annotations

import bisect
from collections.abc import Iterator
from dataclasses import dataclass, field

import can

from buscontract.messages import Command, ControllerStatus, Payload

ACCEPTED = "accepted"
FOREIGN = "foreign"  # another session's frame: FramesIgnored
IGNORED = "ignored"  # a frame of the receiver's own kind in its session: FramesIgnored
#: the receive checks' drop reasons (buscontract.codec.RejectReason values) and the status signal each counts in
REJECT_SIGNALS = {"dlc": "RejectedDlc", "unknown_id": "RejectedId", "crc": "RejectedCrc",
                  "counter": "RejectedCounter", "format": "RejectedFormat"}


@dataclass(slots=True)
class Sent:
    """A frame the checker sent; ``effect`` is what the controller must make of it."""

    t: float
    msg: can.Message
    effect: str
    label: str = ""
    index: int | None = None  # SampleIndex of a measurement (also of a dropped one)
    u: tuple[float, float] | None = None  # an accepted measurement's displacements as the controller decodes them
    evaluation: int = -1  # an accepted measurement's law evaluation number (0 = the first this check sent)

    @property
    def is_measurement(self) -> bool:
        return self.u is not None


@dataclass(slots=True)
class Received:
    """A frame the checker received; ``reason`` None when its receive checks accepted it."""

    t: float
    msg: can.Message
    payload: Payload | None  # decoded; also for a frame of another session (``reason`` FOREIGN)
    reason: str | None
    lost: int = 0
    from_controller: bool = True  # attributed to the controller under test (not another pair's)

    @property
    def command(self) -> Command | None:
        """The accepted ActuatorCommand (None for any other frame, or a dropped one)."""
        return self.payload if self.reason is None and isinstance(self.payload, Command) else None

    @property
    def status(self) -> ControllerStatus | None:
        """The accepted ControllerStatus (None for any other frame, or a dropped one)."""
        return self.payload if self.reason is None and isinstance(self.payload, ControllerStatus) else None


@dataclass
class Trace:
    """The checker's sent and received frames in time order, and the session marks of the run."""

    sent: list[Sent] = field(default_factory=list)
    received: list[Received] = field(default_factory=list)
    handshake_at: float | None = None  # arrival of the handshake's ControllerStatus
    first_measurement_at: float | None = None
    third_party: dict[str, int] = field(default_factory=dict)  # other nodes' traffic seen: description -> frames

    # ------------------------------------------------------------------ received
    def from_controller(self, since: float = -1.0) -> Iterator[Received]:
        return (r for r in self.received if r.from_controller and r.t >= since)

    def commands(self, since: float = -1.0) -> list[tuple[float, Command]]:
        """Accepted ActuatorCommand frames of the controller, with arrival times."""
        return [(r.t, r.command) for r in self.from_controller(since) if r.command is not None]

    def statuses(self, since: float = -1.0) -> list[tuple[float, ControllerStatus]]:
        """Accepted ControllerStatus frames of the controller, with arrival times."""
        return [(r.t, r.status) for r in self.from_controller(since) if r.status is not None]

    def dropped(self, since: float = -1.0, frame_id: int | None = None) -> list[Received]:
        """The controller's frames the checker's receive checks dropped (or took for another session's), but not
        a free controller's announcements (ControllerStatus of session 0)."""
        return [r for r in self.from_controller(since) if r.reason is not None
                and not (r.reason == FOREIGN and isinstance(r.payload, ControllerStatus) and r.payload.session == 0)
                and (frame_id is None or r.msg.arbitration_id == frame_id)]

    @property
    def private(self) -> bool:
        """True when no other node's traffic was seen (the controller's counters are then exactly predictable)."""
        return not self.third_party

    # ------------------------------------------------------------------ answers
    def answers(self) -> dict[int, list[tuple[float, Command]]]:
        """For each accepted measurement (its position in :attr:`sent`), the non-failsafe commands echoing it.

        A command answers the latest accepted measurement with its SampleIndex sent before it arrived.
        """
        by_index: dict[int, list[tuple[float, int]]] = {}
        out: dict[int, list[tuple[float, Command]]] = {}
        for pos, s in enumerate(self.sent):
            if s.is_measurement:
                by_index.setdefault(s.index, []).append((s.t, pos))  # type: ignore[arg-type]
                out[pos] = []
        for t, cmd in self.commands():
            if cmd.failsafe:
                continue
            cands = by_index.get(cmd.sample_index)
            if not cands:
                continue
            i = bisect.bisect_left(cands, (t, -1)) - 1
            if i >= 0:
                out[cands[i][1]].append((t, cmd))
        return out

    def unanswerable_commands(self) -> list[tuple[float, Command]]:
        """Non-failsafe commands that echo no measurement the controller accepted before they arrived."""
        sent_at: dict[int, float] = {}
        for s in self.sent:
            if s.is_measurement:
                sent_at.setdefault(s.index, s.t)  # type: ignore[arg-type]
        return [(t, c) for t, c in self.commands() if not c.failsafe
                and not (c.sample_index in sent_at and sent_at[c.sample_index] < t)]
