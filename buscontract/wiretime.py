"""Worst-case CAN wire time of a frame plan, bus load, and a feasibility check.

Classic CAN (Davis et al. 2007, worst-case bit stuffing, 3-bit interframe space included):
``55 + 10 n`` bits for an 11-bit id and ``80 + 10 n`` bits for a 29-bit id, n data bytes.

CAN FD (ISO 11898-1:2015), derived in ``docs_bus.md``; with A = 17 (11-bit id: SOF, id,
RRS, IDE, FDF, res, BRS) or A = 36 (29-bit id: SOF, base id, SRR, IDE, id ext., RRS, FDF,
res, BRS) arbitration-phase bits and D = 5 + 8 n data-phase bits (ESI, DLC, data):

* dynamic stuff bits over SOF..data: ``S = floor((A + D - 1) / 4)``, of which at most
  ``S_A = floor((A - 1) / 4)`` fall in the arbitration phase (counted at the slow rate);
* CRC field: 4-bit stuff count + CRC-17 (n <= 16) or CRC-21 (n > 16) + fixed stuff bits
  (one before the stuff count, then one after every 4 bits): 27 or 32 bits;
* CRC delimiter, ACK slot, ACK delimiter, EOF (7), IFS (3): 13 bits at the nominal rate.

``T = (A + S_A + 13) / f_nominal + (D + S - S_A + C) / f_data``. BRS and the CRC
delimiter straddle the rate switch and are counted at the nominal rate (upper bound).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
DEFAULT_WARN_ABOVE = 0.7


class BusOverloadError(ValueError):
    """The frame plan needs more than 100 % of the bus."""


class BusLoadWarning(UserWarning):
    """The frame plan loads the bus above the warning threshold."""


@dataclass(frozen=True)
class BusTiming:
    """Bit rates [bit/s]; ``data_bitrate`` is the CAN FD data phase (None: nominal)."""

    nominal_bitrate: float
    data_bitrate: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.nominal_bitrate) and 0 < self.nominal_bitrate <= 1e6):
            raise ValueError(
                f"nominal_bitrate must be in (0, 1e6] bit/s, got {self.nominal_bitrate}"
            )
        if self.data_bitrate is not None and not (
            math.isfinite(self.data_bitrate)
            and self.nominal_bitrate <= self.data_bitrate <= 20e6
        ):
            raise ValueError(
                f"data_bitrate must be in [nominal_bitrate, 20e6] bit/s, got {self.data_bitrate}"
            )


@dataclass(frozen=True)
class PlannedFrame:
    """One frame of the plan: payload size [bytes], rate [1/s], id and FD flags."""

    name: str
    data_bytes: int
    rate: float
    extended: bool = False
    fd: bool = False
    bitrate_switch: bool = False

    def __post_init__(self) -> None:
        allowed = FD_LENGTHS if self.fd else tuple(range(9))
        if self.data_bytes not in allowed:
            kind = "CAN FD" if self.fd else "classic CAN"
            raise ValueError(
                f"frame {self.name}: {kind} data length must be one of {allowed}, "
                f"got {self.data_bytes}"
            )
        if not (math.isfinite(self.rate) and self.rate >= 0):
            raise ValueError(f"frame {self.name}: rate must be finite and >= 0, got {self.rate}")
        if self.bitrate_switch and not self.fd:
            raise ValueError(f"frame {self.name}: bitrate switch needs a CAN FD frame")


@dataclass(frozen=True)
class FrameTiming:
    """Worst-case bits (nominal/data phase), time [s] and bus share of one planned frame."""

    frame: PlannedFrame
    nominal_bits: int
    data_bits: int
    time: float
    load: float


@dataclass(frozen=True)
class LoadReport:
    """Per-frame timings and the total bus load (1.0 = 100 %)."""

    timing: BusTiming
    frames: tuple[FrameTiming, ...]
    load: float

    @property
    def headroom(self) -> float:
        """Factor by which all rates could grow before the bus is full."""
        return math.inf if self.load == 0 else 1.0 / self.load

    def table(self) -> str:
        """Human-readable table."""
        lines = [f"{'frame':<20} {'bytes':>5} {'rate/Hz':>10} {'bits':>9} {'time/us':>9} "
                 f"{'load/%':>7}"]
        for ft in self.frames:
            f = ft.frame
            bits = f"{ft.nominal_bits}+{ft.data_bits}" if f.fd else str(ft.nominal_bits)
            lines.append(f"{f.name:<20} {f.data_bytes:>5} {f.rate:>10.1f} {bits:>9} "
                         f"{ft.time * 1e6:>9.2f} {ft.load * 100:>7.2f}")
        lines.append(f"{'total':<20} {'':>5} {'':>10} {'':>9} {'':>9} {self.load * 100:>7.2f}")
        return "\n".join(lines)


def classic_frame_bits(data_bytes: int, extended: bool = False) -> int:
    """Worst-case classic CAN frame length in bits, stuffing and IFS included."""
    return (80 if extended else 55) + 10 * data_bytes


def fd_frame_bits(data_bytes: int, extended: bool = False) -> tuple[int, int]:
    """Worst-case CAN FD frame length: (bits at nominal rate, bits at data rate)."""
    arb = 36 if extended else 17
    data = 5 + 8 * data_bytes
    stuff = (arb + data - 1) // 4
    stuff_arb = (arb - 1) // 4
    crc_len = 17 if data_bytes <= 16 else 21
    crc_field = 4 + crc_len + math.ceil((4 + crc_len) / 4)
    return arb + stuff_arb + 13, data + (stuff - stuff_arb) + crc_field


def frame_time(frame: PlannedFrame, timing: BusTiming) -> FrameTiming:
    """Worst-case duration of one frame on the wire."""
    if frame.fd:
        nominal_bits, data_bits = fd_frame_bits(frame.data_bytes, frame.extended)
        data_rate = timing.data_bitrate if (frame.bitrate_switch and timing.data_bitrate) \
            else timing.nominal_bitrate
        t = nominal_bits / timing.nominal_bitrate + data_bits / data_rate
    else:
        nominal_bits, data_bits = classic_frame_bits(frame.data_bytes, frame.extended), 0
        t = nominal_bits / timing.nominal_bitrate
    return FrameTiming(frame, nominal_bits, data_bits, t, t * frame.rate)


def bus_load(plan: Sequence[PlannedFrame], timing: BusTiming) -> LoadReport:
    """Load of the plan: sum of rate x worst-case frame time."""
    frames = tuple(frame_time(f, timing) for f in plan)
    return LoadReport(timing, frames, sum(ft.load for ft in frames))


def check_plan(
    plan: Sequence[PlannedFrame],
    timing: BusTiming,
    warn_above: float = DEFAULT_WARN_ABOVE,
) -> LoadReport:
    """Bus load of ``plan``; raise BusOverloadError above 100 %, warn above ``warn_above``."""
    report = bus_load(plan, timing)
    if report.load > 1.0:
        raise BusOverloadError(
            f"frame plan needs {report.load * 100:.1f} % of the bus at "
            f"{timing.nominal_bitrate:g}/{timing.data_bitrate or timing.nominal_bitrate:g} bit/s "
            f"(over 100 %): lower the rates or raise the bit rate\n{report.table()}"
        )
    if report.load > warn_above:
        warnings.warn(
            f"frame plan loads the bus to {report.load * 100:.1f} % "
            f"(above {warn_above * 100:.0f} %)",
            BusLoadWarning,
            stacklevel=2,
        )
    return report


def max_cycle_rate(frames_per_cycle: Sequence[PlannedFrame], timing: BusTiming) -> float:
    """Highest cycle rate [Hz] at which the frames of one cycle fit back to back (100 %)."""
    per_cycle = sum(frame_time(f, timing).time for f in frames_per_cycle)
    return math.inf if per_cycle == 0 else 1.0 / per_cycle


def contract_plan(sample_rate: float, status_rate: float | None = None) -> list[PlannedFrame]:
    """The rotor.dbc frame plan: measurement and command per sample, status frames periodic.

    ``status_rate`` overrides the DBC cycle time (GenMsgCycleTime) of both status frames.
    """
    from buscontract.spec import COMMAND, MEASUREMENT, Contract

    plan = []
    for spec in Contract.load().frames.values():
        if spec.name in (MEASUREMENT, COMMAND):
            rate = sample_rate
        elif status_rate is not None:
            rate = status_rate
        else:
            rate = 1.0 / spec.cycle_time if spec.cycle_time > 0 else 0.0
        plan.append(PlannedFrame(spec.name, spec.length, rate, spec.is_extended, spec.is_fd,
                                 spec.bitrate_switch))
    return plan


def check_contract(
    sample_rate: float,
    timing: BusTiming,
    status_rate: float | None = None,
    warn_above: float = DEFAULT_WARN_ABOVE,
) -> LoadReport:
    """Feasibility check of the rotor.dbc plan at ``sample_rate`` (for the co-simulation)."""
    return check_plan(contract_plan(sample_rate, status_rate), timing, warn_above)


def build_parser(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the wire-time options to ``parser``."""
    parser.add_argument("--bitrate", type=float, default=1e6,
                        help="nominal (arbitration) bit rate in bit/s (default 1e6)")
    parser.add_argument("--data-bitrate", type=float, default=5e6,
                        help="CAN FD data-phase bit rate in bit/s (default 5e6)")
    parser.add_argument("--sample-rate", type=float, required=True,
                        help="control loop rate in Hz (one measurement + one command each)")
    parser.add_argument("--status-rate", type=float, default=None,
                        help="rate of each status frame in Hz (default: DBC cycle time)")
    parser.add_argument("--warn-above", type=float, default=DEFAULT_WARN_ABOVE,
                        help="warn above this load fraction (default 0.7)")
    parser.add_argument("--json", action="store_true", help="print the plan and its load as JSON")
    reject_extra_arguments(parser)
    return parser


def reject_extra_arguments(parser: argparse.ArgumentParser) -> None:
    """Unknown arguments are reported with this command's usage, not the top-level one."""
    parse = parser.parse_known_args

    def parse_known_args(args=None, namespace=None):  # type: ignore[no-untyped-def]
        ns, extra = parse(args, namespace)
        if extra:
            parser.error(f"unrecognized arguments: {' '.join(extra)}")
        return ns, extra

    parser.parse_known_args = parse_known_args  # type: ignore[method-assign]


def report_dict(report: LoadReport, max_rate_hz: float, warn_above: float) -> dict:
    """JSON view of a load report (times in s, load as a fraction)."""
    return {
        "nominal_bitrate": report.timing.nominal_bitrate,
        "data_bitrate": report.timing.data_bitrate,
        "frames": [{"name": ft.frame.name, "bytes": ft.frame.data_bytes, "rate_hz": ft.frame.rate,
                    "fd": ft.frame.fd, "nominal_bits": ft.nominal_bits, "data_bits": ft.data_bits,
                    "time_s": ft.time, "load": ft.load} for ft in report.frames],
        "load": report.load,
        "feasible": report.load <= 1.0,
        "warning": report.load > warn_above,
        "max_control_rate_hz": max_rate_hz,
    }


def run(args: argparse.Namespace) -> int:
    """Print the load table; exit 0 if feasible, 1 if overloaded, 2 on bad input."""
    if not (math.isfinite(args.sample_rate) and 0 < args.sample_rate <= 1e6):
        print(f"error: --sample-rate must be in (0, 1e6] Hz, got {args.sample_rate}",
              file=sys.stderr)
        return 2
    if args.status_rate is not None and not (0 <= args.status_rate <= 1e4):
        print(f"error: --status-rate must be in [0, 1e4] Hz, got {args.status_rate}",
              file=sys.stderr)
        return 2
    if not 0 < args.warn_above <= 1:
        print(f"error: --warn-above must be in (0, 1], got {args.warn_above}", file=sys.stderr)
        return 2
    try:
        timing = BusTiming(args.bitrate, args.data_bitrate)
    except ValueError as exc:
        print(f"error: {exc}".replace("nominal_bitrate", "--bitrate")
              .replace("data_bitrate", "--data-bitrate"), file=sys.stderr)
        return 2
    plan = contract_plan(args.sample_rate, args.status_rate)
    report = bus_load(plan, timing)
    cycle = [f for f in plan if f.rate == args.sample_rate]
    max_rate = max_cycle_rate(cycle, timing)
    if getattr(args, "json", False):
        print(json.dumps(report_dict(report, max_rate, args.warn_above), indent=2))
        return 1 if report.load > 1.0 else 0
    print(report.table())
    print(f"max control rate at 100 % load (measurement + command only): {max_rate:.1f} Hz")
    if report.load > 1.0:
        print(f"error: infeasible, bus load {report.load * 100:.1f} % > 100 %", file=sys.stderr)
        return 1
    if report.load > args.warn_above:
        print(f"warning: bus load {report.load * 100:.1f} % above "
              f"{args.warn_above * 100:.0f} %", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m buscontract.wiretime --sample-rate HZ [--bitrate B --data-bitrate D]``."""
    parser = build_parser(argparse.ArgumentParser(
        prog="python -m buscontract.wiretime",
        description="Worst-case CAN wire time and bus load of the rotor-cosim frame plan."))
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
