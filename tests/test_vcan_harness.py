"""The `make test-vcan` comparison of candump against a run's /can log, on synthetic captures."""

from __future__ import annotations

import sys

import pytest
from _bus_fixtures import REPO

from buscontract.codec import Codec
from buscontract.endpoint import Endpoint
from buscontract.messages import Command, Measurement
from buscontract.spec import CONTROLLER_NODE, PLANT_NODE

sys.path.insert(0, str(REPO))
from tools.vcan.canlog import Frame, compare, parse_candump  # noqa: E402

CODEC = Codec()
DBC = REPO / "buscontract" / "rotor.dbc"


def candump_line(f: Frame) -> str:
    """What `candump -L` prints for a frame (the format documented in can-utils' lib.c)."""
    body = f"{f.arbitration_id:03X}##{1 if f.brs else 0}{f.data.hex().upper()}" if f.is_fd \
        else f"{f.arbitration_id:03X}#{f.data.hex().upper()}"
    return f"(1797248801.993265) vcan0 {body}"


def pair_traffic(session: int, n: int) -> list[Frame]:
    plant = Endpoint(None, PLANT_NODE, CODEC, session=session)
    ctrl = Endpoint(None, CONTROLLER_NODE, CODEC, session=session)
    out = []
    for k in range(n):
        for msg in (plant.encode(Measurement(k, (1e-5 * k, -2e-6), 150.0)),
                    ctrl.encode(Command(k, (-0.5 * k, 0.25), (False, k % 2 == 0)))):
            out.append(Frame(msg.arbitration_id, msg.is_fd, bytes(msg.data), msg.bitrate_switch))
    return out


def test_candump_lines_parse_to_the_frames_they_print() -> None:
    """Oracle: round trip through the candump -L text format (FD with flags nibble, classic)."""
    frames = pair_traffic(0x1111, 3) + [Frame(0x7FF, False, b"\x01\x02", None)]
    parsed = parse_candump("\n".join(candump_line(f) for f in frames) + "\n")
    def key(f: Frame) -> tuple:
        return (f.arbitration_id, f.is_fd, f.data)

    assert [key(p) for p in parsed] == [key(f) for f in frames]
    assert all(p.brs for p in parsed if p.is_fd)
    with pytest.raises(ValueError, match="line 1 is not a frame"):
        parse_candump("interface vcan0 up")


def test_compare_finds_equal_captures_and_each_kind_of_difference() -> None:
    """Oracle: constructed captures — the MCAP holds one pair's frames; candump holds them plus a
    foreign pair's, interleaved. Filtered by session they are equal; a flipped byte, a missing frame
    and a frame without BRS are each reported."""
    ours, theirs = pair_traffic(0x2222, 5), pair_traffic(0x3333, 5)
    wire = [f for pair in zip(ours, theirs, strict=True) for f in pair]
    assert compare(wire, ours, DBC, session=0x2222) == []
    assert compare(wire, ours, DBC)  # unfiltered, the foreign pair's frames are extra
    damaged = list(ours)
    data = bytearray(damaged[3].data)
    data[7] ^= 0x10
    damaged[3] = Frame(damaged[3].arbitration_id, True, bytes(data))
    problems = compare(wire, damaged, DBC, session=0x2222)
    assert len(problems) == 1 and "id 0x110 frame 1" in problems[0]
    assert "5 frames in candump, 4 in the MCAP" in compare(wire, ours[1:], DBC, session=0x2222)[0]
    slow = [Frame(f.arbitration_id, f.is_fd, f.data, False) for f in ours]
    assert any("without bit-rate switch" in p for p in compare(slow, ours, DBC, session=0x2222))
