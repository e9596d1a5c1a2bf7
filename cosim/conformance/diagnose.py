"""Why a frame of the controller was dropped, said so that it points at the cause.

A frame that fails E2E shows the CRC computed against the one received and which bytes profile 5 covers,
and names the mistake when the received CRC is a known wrong variant (the data id high byte first, the
data id left out, the CRC stored high byte first, another frame's data id); a repeated counter, a wrong
length, an unknown id and a foreign session (0: the controller sends as unbound) are named likewise.
"""

from __future__ import annotations

from binascii import crc_hqx

import can

from buscontract.codec import Codec
from buscontract.e2e import profile5_crc
from buscontract.spec import COMMAND, CONTROLLER_STATUS, FrameSpec


def _crc(data: bytes, start: int, tail: bytes, init: int = 0xFFFF) -> int:
    return crc_hqx(tail, crc_hqx(bytes(data[start:]), init))


def crc_variants(data: bytes, spec: FrameSpec, codec: Codec) -> dict[str, int]:
    """Known wrong ways to compute the profile 5 CRC of ``data``, by description."""
    did = spec.data_id
    lo, hi = did & 0xFF, did >> 8
    right = profile5_crc(data, did)
    out = {
        f"the CRC with the data id high byte first ({hi:02x} {lo:02x})": _crc(data, 2, bytes((hi, lo))),
        "the CRC without the data id": _crc(data, 2, b""),
        "the right CRC stored high byte first (bytes 0-1 swapped)": ((right & 0xFF) << 8) | (right >> 8),
        "the CRC over bytes 3.. (the counter left out)": _crc(data, 3, bytes((lo, hi))),
        "the CRC with initial value 0 (CRC-16/XMODEM instead of CCITT-FALSE)": _crc(data, 2, bytes((lo, hi)), 0),
    }
    for other in codec.contract.frames.values():
        if other.data_id != did:
            out[f"the CRC with {other.name}'s data id 0x{other.data_id:04X}"] = profile5_crc(data, other.data_id)
    return out


def crc_diagnosis(data: bytes, spec: FrameSpec, codec: Codec) -> str:
    """One line: received against computed CRC, the covered bytes, and the known mistake it matches."""
    received = data[0] | (data[1] << 8)
    computed = profile5_crc(data, spec.data_id)
    did = spec.data_id
    text = (f"E2E CRC wrong: received 0x{received:04X}, computed 0x{computed:04X} (CRC-16/CCITT-FALSE over "
            f"bytes 2..{len(data) - 1}, then the data id 0x{did:04X} as {did & 0xFF:02x} {did >> 8:02x}, low byte "
            "first)")
    match = next((what for what, crc in crc_variants(data, spec, codec).items() if crc == received), None)
    return text + (f"; the received value is {match}" if match else "")


def session_of(data: bytes, spec: FrameSpec, codec: Codec) -> int | None:
    """The session field of a frame of the right length, whatever its CRC (None if it has the wrong length)."""
    if len(data) != spec.length:
        return None
    return int(codec._layouts[spec.name].unpack(data)[spec.session_signal])  # noqa: SLF001 (no CRC check wanted)


def sample_index_of(data: bytes, codec: Codec) -> int | None:
    """SampleIndexEcho of an ActuatorCommand-sized frame, whatever its CRC."""
    spec = codec.command
    if len(data) != spec.length:
        return None
    return int(codec._layouts[spec.name].unpack(data)["SampleIndexEcho"])  # noqa: SLF001


def explain(msg: can.Message, reason: str, codec: Codec, session: int) -> str:
    """Why the checker's receive checks dropped ``msg`` (a controller frame), in one line."""
    data = bytes(msg.data)
    spec = None if msg.is_extended_id else codec.spec_for_id(msg.arbitration_id)
    name = spec.name if spec is not None else f"frame 0x{msg.arbitration_id:X}"
    if reason == "format":
        if msg.is_remote_frame or msg.is_error_frame:
            return f"{name}: a {'remote' if msg.is_remote_frame else 'error'} frame"
        if not msg.is_fd:
            return f"{name}: a classic CAN frame (the contract's frames are CAN FD)"
        return f"{name}: an enum value the DBC does not define"
    if reason == "unknown_id" or spec is None:
        kind = "an extended" if msg.is_extended_id else "a standard"
        return f"{kind} id 0x{msg.arbitration_id:X}, not a frame of the contract"
    if reason == "dlc":
        return f"{name} of {len(data)} bytes (the DBC's has {spec.length})"
    if reason == "crc":
        return f"{name}: {crc_diagnosis(data, spec, codec)}"
    if reason == "counter":
        return (f"{name}: E2E counter 0x{data[2]:02X} repeats the previous frame's (a sender adds 1 for every "
                "frame of an id)")
    if reason == "foreign":
        theirs = session_of(data, spec, codec)
        if theirs == 0 and spec.name in (COMMAND, CONTROLLER_STATUS):
            return (f"{name} with {spec.session_signal} 0x0000: the controller sends as unbound (session 0), not "
                    f"with the session it is bound to (0x{session:04X})")
        return f"{name} of session 0x{theirs or 0:04X}, not this check's 0x{session:04X}"
    if reason == "ignored":
        return f"{name} of this session from another node of the master's kind"
    return f"{name}: {reason}"


def summarize_drops(drops: list, codec: Codec, session: int, limit: int = 3) -> list[str]:
    """Distinct explanations of dropped frames (:class:`~cosim.conformance.trace.Received`), most frequent first,
    each with its count and the first such frame's numbers (at most ``limit`` lines)."""
    groups: dict[str, list[str]] = {}
    for r in drops:
        text = explain(r.msg, r.reason, codec, session)
        groups.setdefault(_generic(text), []).append(text)
    rows = sorted(groups.values(), key=len, reverse=True)
    return [f"{len(g)} x {g[0]}" for g in rows[:limit]]


def _generic(text: str) -> str:
    """An explanation without its frame-specific numbers, to group alike drops."""
    head, _, _ = text.partition(": received 0x")
    if "E2E CRC wrong" in text:
        _, _, tail = text.partition("; the received value is ")
        return head + "|" + tail
    if "E2E counter 0x" in text:
        return text.split(": E2E counter")[0] + ": counter"
    return text
