"""The run set-up: every default of a co-simulation run, the law on each actuator slot, and the validation of
both before any computation.

One meaning of gamma: the coefficient of the controller's cubic law f_c = sat(gamma u_yf^3, F_max)
(Eq. 10), N/m^3, <= 0 (hardening). The plant FMU's own gamma is always 0: the actuator is outside
it, in the controller. The law of both bus slots and the sample rate are one record,
:class:`controller.law.ControlLaw`, made for a scenario by :func:`law_for_scenario` from what the user
gave (:class:`LawRequest`: ``run``'s options, a sweep point's axes) and each actuator's own settings.

A :class:`RunConfig` is checked when it is made (``__post_init__``): a config that exists is valid, so
nothing downstream checks it again. The CAN FD data phase runs at :data:`CAN_DATA_BITRATE` (5 Mbit/s,
what ISO 11898-2:2016 transceivers guarantee, and ``wiretime``'s default), the arbitration phase at 1 Mbit/s.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass, field, fields
from pathlib import Path

from controller.law import N_SLOTS, ControlLaw, LawError, SlotLaw
from cosim.run.tapbus import FaultPlan

DEFAULT_GAMMA = -8e13  # N/m^3, the rehearsal's controlled run
DEFAULT_FORCE_LIMIT_N = 1.0
DEFAULT_SAMPLE_RATE_HZ = 5000.0
DEFAULT_LAW = ControlLaw.uniform(DEFAULT_GAMMA, DEFAULT_FORCE_LIMIT_N, 0, DEFAULT_SAMPLE_RATE_HZ)
LATENCY_BUDGET_MAX = 64  # [samples]
CAN_NOMINAL_BITRATE = 1e6  # bit/s
CAN_DATA_BITRATE = 5e6  # bit/s
MODES = ("lockstep", "realtime")


@functools.lru_cache(maxsize=64)
def _wire_check(sample_rate_hz: float) -> tuple[object, tuple[str, ...]]:
    """The frame plan's load at this rate and the wire-time check's warnings (ValueError if it cannot fit)."""
    from buscontract.wiretime import BusLoadWarning, BusTiming, check_contract

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", BusLoadWarning)
        try:
            load = check_contract(sample_rate_hz, BusTiming(CAN_NOMINAL_BITRATE, CAN_DATA_BITRATE))
        except ValueError:
            raise
        except Exception as exc:  # BusOverloadError: the plan cannot run on the wire
            raise ValueError(f"sample_rate_hz = {sample_rate_hz:g}: {exc}") from None
    return load, tuple(str(c.message) for c in caught if issubclass(c.category, BusLoadWarning))


@dataclass(frozen=True)
class RunConfig:
    """Everything a run needs besides the scenario (SI units; rpm only in the two speed fields, as typed).

    Checked when made: :class:`ValueError` names the first parameter outside its range.
    """

    name: str = "run"
    speed_offset_rpm: float = 5.0
    speed_rpm: float | None = None  # absolute speed, overrides the offset
    duration_s: float = 10.0
    law: ControlLaw = DEFAULT_LAW  # both slots' gamma, force limit, delay and the sample rate
    mode: str = "lockstep"
    latency_budget_samples: int = 1  # real time: the command answering sample k takes effect at k + L
    rt_priority: int | None = None  # SCHED_FIFO priority of master and controller (None: 10 in real time, else off)
    start_amplitude: float | None = None  # RMS/c_r on the reference cycle; None: the reference's own
    start_state: tuple[float, ...] | None = None  # a full (x, v) state; overrides start_amplitude
    bus_interface: str | None = None  # None: python-can config, else the embedded rotorbus
    bus_channel: str | None = None
    busy_poll_us: float = 200.0  # lock-step on the embedded bus: spin this long before sleeping in recv
    log_dir: Path = Path("logs")
    log_path: Path | None = None
    faults: FaultPlan = field(default_factory=FaultPlan)
    on_controller_failure: str = "stop"
    watchdog_timeout_s: float | None = None
    command_timeout_s: float = 0.25
    controller_start_timeout_s: float = 60.0  # a slow target or an emulated kernel takes tens of seconds
    external_controller: bool = False  # pair with a controller already on the bus instead of starting one
    reference_order: int | None = None  # None: adaptive, converged (cosim.run.reference.REFERENCE_CONTROL)
    reference_delay: bool = True  # the reference includes the controller's ZOH + total delay
    exact_reference: bool = True  # where the series is out of its depth, the full model's orbit (collocation)
    plots: bool = True
    progress: bool = False  # a progress line on stderr (the CLI sets it for a terminal)

    def __post_init__(self) -> None:
        if not isinstance(self.law, ControlLaw):
            raise ValueError(f"law = {self.law!r} must be a controller.law.ControlLaw")
        checks = [
            ("duration_s", 0 < self.duration_s <= 3600, "(0, 3600] s"),
            ("mode", self.mode in MODES, "lockstep or realtime"),
            ("latency_budget_samples", isinstance(self.latency_budget_samples, int)
             and 1 <= self.latency_budget_samples <= LATENCY_BUDGET_MAX, f"an integer in [1, {LATENCY_BUDGET_MAX}]"),
            ("on_controller_failure", self.on_controller_failure in ("stop", "open-loop"), "stop or open-loop"),
            ("command_timeout_s", 0 < self.command_timeout_s <= 10, "(0, 10] s"),
            ("controller_start_timeout_s", 0 < self.controller_start_timeout_s <= 3600, "(0, 3600] s"),
            ("busy_poll_us", 0 <= self.busy_poll_us <= 100_000, "[0, 100000] us"),
            ("rt_priority", self.rt_priority is None or (isinstance(self.rt_priority, int)
                                                         and 0 <= self.rt_priority <= 99), "0 (off) .. 99, or None"),
            ("reference_order", self.reference_order is None or self.reference_order in range(3, 32, 2),
             "odd, 3 .. 31, or None (adaptive)"),
        ]
        for name, ok, allowed in checks:
            if not ok:
                raise ValueError(f"{name} = {getattr(self, name)!r} is outside its allowed range {allowed}")
        if not math.isfinite(self.speed_offset_rpm):
            raise ValueError(f"speed_offset_rpm = {self.speed_offset_rpm!r} must be a finite number")
        if self.speed_rpm is not None and not (math.isfinite(self.speed_rpm) and self.speed_rpm > 0):
            raise ValueError(f"speed_rpm = {self.speed_rpm!r} must be a positive number")
        if self.start_amplitude is not None and not 0 <= self.start_amplitude < 0.9:
            raise ValueError(f"start_amplitude = {self.start_amplitude!r} must be in [0, 0.9) of c_r")
        from controller.core import CoreConfig, Mode

        try:  # the controller's own timing checks (the law checked itself when it was made)
            CoreConfig(self.law, Mode(self.mode), self.watchdog_timeout_s)
        except ValueError as exc:
            raise ValueError(f"controller: {exc}") from None
        if self.log_path is not None:
            parent = Path(self.log_path).parent
            if not parent.is_dir():
                raise ValueError(f"log path {str(self.log_path)!r}: folder {str(parent)!r} does not exist")
            if Path(self.log_path).suffix != ".mcap":
                raise ValueError(f"log path {str(self.log_path)!r} must end in .mcap")
        _wire_check(self.sample_rate_hz)

    @property
    def scheduling_priority(self) -> int | None:
        """The SCHED_FIFO priority asked for master and controller: ``rt_priority`` (0: none), else 10 in real
        time (where the OS grants it; a run says what it got) and none in lock-step (FIFO is antisocial on a
        shared machine)."""
        if self.rt_priority is not None:
            return self.rt_priority or None
        return 10 if self.mode == "realtime" else None

    @property
    def sample_rate_hz(self) -> float:
        """The controller's (and so the loop's) sample rate [Hz], the law's."""
        return self.law.sample_rate_hz

    @property
    def total_delay_samples(self) -> int:
        """Samples between a measurement and the force it causes: the controller's delay (slot 1) plus, in real
        time, the latency budget (docs/timing.md)."""
        return self.law.slots[0].delay_samples + (self.latency_budget_samples if self.mode == "realtime" else 0)

    def cmr_gamma(self, n_actuators: int) -> float | tuple[float, ...]:
        """The controller's gamma on each of the model's actuators (actuator s on slot s), as the CMR takes it:
        one float when they agree, else a tuple."""
        g = self.law.actuator_gammas(n_actuators)
        return g[0] if len(set(g)) == 1 else g

    def bus_load(self):
        """The frame plan's load at this sample rate (buscontract.wiretime.BusLoad)."""
        return _wire_check(self.sample_rate_hz)[0]

    def bus_load_warnings(self) -> list[str]:
        """The wire-time check's warnings (e.g. a load above 70 %) as text."""
        return list(_wire_check(self.sample_rate_hz)[1])

    @property
    def reference_actuator(self):
        """The sampled actuator the reference's reduction includes: the ZOH at the run's rate and its total
        delay (None: the continuous reference)."""
        from plant.sampled_control import SampledActuator

        return SampledActuator(self.sample_rate_hz, self.total_delay_samples) if self.reference_delay else None

    @property
    def speed_offset_rad_s(self) -> float:
        from plant.operating_point import rpm_to_rad_s

        return rpm_to_rad_s(self.speed_offset_rpm)

    def operating_point(self, model, omega_w_rad_s: float | None = None):
        """The run's operating point (omega_w located unless given; one equilibrium solve)."""
        from plant.operating_point import OperatingPoint, rpm_to_rad_s

        if self.speed_rpm is not None:
            return OperatingPoint.at(model, speed_rad_s=rpm_to_rad_s(self.speed_rpm), omega_w_rad_s=omega_w_rad_s)
        return OperatingPoint.at(model, speed_offset_rad_s=self.speed_offset_rad_s, omega_w_rad_s=omega_w_rad_s)


# --------------------------------------------------------------------------- the law on each actuator slot
@dataclass(frozen=True)
class LawRequest:
    """What the user gave for the law (``run``'s options, a sweep point's axes): ``slot`` maps SlotLaw's fields
    to a value for every actuator; what it leaves out each actuator keeps (its own, else the default).

    ``gamma_from_scenario``: the user set the actuators' gamma in the scenario (``--set control.gamma``),
    so each actuator's own gamma is meant even where it is 0.
    """

    slot: dict = field(default_factory=dict)
    sample_rate_hz: float | None = None
    gamma_from_scenario: bool = False

    @classmethod
    def of(cls, *, gamma_from_scenario: bool = False, **values) -> LawRequest:
        """From keyword values by SlotLaw field (and ``sample_rate_hz``); None means not given."""
        rate = values.pop("sample_rate_hz", None)
        unknown = set(values) - {f.name for f in fields(SlotLaw)}
        if unknown:
            raise ValueError(f"not a law parameter: {', '.join(sorted(unknown))}")
        return cls({k: v for k, v in values.items() if v is not None}, rate, gamma_from_scenario)


class SlotError(ValueError):
    """The scenario's actuators and the bus's slots cannot be reconciled (the message names the key)."""


def _slot_law(request: LawRequest, own: dict) -> SlotLaw:
    """A slot's law: the request's value of each field, else the actuator's own, else the run's default."""
    defaults = {"gamma": DEFAULT_GAMMA, "force_limit_n": DEFAULT_FORCE_LIMIT_N}
    values = {}
    for f in fields(SlotLaw):
        v = request.slot.get(f.name)
        v = own.get(f.name) if v is None else v
        v = defaults.get(f.name, f.default) if v is None else v
        values[f.name] = v
    return SlotLaw(**values)


def law_for_scenario(scenario, request: LawRequest | None = None) -> ControlLaw:
    """The controller's law on the bus's slots for ``scenario``'s actuators (slot s carries actuator s).

    gamma: the request's for every actuator, else each actuator's own when the scenario gives any non-zero one
    (or the user set them), else :data:`DEFAULT_GAMMA`. Force limit and delay: the request's for every actuator,
    else each actuator's ``force_limit`` / ``delay`` (s, a whole number of samples), else the defaults. The
    sample rate: the request's, else the actuators' (they must agree), else :data:`DEFAULT_SAMPLE_RATE_HZ`. A
    slot without an actuator takes slot 1's law; it measures 0 and its command is ignored.
    """
    request = request or LawRequest()
    acts = scenario.layout.actuators
    if len(acts) > N_SLOTS:
        raise SlotError(f"actuators: the scenario has {len(acts)} actuators; a run carries at most {N_SLOTS} "
                        f"(the bus contract's actuator slots, buscontract/rotor.dbc)")
    rates = {a.sample_rate_hz for a in acts if a.sample_rate_hz is not None}
    if request.sample_rate_hz is None and len(rates) > 1:
        raise SlotError(f"actuators: sample rates {sorted(rates)} Hz differ; the bus samples every actuator at one "
                        "rate")
    rate = request.sample_rate_hz if request.sample_rate_hz is not None else (
        rates.pop() if rates else DEFAULT_SAMPLE_RATE_HZ)
    for i, a in enumerate(acts, 1):
        if a.sample_rate_hz is not None and a.sample_rate_hz != rate:
            raise SlotError(f"actuators.{i}.sample_rate = {a.sample_rate_hz:g} Hz differs from the run's sample "
                            f"rate {rate:g} Hz: give one")
    own_gamma = request.gamma_from_scenario or any(a.gamma != 0.0 for a in acts)
    slots = []
    for i, a in enumerate(acts, 1):
        # each actuator's own settings in the scenario (only some law fields have one)
        own: dict = {"force_limit_n": a.force_limit_n}
        if own_gamma:
            own["gamma"] = a.gamma
        if a.delay_s is not None:
            n = a.delay_s * rate
            if abs(n - round(n)) > 1e-6:
                raise SlotError(f"actuators.{i}.delay = {a.delay_s:g} s is not a whole number of samples at "
                                f"{rate:g} Hz (the controller delays by whole samples)")
            own["delay_samples"] = int(round(n))
        slots.append(_slot_law(request, own))
    if not slots:  # no actuator: both slots carry the run's (unused) law
        slots.append(_slot_law(request, {}))
    while len(slots) < N_SLOTS:
        slots.append(slots[0])
    try:
        return ControlLaw(tuple(slots), rate)
    except LawError as exc:
        raise SlotError(str(exc)) from None
