"""Compare what candump saw on a CAN interface with a run's MCAP ``/can`` channel, via the DBC.

``candump -L`` prints one frame per line: ``(1700000000.123456) vcan0 100##1<hex>`` for a CAN FD
frame (``##`` then one flags nibble: 1 = bit-rate switch) or ``100#<hex>`` for a classic one.
Each frame is decoded with cantools against ``buscontract/rotor.dbc``; the two captures must hold
the same frames in the same order per arbitration id (each id has one sender, so the wire order
of one id is the order both the sender and candump see).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Frame:
    """One CAN frame as captured: id, FD flag, bit-rate switch (None: not recorded), payload."""

    arbitration_id: int
    is_fd: bool
    data: bytes
    brs: bool | None = None


def parse_candump(text: str) -> list[Frame]:
    """Frames of ``candump -L`` output (lines that are not frames raise ValueError)."""
    frames = []
    for number, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line:
            continue
        try:
            _, _, body = line.split(maxsplit=2)
            if "##" in body:
                ident, rest = body.split("##", 1)
                flags, payload = int(rest[0], 16), rest[1:]
                frames.append(Frame(int(ident, 16), True, bytes.fromhex(payload), bool(flags & 1)))
            else:
                ident, payload = body.split("#", 1)
                frames.append(Frame(int(ident, 16), False, bytes.fromhex(payload)))
        except (ValueError, IndexError):
            raise ValueError(f"candump line {number} is not a frame: {line!r}") from None
    return frames


def mcap_frames(path: str | Path) -> list[Frame]:
    """The ``/can`` channel of a run log, in file order."""
    from cosim.log.reader import read_messages

    return [Frame(int(m.data["id"]), bool(m.data["is_fd"]), bytes(m.data["data"]))
            for m in read_messages(path, ["/can"])]


def decode_all(frames: list[Frame], dbc_path: str | Path) -> list[tuple[int, dict]]:
    """(id, signals) per frame, decoded by cantools against the DBC; raises on an unknown frame."""
    import cantools

    db = cantools.database.load_file(str(dbc_path))
    return [(f.arbitration_id, db.decode_message(f.arbitration_id, f.data, decode_choices=False))
            for f in frames]


def session_of(signals: dict) -> int | None:
    """The session id a decoded contract frame carries (its ``...Session`` signal)."""
    return next((int(v) for k, v in signals.items() if k.endswith("Session")), None)


def compare(candump: list[Frame], logged: list[Frame], dbc_path: str | Path,
            session: int | None = None) -> list[str]:
    """Differences between the two captures (empty list: frame for frame the same).

    Both are decoded with cantools (every frame must decode); per arbitration id the decoded
    sequences and raw payloads must be equal, and every candump FD frame must carry the DBC's BRS.
    ``session``: compare only the frames of that master-controller pair (other pairs may share
    the interface); the MCAP then also holds only those, or the difference is reported.
    """
    problems = []
    by_id: dict[str, dict[int, list]] = {"candump": defaultdict(list), "mcap": defaultdict(list)}
    for name, frames in (("candump", candump), ("mcap", logged)):
        for f, (ident, signals) in zip(frames, decode_all(frames, dbc_path), strict=True):
            if session is not None and session_of(signals) != session:
                continue
            by_id[name][ident].append((f.is_fd, f.data, signals))
    ids = sorted(set(by_id["candump"]) | set(by_id["mcap"]))
    for ident in ids:
        a, b = by_id["candump"].get(ident, []), by_id["mcap"].get(ident, [])
        if len(a) != len(b):
            problems.append(f"id 0x{ident:X}: {len(a)} frames in candump, {len(b)} in the MCAP")
            continue
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            if x != y:
                problems.append(f"id 0x{ident:X} frame {i}: candump {x[1].hex()} != MCAP {y[1].hex()}")
                break
    no_brs = [f for f in candump if f.is_fd and f.brs is False]
    if no_brs:
        problems.append(f"{len(no_brs)} CAN FD frames without bit-rate switch (the DBC asks for BRS)")
    return problems
