"""CAN wire-time check: frame lengths, bus load, feasibility errors and warnings."""

from __future__ import annotations

import itertools
import warnings

import pytest

from buscontract import wiretime
from buscontract.wiretime import (
    BusLoadWarning,
    BusOverloadError,
    BusTiming,
    PlannedFrame,
    bus_load,
    check_contract,
    check_plan,
    classic_frame_bits,
    fd_frame_bits,
    max_cycle_rate,
)


def test_two_classic_8_byte_frames_at_1_mbit_allow_3704_hz() -> None:
    """Oracle: the issue — 1e6 / (2 * 135) = 3703.7 Hz."""
    f = PlannedFrame("x", 8, 0.0)
    assert max_cycle_rate([f, f], BusTiming(1e6)) == pytest.approx(3703.7037, rel=1e-6)


@pytest.mark.parametrize("n", range(9))
def test_classic_bits_match_davis_worst_case(n: int) -> None:
    """Oracle: Davis et al. — 8n + 47 + floor((34 + 8n - 1)/4) <= 55 + 10n, equal at n = 8."""
    exact = 8 * n + 47 + (34 + 8 * n - 1) // 4
    assert exact <= classic_frame_bits(n) == 55 + 10 * n
    assert classic_frame_bits(n, extended=True) == 80 + 10 * n
    assert classic_frame_bits(8) == 135


def _stuff_bits(bits: tuple[int, ...]) -> int:
    """Count CAN stuff bits (one after every 5 equal bits, stuff bits count in runs)."""
    count, run, last = 0, 0, None
    for b in bits:
        run = run + 1 if b == last else 1
        last = b
        if run == 5:
            count += 1
            last, run = 1 - b, 1
    return count


@pytest.mark.parametrize("n_bits", [5, 9, 12, 14])
def test_worst_case_dynamic_stuffing_formula_by_brute_force(n_bits: int) -> None:
    """Oracle: exhaustive enumeration — max stuff bits over all patterns = floor((N-1)/4)."""
    worst = max(_stuff_bits(p) for p in itertools.product((0, 1), repeat=n_bits))
    assert worst == (n_bits - 1) // 4


def test_fd_bits_by_field_for_8_and_64_bytes() -> None:
    """Oracle: hand count of ISO CAN FD fields (SOF..BRS 17, ESI+DLC 5, SBC 4, CRC, FSB, tail 13)."""
    # 8 bytes: dynamic part 17 + 5 + 64 = 86 bits -> 21 stuff bits, 4 of them in 17 arb bits;
    # CRC-17 field 4 + 17 + 6 fixed stuff bits = 27; tail 13.
    assert fd_frame_bits(8) == (17 + 4 + 13, 69 + 17 + 27)
    # 64 bytes: 17 + 517 = 534 -> 133 stuff bits; CRC-21 field 4 + 21 + 7 = 32.
    assert fd_frame_bits(64) == (34, 517 + 129 + 32)
    # 29-bit id: 36 arbitration bits, 8 stuff bits there.
    assert fd_frame_bits(0, extended=True) == (36 + 8 + 13, 5 + (41 - 1) // 4 - 8 + 27)


def test_fd_frame_time_uses_both_bit_rates() -> None:
    """Oracle: T = 34 bits / 1 Mbit/s + 678 bits / 5 Mbit/s = 169.6 us for 64 bytes."""
    f = PlannedFrame("big", 64, 1.0, fd=True, bitrate_switch=True)
    t = wiretime.frame_time(f, BusTiming(1e6, 5e6)).time
    assert t == pytest.approx(34e-6 + 678 / 5e6, rel=1e-12)
    slow = wiretime.frame_time(PlannedFrame("big", 64, 1.0, fd=True), BusTiming(1e6, 5e6)).time
    assert slow == pytest.approx(712e-6, rel=1e-12)


def test_overload_raises_and_high_load_warns() -> None:
    """Oracle: load = rate * 135 us; 8000 Hz -> 108 % (error), 6000 Hz -> 81 % (warning)."""
    timing = BusTiming(1e6)
    with pytest.raises(BusOverloadError, match="108.0 %"):
        check_plan([PlannedFrame("m", 8, 8000.0)], timing)
    with pytest.warns(BusLoadWarning, match="81.0 %"):
        report = check_plan([PlannedFrame("m", 8, 6000.0)], timing)
    assert report.load == pytest.approx(0.81)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert check_plan([PlannedFrame("m", 8, 1000.0)], timing).load == pytest.approx(0.135)


def test_contract_plan_at_5_khz() -> None:
    """Oracle: hand count of the ISO 11898-1 fields (docs/bus.md) — a 20-byte FD frame is 34 bits
    at 1 Mbit/s + 238 at 5 Mbit/s = 81.6 us, a 16-byte one 72.6 us, a 64-byte one 169.6 us; so
    2 x 81.6 us x 5000 Hz + status frames (72.6 us + 169.6 us at 10 Hz) = 81.84 %."""
    with pytest.warns(BusLoadWarning):
        report = check_contract(5000.0, BusTiming(1e6, 5e6))
    assert report.load == pytest.approx(2 * 81.6e-6 * 5000 + 10 * (72.6e-6 + 169.6e-6))
    assert bus_load(wiretime.contract_plan(1000.0), BusTiming(1e6, 5e6)).load < 0.7
    with pytest.raises(BusOverloadError):
        check_contract(5000.0, BusTiming(1e6))  # no bit-rate switch: 136 % per frame type


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"name": "a", "data_bytes": 9, "rate": 1.0}, "classic CAN data length"),
     ({"name": "a", "data_bytes": 13, "rate": 1.0, "fd": True}, "CAN FD data length"),
     ({"name": "a", "data_bytes": 8, "rate": -1.0}, "rate"),
     ({"name": "a", "data_bytes": 8, "rate": 1.0, "bitrate_switch": True}, "needs a CAN FD")],
)
def test_invalid_frames_rejected(kwargs: dict, match: str) -> None:
    """Oracle: CAN/CAN FD length rules (0-8; FD 12, 16, 20, 24, 32, 48, 64)."""
    with pytest.raises(ValueError, match=match):
        PlannedFrame(**kwargs)


def test_cli_exit_codes(capsys: pytest.CaptureFixture[str]) -> None:
    """Oracle: CLI contract — 0 feasible, 1 infeasible, 2 bad input with the parameter named."""
    assert wiretime.main(["--sample-rate", "1000"]) == 0
    assert "max control rate" in capsys.readouterr().out
    assert wiretime.main(["--sample-rate", "5000", "--data-bitrate", "1e6"]) == 1
    assert "infeasible" in capsys.readouterr().err
    assert wiretime.main(["--sample-rate", "-3"]) == 2
    assert "--sample-rate must be in" in capsys.readouterr().err
    assert wiretime.main(["--sample-rate", "10", "--bitrate", "2e6"]) == 2
    assert "--bitrate must be in" in capsys.readouterr().err


def test_wiretime_json_matches_the_table_and_unknown_options_show_its_usage(capsys) -> None:  # noqa: ANN001
    """Oracle: the same report two ways — --json carries the figures the table prints; an
    unknown option is refused with the wiretime usage (exit 2), not the top-level one."""
    import json

    assert wiretime.main(["--sample-rate", "5000", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    report = bus_load(wiretime.contract_plan(5000.0), BusTiming(1e6, 5e6))
    assert data["load"] == pytest.approx(report.load) and data["warning"] and data["feasible"]
    assert [f["name"] for f in data["frames"]] == [ft.frame.name for ft in report.frames]
    assert data["frames"][0]["time_s"] == pytest.approx(81.6e-6)
    with pytest.raises(SystemExit) as exc:
        wiretime.main(["--sample-rate", "5000", "--jsn"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "usage: python -m buscontract.wiretime" in err and "unrecognized arguments: --jsn" in err
