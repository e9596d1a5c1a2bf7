"""What every check sees: the spec, the checker's master side with its trace, the controller process if the
checker started it, the results so far, and the shared episodes (traffic several checks judge)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import can

from buscontract.messages import ControllerStatus
from cosim.conformance.diagnose import sample_index_of, summarize_drops
from cosim.conformance.launcher import ControllerUnderTest, describe_exit
from cosim.conformance.link import Master
from cosim.conformance.report import CheckResult
from cosim.conformance.spec import ControllerSpec
from cosim.conformance.trace import Sent


class NotRun(Exception):  # noqa: N818 (a check's outcome, not an error)
    """Raised by a check that cannot be judged; ``details`` are further report lines."""

    def __init__(self, why: str, details: list[str] | None = None) -> None:
        super().__init__(why)
        self.why = why
        self.details = details or []


class Context:
    """The state shared by the checks of one run of the checker."""

    def __init__(self, bus: can.BusABC, spec: ControllerSpec, controller: ControllerUnderTest | None = None,
                 master_factory: Callable[[], Master] | None = None) -> None:
        self.bus = bus
        self.spec = spec
        self.controller = controller
        self._new_master = master_factory or (lambda: Master(bus, spec, session=spec.session, alive=self.alive))
        self.master = self._new_master()
        self.main = self.master  # the main session's master: the trace checks judge its trace
        self.results: dict[str, CheckResult] = {}
        self.handshake_status: ControllerStatus | None = None
        self.status_mark: tuple[ControllerStatus | None, int] | None = None  # a status and the frames it counts
        self._episodes: dict[str, Any] = {}

    # ------------------------------------------------------------------ episodes
    def episode(self, name: str, run: Callable[[], Any]) -> Any:
        """The result of the shared episode ``name``, run once (by the first check that needs it)."""
        if name not in self._episodes:
            self._episodes[name] = run()
        return self._episodes[name]

    def fresh_master(self) -> Master:
        """A new master side (its own trace and session; the given one if the controller is bound)."""
        self.master = self._new_master()
        self.status_mark = None
        return self.master

    # ------------------------------------------------------------------ the controller process
    def alive(self) -> bool:
        return self.controller is None or self.controller.alive()

    def exit_details(self) -> list[str]:
        return describe_exit(self.controller) if self.controller is not None else []

    def require_alive(self) -> None:
        """NotRun when the controller process the checker started has ended."""
        if self.controller is not None and not self.controller.alive():
            head, *tail = self.exit_details()
            raise NotRun(head.partition(";")[0], tail)

    def require_responsive(self) -> None:
        """NotRun when the controller has ended or stopped answering (why, as far as the trace tells)."""
        self.require_alive()
        m = self.master
        if m.unresponsive:
            why, details = self.silence_reason(m.last_sent_at - 5.0)
            raise NotRun(f"the controller stopped answering measurements ({why})", details)
        if m.first_miss is not None:
            observed, details = self.no_reply(m.first_miss, m.spec.reply_timeout)
            raise NotRun(f"the controller left SampleIndex {m.first_miss.index} unanswered ({observed}); see "
                         "one_answer_per_measurement", details)

    # ------------------------------------------------------------------ explanations
    def silence_reason(self, since: float) -> tuple[str, list[str]]:
        """Why no valid answer came since ``since``: its frames were dropped (and why), it ended, or nothing came."""
        m = self.master
        drops = m.trace.dropped(since)
        if drops:
            lines = summarize_drops(drops, m.codec, m.session)
            return f"{len(drops)} of its frames were dropped by the receive checks", lines
        if not self.alive():
            return "its process ended", self.exit_details()
        return "no frame came", []

    def no_reply(self, sent: Sent, waited: float) -> tuple[str, list[str]]:
        """(observed, details) for a measurement left unanswered: dropped replies told from none."""
        m = self.master
        drops = [r for r in m.trace.dropped(sent.t) if r.msg.arbitration_id == m.codec.command.frame_id
                 and sample_index_of(bytes(r.msg.data), m.codec) == sent.index]
        if drops:
            return (f"{len(drops)} ActuatorCommand frame(s) echoing it, dropped by the receive checks",
                    summarize_drops(drops, m.codec, m.session))
        later = {s.index for s in m.trace.sent if s.t > sent.t}
        others = [c for t, c in m.trace.commands(sent.t) if c.sample_index != sent.index and not c.failsafe
                  and c.sample_index not in later]
        if others:
            return (f"no command echoing it within {waited:g} s; commands echoing other indices came "
                    f"(SampleIndexEcho {others[0].sample_index})", [])
        if not self.alive():
            return "none: the controller process ended", self.exit_details()
        reason, details = self.silence_reason(sent.t)
        return f"none within {waited:g} s ({reason})", details
