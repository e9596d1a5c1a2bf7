"""The control law, owned here with its limits: f_c = sat(gamma * u_yf**3, +-F_max) per actuator slot (Eq. 10),
delayed by N samples, at one sample rate.

One record, :class:`ControlLaw`, carries the law of both bus slots (:class:`SlotLaw`: gamma, force limit,
delay) and the sample rate. It is validated once, when it is made; everything that needs the law (the
controller process and its command line, the master's launch arguments, the run set-up, the CMR reference,
the log's metadata, replay) takes this record. :data:`LAW_OPTIONS` is the law's part of the controller's
command line: the one table from which the controller's options are parsed and the master's launch
arguments are written.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

#: The bus contract's actuator slots (UyfBearing1/2, ForceActuator1/2 in buscontract/rotor.dbc).
N_SLOTS = 2
#: Largest force the ActuatorCommand frame can carry [N] (28-bit signed, 1e-6 N steps).
FORCE_LIMIT_MAX = 134.217727
GAMMA_MIN = -1e16  # [N/m^3]
DELAY_MAX = 1000  # [samples]
SAMPLE_RATE_MIN, SAMPLE_RATE_MAX = 10.0, 20_000.0  # [Hz]; buscontract.wiretime checks the frame plan's load


class LawError(ValueError):
    """A law parameter outside its range; the message names the parameter (``param``) and the range."""

    def __init__(self, param: str, message: str) -> None:
        super().__init__(message)
        self.param = param


def _slot_name(field: str, slot: int) -> str:
    """``gamma`` for slot 1, ``gamma2`` for slot 2 (the controller's option names without dashes)."""
    return field if slot == 0 else f"{field}{slot + 1}"


def check_gamma(value: float, name: str = "gamma") -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not (
            math.isfinite(value) and GAMMA_MIN <= value <= 0.0):
        raise LawError(name, f"{name} must be a finite number in [{GAMMA_MIN:g}, 0] N/m^3 (negative = hardening), "
                             f"got {value!r}")
    return float(value)


def check_force_limit(value: float, name: str = "force_limit") -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not (
            math.isfinite(value) and 0.0 < value <= FORCE_LIMIT_MAX):
        raise LawError(name, f"{name} must be in (0, {FORCE_LIMIT_MAX}] N (the ActuatorCommand frame's range), "
                             f"got {value!r}")
    return float(value)


def check_delay(value: int, name: str = "delay_samples") -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= DELAY_MAX:
        raise LawError(name, f"{name} must be an integer in [0, {DELAY_MAX}] samples, got {value!r}")
    return value


def check_sample_rate(value: float, name: str = "sample_rate") -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not (
            math.isfinite(value) and SAMPLE_RATE_MIN <= value <= SAMPLE_RATE_MAX):
        raise LawError(name, f"{name} must be in [{SAMPLE_RATE_MIN:g}, {SAMPLE_RATE_MAX:g}] Hz, got {value!r}")
    return float(value)


#: each law field's check, and the name it goes by in messages (slot 2: with a "2")
_CHECKS = {"gamma": check_gamma, "force_limit_n": check_force_limit, "delay_samples": check_delay,
           "sample_rate_hz": check_sample_rate}
_NAMES = {"gamma": "gamma", "force_limit_n": "force_limit", "delay_samples": "delay_samples"}


@dataclass(frozen=True)
class SlotLaw:
    """One actuator slot's law: gamma [N/m^3] (<= 0, hardening), force limit F_max [N], delay N [samples]."""

    gamma: float
    force_limit_n: float = 1.0
    delay_samples: int = 0

    def checked(self, slot: int) -> SlotLaw:
        """This law with every value checked (LawError names slot ``slot``'s parameter)."""
        return SlotLaw(**{f.name: _CHECKS[f.name](getattr(self, f.name), _slot_name(_NAMES[f.name], slot))
                          for f in fields(SlotLaw)})


@dataclass(frozen=True)
class ControlLaw:
    """The law of both bus slots and the sample rate [Hz]; checked when made (LawError names the parameter).

    Slot s carries the scenario's actuator s (a slot without an actuator measures 0 and its command is
    ignored). Make one with :meth:`uniform` (both slots alike) or from two :class:`SlotLaw`.
    """

    slots: tuple[SlotLaw, ...]
    sample_rate_hz: float

    def __post_init__(self) -> None:
        slots = tuple(self.slots)
        if len(slots) != N_SLOTS or not all(isinstance(s, SlotLaw) for s in slots):
            raise LawError("slots", f"a law has exactly {N_SLOTS} SlotLaw slots (the bus contract's actuator "
                                    f"slots), got {self.slots!r}")
        object.__setattr__(self, "slots", tuple(s.checked(i) for i, s in enumerate(slots)))
        object.__setattr__(self, "sample_rate_hz", check_sample_rate(self.sample_rate_hz))

    @classmethod
    def uniform(cls, gamma: float, force_limit_n: float = 1.0, delay_samples: int = 0,
                sample_rate_hz: float = 5000.0) -> ControlLaw:
        """Both slots with the same law."""
        s = SlotLaw(gamma, force_limit_n, delay_samples)
        return cls((s, s), sample_rate_hz)

    @property
    def gammas(self) -> tuple[float, ...]:
        return tuple(s.gamma for s in self.slots)

    @property
    def force_limits_n(self) -> tuple[float, ...]:
        return tuple(s.force_limit_n for s in self.slots)

    @property
    def delays(self) -> tuple[int, ...]:
        return tuple(s.delay_samples for s in self.slots)

    @property
    def uniform_slots(self) -> bool:
        return len(set(self.slots)) == 1

    def actuator_gammas(self, n_actuators: int) -> tuple[float, ...]:
        """gamma on each of the model's ``n_actuators`` actuators (actuator s on slot s), for the CMR."""
        return self.gammas[:max(n_actuators, 1)]

    def with_gamma(self, gamma: float) -> ControlLaw:
        """The same law with ``gamma`` on every slot (0: uncontrolled)."""
        return replace(self, slots=tuple(replace(s, gamma=gamma) for s in self.slots))

    def with_sample_rate(self, sample_rate_hz: float) -> ControlLaw:
        return replace(self, sample_rate_hz=sample_rate_hz)

    def to_dict(self) -> dict[str, Any]:
        """Plain values (the log's metadata, the run summary's JSON); :meth:`from_dict` reads them back."""
        return {"sample_rate_hz": self.sample_rate_hz, "slots": [asdict(s) for s in self.slots]}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ControlLaw:
        """The law of :meth:`to_dict` (a slot field an older record lacks takes its default)."""
        try:
            return cls(tuple(SlotLaw(**{f.name: s[f.name] for f in fields(SlotLaw) if f.name in s})
                             for s in d["slots"]), float(d["sample_rate_hz"]))
        except (KeyError, TypeError) as exc:
            raise LawError("law", f"not a control law record: {exc!r} in {d!r}") from None


# --------------------------------------------------------------------------- the law's command-line options
@dataclass(frozen=True)
class LawOption:
    """One command-line option of the law: ``flag`` sets ``field`` of slot ``slot`` (None: the law's own field).

    A slot-2 option left out means "as slot 1" (``default`` None).
    """

    flag: str
    field: str
    slot: int | None
    metavar: str
    help: str
    default: float | int | None = None

    @property
    def dest(self) -> str:
        return self.flag.lstrip("-").replace("-", "_")


#: The law's options, in the controller's command line and in the master's launch arguments alike.
LAW_OPTIONS: tuple[LawOption, ...] = (
    LawOption("--gamma", "gamma", 0, "G", "cubic gain in N/m^3, <= 0 (hardening), typical -8e12 .. -8e13"),
    LawOption("--force-limit", "force_limit_n", 0, "F", f"actuator force limit F_max in N, (0, {FORCE_LIMIT_MAX}]"),
    LawOption("--delay-samples", "delay_samples", 0, "N",
              f"delay in samples, [0, {DELAY_MAX}] (0: answer sample k from sample k)", 0),
    LawOption("--gamma2", "gamma", 1, "G", "actuator slot 2's own gain (default: --gamma; the options above are "
              "slot 1's)"),
    LawOption("--force-limit2", "force_limit_n", 1, "F", "actuator slot 2's own force limit (default: --force-limit)"),
    LawOption("--delay-samples2", "delay_samples", 1, "N", "actuator slot 2's own delay (default: --delay-samples)"),
    LawOption("--sample-rate", "sample_rate_hz", None, "HZ",
              f"sample rate in Hz, [{SAMPLE_RATE_MIN:g}, {SAMPLE_RATE_MAX:g}] (the master's rate; the delay counts "
              "these samples)"),
)



def parse_option(option: LawOption, raw: str) -> float | int:
    """The value of ``option`` typed on a command line, checked against the law's limits (LawError names the flag)."""
    integer = option.field == "delay_samples"
    try:
        value: float | int = int(raw) if integer else float(raw)
    except ValueError:
        value = raw  # type: ignore[assignment]  # refused below with the range
    return _CHECKS[option.field](value, option.flag)


def law_from_options(values: dict[str, Any]) -> ControlLaw:
    """The law from option values by ``LawOption.dest`` (slot-2 values None: as slot 1)."""
    per_slot: list[dict[str, Any]] = [{}, {}]
    rate = None
    for opt in LAW_OPTIONS:
        v = values.get(opt.dest, opt.default)
        if opt.slot is None:
            rate = v
        elif v is not None:
            per_slot[opt.slot][opt.field] = v
    missing = [o.flag for o in LAW_OPTIONS if o.slot in (0, None) and o.default is None and values.get(o.dest) is None]
    if missing:
        raise LawError(missing[0].lstrip("-"), f"the law needs {', '.join(missing)}")
    s1 = SlotLaw(**per_slot[0])
    s2 = replace(s1, **per_slot[1])
    return ControlLaw((s1, s2), rate)  # type: ignore[arg-type]


def law_argv(law: ControlLaw) -> list[str]:
    """The law as command-line arguments (slot 2's options only where it differs from slot 1)."""
    out: list[str] = []
    s1, s2 = law.slots
    for opt in LAW_OPTIONS:
        if opt.slot is None:
            value = law.sample_rate_hz
        else:
            value = getattr(law.slots[opt.slot], opt.field)
            if opt.slot == 1 and value == getattr(s1, opt.field):
                continue
        out += [opt.flag, repr(value)]
    return out


# --------------------------------------------------------------------------- evaluation
@dataclass(frozen=True, slots=True)
class LawOutput:
    """Forces [N] of both actuators and whether each was clipped to +-F_max."""

    force: tuple[float, float]
    saturated: tuple[bool, bool]


_ZERO = LawOutput((0.0, 0.0), (False, False))


class CubicLaw:
    """Pure, deterministic law with an N-sample delay line (no clock, no I/O).

    :meth:`step` takes the displacements of sample k and returns the output computed
    from sample k - N (zero force for k < N). With N = 0 it returns the output of sample k.
    Slots with different delays each take their force from their own sample k - N_s.
    """

    __slots__ = ("law", "_line", "_pos", "_g1", "_g2", "_fmax1", "_fmax2", "_d1", "_d2", "_split")

    def __init__(self, law: ControlLaw) -> None:
        self.law = law
        self._g1, self._g2 = law.gammas
        self._fmax1, self._fmax2 = law.force_limits_n
        self._d1, self._d2 = law.delays
        self._split = self._d1 != self._d2
        self.reset()

    def evaluate(self, u1: float, u2: float) -> LawOutput:
        """Undelayed law for one sample, ((gamma u) u) u in double precision, clipped to +-F_max."""
        fmax1, fmax2 = self._fmax1, self._fmax2
        f1 = self._g1 * u1 * u1 * u1
        f2 = self._g2 * u2 * u2 * u2
        s1 = s2 = False
        if f1 > fmax1:
            f1, s1 = fmax1, True
        elif f1 < -fmax1:
            f1, s1 = -fmax1, True
        if f2 > fmax2:
            f2, s2 = fmax2, True
        elif f2 < -fmax2:
            f2, s2 = -fmax2, True
        return LawOutput((f1, f2), (s1, s2))

    def step(self, u1: float, u2: float) -> LawOutput:
        """Feed sample k, return the output for sample k - N (per slot when the delays differ)."""
        out = self.evaluate(u1, u2)
        line = self._line
        if not line:
            return out
        pos = self._pos
        n = len(line)
        if self._split:  # the line holds samples k - max(N_s) .. k
            line[pos] = out
            a, b = line[(pos - self._d1) % n], line[(pos - self._d2) % n]
            self._pos = (pos + 1) % n
            return LawOutput((a.force[0], b.force[1]), (a.saturated[0], b.saturated[1]))
        delayed = line[pos]
        line[pos] = out
        self._pos = (pos + 1) % n
        return delayed

    def reset(self) -> None:
        """Empty the delay line (the next N outputs are zero)."""
        n = max(self._d1, self._d2) + 1 if self._split else self._d1
        self._line = [_ZERO] * n
        self._pos = 0
