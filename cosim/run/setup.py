"""The run set-up: every default of a co-simulation run, and its validation before any computation.

One meaning of gamma: the coefficient of the controller's cubic law f_c = sat(gamma u_yf^3, F_max)
(Eq. 10), N/m^3, <= 0 (hardening). The plant FMU's own gamma is always 0: the actuator is outside
it, in the controller. For ``run``, ``--gamma X`` and ``--set control.gamma=X`` say the same; with
neither, the run uses :data:`DEFAULT_GAMMA`.

The CAN FD data phase runs at :data:`CAN_DATA_BITRATE` (5 Mbit/s, what ISO 11898-2:2016
transceivers guarantee, and ``wiretime``'s default), the arbitration phase at 1 Mbit/s.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from cosim.run.tapbus import FaultPlan

DEFAULT_GAMMA = -8e13  # N/m^3, the rehearsal's controlled run
DEFAULT_SAMPLE_RATE_HZ = 5000.0
CAN_NOMINAL_BITRATE = 1e6  # bit/s
CAN_DATA_BITRATE = 5e6  # bit/s


@dataclass(frozen=True)
class RunConfig:
    """Everything a run needs besides the scenario (SI units; rpm only in the two speed fields, as typed)."""

    name: str = "run"
    speed_offset_rpm: float = 5.0
    speed_rpm: float | None = None  # absolute speed, overrides the offset
    duration_s: float = 10.0
    gamma: float = DEFAULT_GAMMA  # N/m^3, applied by the controller (see the module docstring)
    force_limit_n: float = 1.0
    sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ
    delay_samples: int = 0
    # the bus's actuator slot 2 (the scenario's second actuator) when its law differs; None: as slot 1
    gamma2: float | None = None
    force_limit2_n: float | None = None
    delay_samples2: int | None = None
    mode: str = "lockstep"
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
    reference_delay: bool = True  # the reference includes the controller's ZOH + N-sample delay
    plots: bool = True
    progress: bool = False  # a progress line on stderr (the CLI sets it for a terminal)

    def validate(self) -> None:
        """Raise ValueError naming the first parameter outside its allowed range (cheap: no model is built)."""
        import math

        from controller.core import CoreConfig, Mode

        checks = [
            ("duration_s", 0 < self.duration_s <= 3600, "(0, 3600] s"),
            ("sample_rate_hz", 10 <= self.sample_rate_hz <= 20000, "[10, 20000] Hz"),
            ("delay_samples", 0 <= self.delay_samples <= 64, "[0, 64]"),
            ("force_limit_n", 0 < self.force_limit_n <= 134.0, "(0, 134] N (the DBC's command range)"),
            ("mode", self.mode in ("lockstep", "realtime"), "lockstep or realtime"),
            ("on_controller_failure", self.on_controller_failure in ("stop", "open-loop"), "stop or open-loop"),
            ("command_timeout_s", 0 < self.command_timeout_s <= 10, "(0, 10] s"),
            ("controller_start_timeout_s", 0 < self.controller_start_timeout_s <= 3600, "(0, 3600] s"),
            ("busy_poll_us", 0 <= self.busy_poll_us <= 100_000, "[0, 100000] us"),
            ("reference_order", self.reference_order is None or self.reference_order in range(3, 32, 2),
             "odd, 3 .. 31, or None (adaptive)"),
        ]
        for name, ok, allowed in checks:
            if not ok:
                raise ValueError(f"{name} = {getattr(self, name)!r} is outside its allowed range {allowed}")
        for name, lo, hi, allowed in (("force_limit2_n", 0, 134.0, "(0, 134] N (the DBC's command range)"),
                                      ("delay_samples2", 0, 64, "[0, 64]")):
            v = getattr(self, name)
            if v is not None and not (lo < v <= hi if name == "force_limit2_n" else lo <= v <= hi):
                raise ValueError(f"{name} = {v!r} is outside its allowed range {allowed}")
        for name in ("speed_offset_rpm", "gamma"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} = {getattr(self, name)!r} must be a finite number")
        if self.speed_rpm is not None and not (math.isfinite(self.speed_rpm) and self.speed_rpm > 0):
            raise ValueError(f"speed_rpm = {self.speed_rpm!r} must be a positive number")
        if self.start_amplitude is not None and not 0 <= self.start_amplitude < 0.9:
            raise ValueError(f"start_amplitude = {self.start_amplitude!r} must be in [0, 0.9) of c_r")
        # the controller's own parameter checks, so a value the child would refuse never gets this far
        try:
            CoreConfig(self.law_params(), Mode(self.mode), self.sample_rate_hz, self.watchdog_timeout_s)
        except ValueError as exc:
            raise ValueError(f"controller: {exc}") from None
        if self.log_path is not None:
            parent = Path(self.log_path).parent
            if not parent.is_dir():
                raise ValueError(f"log path {str(self.log_path)!r}: folder {str(parent)!r} does not exist")
            if Path(self.log_path).suffix != ".mcap":
                raise ValueError(f"log path {str(self.log_path)!r} must end in .mcap")
        self.bus_load()

    def law_params(self):
        """The controller's law: slot 1 from gamma, force_limit_n, delay_samples; slot 2 its own where given."""
        from controller.law import LawParams

        return LawParams(self.gamma, self.force_limit_n, self.delay_samples, self.gamma2, self.force_limit2_n,
                         self.delay_samples2)

    def actuator_gamma(self, n_actuators: int):
        """The controller's gamma on each of the model's actuators (actuator s on slot s): one float when they
        agree (every caller of the CMR takes that), else a tuple."""
        g = self.law_params().slot_gamma[:max(n_actuators, 1)]
        return g[0] if len(set(g)) == 1 else tuple(g)

    def bus_load(self):
        """The frame plan's load at this sample rate (raises ValueError if it cannot fit on the wire)."""
        from buscontract.wiretime import BusTiming, check_contract

        try:
            import warnings

            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                return check_contract(self.sample_rate_hz, BusTiming(CAN_NOMINAL_BITRATE, CAN_DATA_BITRATE))
        except ValueError:
            raise
        except Exception as exc:  # BusOverloadError: the plan cannot run on the wire
            raise ValueError(f"sample_rate_hz = {self.sample_rate_hz:g}: {exc}") from None

    def bus_load_warnings(self) -> list[str]:
        """The wire-time check's warnings (e.g. a load above 70 %) as text."""
        import warnings

        from buscontract.wiretime import BusLoadWarning, BusTiming, check_contract

        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", BusLoadWarning)
            check_contract(self.sample_rate_hz, BusTiming(CAN_NOMINAL_BITRATE, CAN_DATA_BITRATE))
        return [str(c.message) for c in caught]

    @property
    def reference_actuator(self):
        """The sampled actuator the reference's reduction includes (None: the continuous reference)."""
        from plant.sampled_control import SampledActuator

        return SampledActuator(float(self.sample_rate_hz), int(self.delay_samples)) if self.reference_delay else None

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
