"""The online law check of a run: every command against sat(gamma u^3) of the law the controller was told.

The run loop feeds :meth:`LawMonitor.observe` once per sample with the sample index, the slots' measured u_yf
as they went on the wire (after the DBC quantisation, i.e. as the controller decodes them; ``quantize=True``
takes them before) and the command received (None when none came). The monitor evaluates each slot's law
((gamma u) u) u clipped to +-F_max, delays it by that slot's N law evaluations, and compares it with the
command's force as the ActuatorCommand frame carries it (the codec's rounding to 1e-6 N) and its saturation
flag. A command
answers the sample its SampleIndexEcho names (real time: an earlier one); a failsafe command is counted, not
compared (and empties the delay lines when the controller is a real-time one). :meth:`report` says per slot
how many commands differ and the first sample that does, with the expected and received values.

It costs about 1.5 us per sample (``tests/test_law_monitor.py`` measures it) and keeps no per-sample
structure: the delay lines and the window of expected values are lists preallocated at the start. It imports only
controller.law (for the law record), so the run loop can hold one without the checker.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

from controller.law import ControlLaw

#: the DBC scales (PlantMeasurement.UyfBearing1/2, ActuatorCommand.ForceActuator1/2); the tests hold them to rotor.dbc
U_SCALE = 1e-11
F_SCALE = 1e-6


class CommandLike(Protocol):
    """What the monitor reads of a command (buscontract.messages.Command has it)."""

    sample_index: int
    force: tuple[float, float]
    saturated: tuple[bool, bool]
    failsafe: bool


@dataclass(frozen=True)
class SlotReport:
    """One slot: commands compared, how many differ, the first that does (expected and received values)."""

    slot: int
    checked: int
    differing: int
    first_sample: int | None = None
    expected_force: float | None = None
    received_force: float | None = None
    expected_saturated: bool | None = None
    received_saturated: bool | None = None

    def line(self) -> str:
        if not self.differing:
            return f"slot {self.slot}: {self.checked} commands, all sat(gamma u^3) of the law"
        return (f"slot {self.slot}: {self.differing} of {self.checked} commands differ from the law; first at sample "
                f"{self.first_sample}: expected {self.expected_force:+.6f} N (saturated "
                f"{int(bool(self.expected_saturated))}), received {self.received_force:+.6f} N (saturated "
                f"{int(bool(self.received_saturated))})")


@dataclass(frozen=True)
class LawMonitorReport:
    """Per slot, and the commands not compared: failsafe ones, and those echoing no sample in the window."""

    slots: tuple[SlotReport, ...]
    failsafe: int
    unmatched: int

    @property
    def differing(self) -> int:
        return sum(s.differing for s in self.slots)

    @property
    def ok(self) -> bool:
        return self.differing == 0

    def lines(self) -> list[str]:
        out = [s.line() for s in self.slots]
        if self.failsafe or self.unmatched:
            out.append(f"not compared: {self.failsafe} failsafe commands, {self.unmatched} echoing no recent sample")
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"ok": self.ok, "failsafe": self.failsafe, "unmatched": self.unmatched,
                "slots": [s.__dict__.copy() for s in self.slots]}


class LawMonitor:
    """Checks each command of a run against the law, per slot with that slot's delay (see the module doc).

    ``law``: the law the controller was told (per-slot gamma, force limit, delay); ``slots``: how many slots
    carry an actuator (1: slot 2 is not checked); ``window``: how many recent samples a command may answer
    (rounded up to a power of two); ``empties_on_failsafe``: a failsafe command empties the delay lines (the
    real-time controller's watchdog); ``quantize``: the loop passes u before the DBC quantisation (by default it
    passes them as they went on the wire, which saves two roundings per sample).
    """

    __slots__ = ("_g1", "_g2", "_f1", "_f2", "_n1", "_n2", "_line1", "_line2", "_pos1", "_pos2", "_mask", "_idx",
                 "_e1", "_e2", "_es1", "_es2", "_check2", "_empties", "_quantize", "matched", "differing", "first",
                 "failsafe", "unmatched")

    def __init__(self, law: ControlLaw, slots: int = 2, window: int = 4096, empties_on_failsafe: bool = False,
                 quantize: bool = False) -> None:
        if slots not in (1, 2):
            raise ValueError(f"slots must be 1 or 2, got {slots!r}")
        if not (isinstance(window, int) and window >= 1):
            raise ValueError(f"window must be a positive integer, got {window!r}")
        size = 1 << (window - 1).bit_length()
        self._g1, self._g2 = law.gammas
        self._f1, self._f2 = law.force_limits_n
        self._n1, self._n2 = law.delays
        self._check2 = slots == 2
        self._empties = empties_on_failsafe
        self._quantize = quantize
        self._mask = size - 1
        self._idx = [-1] * size
        self._e1, self._e2 = [0.0] * size, [0.0] * size  # expected force per slot, as the frame carries it
        self._es1, self._es2 = [False] * size, [False] * size  # expected saturation flag per slot
        self.matched = 0  # commands compared
        self.differing = [0, 0]
        self.first: list[tuple[int, float, float, bool, bool] | None] = [None, None]
        self.failsafe = 0
        self.unmatched = 0
        self.reset()

    def reset(self) -> None:
        """Empty the delay lines (the next N expected forces are zero)."""
        self._line1 = ([0.0] * self._n1, [False] * self._n1)  # (forces, saturation flags) of N evaluations
        self._line2 = ([0.0] * self._n2, [False] * self._n2)
        self._pos1 = self._pos2 = 0

    def measured(self, k: int, u1: float, u2: float) -> None:
        """Sample ``k``'s measurement: the law evaluation it starts, and the command now due for it."""
        if self._quantize:
            u1, u2 = round(u1 / U_SCALE) * U_SCALE, round(u2 / U_SCALE) * U_SCALE
        j = k & self._mask
        self._idx[j] = k & 0xFFFFFFFF
        f = self._g1 * u1 * u1 * u1  # ((gamma u) u) u, as the controller computes it
        fmax = self._f1
        if f > fmax:
            f, sat = fmax, True
        elif f < -fmax:
            f, sat = -fmax, True
        else:
            sat = False
        f = round(f / F_SCALE) * F_SCALE  # as the frame carries it (the codec's rounding and scale)
        if self._n1:
            forces, flags = self._line1
            p = self._pos1
            self._e1[j], self._es1[j] = forces[p], flags[p]
            forces[p], flags[p] = f, sat
            self._pos1 = p + 1 if p + 1 < self._n1 else 0
        else:
            self._e1[j], self._es1[j] = f, sat
        f = self._g2 * u2 * u2 * u2
        fmax = self._f2
        if f > fmax:
            f, sat = fmax, True
        elif f < -fmax:
            f, sat = -fmax, True
        else:
            sat = False
        f = round(f / F_SCALE) * F_SCALE
        if self._n2:
            forces, flags = self._line2
            p = self._pos2
            self._e2[j], self._es2[j] = forces[p], flags[p]
            forces[p], flags[p] = f, sat
            self._pos2 = p + 1 if p + 1 < self._n2 else 0
        else:
            self._e2[j], self._es2[j] = f, sat

    def commanded(self, cmd: CommandLike) -> None:
        """A command received: compared with the law due for the sample it echoes."""
        if cmd.failsafe:
            self.failsafe += 1
            if self._empties:
                self.reset()
            return
        k = cmd.sample_index
        j = k & self._mask
        if self._idx[j] != k:
            self.unmatched += 1
            return
        self.matched += 1
        force, sat = cmd.force, cmd.saturated
        if force[0] != self._e1[j] or sat[0] != self._es1[j]:
            self._differ(0, k, self._e1[j], force[0], self._es1[j], sat[0])
        if self._check2 and (force[1] != self._e2[j] or sat[1] != self._es2[j]):
            self._differ(1, k, self._e2[j], force[1], self._es2[j], sat[1])

    def observe(self, k: int, u1: float, u2: float, cmd: CommandLike | None) -> None:
        """One sample of the run loop: its measurement and the command received (None: none came)."""
        self.measured(k, u1, u2)
        if cmd is not None:
            self.commanded(cmd)

    def _differ(self, slot: int, k: int, expected: float, received: float, exp_sat: bool, got_sat: bool) -> None:
        self.differing[slot] += 1
        if self.first[slot] is None:
            self.first[slot] = (k, expected, received, exp_sat, got_sat)

    def report(self) -> LawMonitorReport:
        """Per slot: commands compared, how many differ, the first differing sample with its values."""
        out = []
        for s in range(2 if self._check2 else 1):
            first = self.first[s]
            if first is None:
                out.append(SlotReport(s + 1, self.matched, 0))
            else:
                out.append(SlotReport(s + 1, self.matched, self.differing[s], first[0], first[1], first[2],
                                      bool(first[3]), bool(first[4])))
        return LawMonitorReport(tuple(out), self.failsafe, self.unmatched)
