"""The command the contract expects for each law evaluation: sat(gamma u^3) of the evaluation N earlier.

The reference is controller.law's undelayed law on the measurement as the controller decodes it, quantised
as the ActuatorCommand frame carries it. The delay line counts evaluations (accepted measurements), per
slot with that slot's delay; it starts with zero force (when the controller is fresh; else the first N
answers are not judged) and, in real time, is emptied by a watchdog trip.
"""

from __future__ import annotations

import bisect

from buscontract.codec import Codec
from buscontract.messages import Command
from controller.law import ControlLaw, CubicLaw, SlotLaw
from cosim.conformance.spec import ControllerSpec

ZERO = Command(0, (0.0, 0.0))
RAW_FORCE = 1e-6  # the ActuatorCommand's force step [N]


def raw_force(force: float) -> int:
    return round(force / RAW_FORCE)


class Reference:
    """Expected commands for the checker's law evaluations (``history``: the decoded displacements in order)."""

    def __init__(self, spec: ControllerSpec, codec: Codec) -> None:
        undelayed = ControlLaw(tuple(SlotLaw(s.gamma, s.force_limit_n, 0) for s in spec.law.slots),
                               spec.law.sample_rate_hz)
        self.law = CubicLaw(undelayed)  # the delays are applied here, per slot
        self.delays = spec.delays
        self.codec = codec
        self.history: list[tuple[float, float]] = []
        self.resets: list[int] = []  # evaluation numbers from which the line starts empty (real-time trips)
        self.fresh = False  # the controller had evaluated nothing before the checker's first measurement
        self._cache: dict[tuple[float, float], Command] = {}

    def add(self, u: tuple[float, float]) -> int:
        """Record the next evaluation; returns its number."""
        self.history.append(u)
        return len(self.history) - 1

    def reset_at(self, evaluation: int) -> None:
        """The delay line was emptied before evaluation ``evaluation``."""
        self.resets.append(evaluation)

    def quantized(self, u: tuple[float, float]) -> Command:
        """The undelayed law's command for ``u`` as the ActuatorCommand frame carries it."""
        cmd = self._cache.get(u)
        if cmd is None:
            out = self.law.evaluate(u[0], u[1])
            data = self.codec.encode_command(Command(0, out.force, out.saturated), 0)
            cmd = self._cache[u] = self.codec.decode(self.codec.command, data)  # type: ignore[assignment]
        return cmd  # type: ignore[return-value]

    def source(self, evaluation: int, slot: int, delays: tuple[int, int] | None = None) -> int | None:
        """The evaluation whose law slot ``slot`` of ``evaluation`` carries; -1 for zero force, None if unknown."""
        d = (self.delays if delays is None else delays)[slot]
        src = evaluation - d
        i = bisect.bisect_right(self.resets, evaluation) - 1
        floor = self.resets[i] if i >= 0 else 0
        if src >= floor:
            return src
        return -1 if (self.fresh or i >= 0) else None

    def expected(self, evaluation: int, delays: tuple[int, int] | None = None) -> Command | None:
        """The command due for ``evaluation`` (None when it depends on measurements before the checker's)."""
        force, sat = [0.0, 0.0], [False, False]
        for slot in (0, 1):
            src = self.source(evaluation, slot, delays)
            if src is None:
                return None
            if src >= 0:
                q = self.quantized(self.history[src])
                force[slot], sat[slot] = q.force[slot], q.saturated[slot]
        return Command(0, (force[0], force[1]), (sat[0], sat[1]))


def fmt_force(f: tuple[float, float]) -> str:
    return f"({f[0]:+.6f}, {f[1]:+.6f}) N"


def mismatch(cmd: Command, exp: Command, tol: float = 0.0, magnitude_only: bool = False) -> tuple[str, str] | None:
    """(expected, observed) texts of the first field of ``cmd`` that differs from ``exp``, or None."""
    for i in (0, 1):
        o, e = cmd.force[i], exp.force[i]
        if magnitude_only:
            o, e = abs(o), abs(e)
        if abs(raw_force(o) - raw_force(e)) > round(tol / RAW_FORCE):
            if magnitude_only:
                return f"|ForceActuator{i + 1}| = {e:.6f} N", f"{o:.6f} N"
            return f"ForceActuator{i + 1} = {e:+.6f} N", f"{o:+.6f} N"
    for i in (0, 1):
        if cmd.saturated[i] != exp.saturated[i]:
            return f"SaturatedActuator{i + 1} = {int(exp.saturated[i])}", str(int(cmd.saturated[i]))
    if cmd.failsafe:
        return "Failsafe = 0", "1"
    return None


def fmt_u(u: tuple[float, float]) -> str:
    return f"u_yf = ({u[0]:+.4g}, {u[1]:+.4g}) m"
