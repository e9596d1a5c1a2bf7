"""Pack and unpack the contract's frames with integer shifts, from their DBC signal layout.

cantools is the reference codec of the DBC, but its general machinery (per-signal objects, bit-order
tables, choice lookups) costs 6-9 us per 16-byte frame, on the critical path of every lock-step cycle.
The contract's signals are all little-endian (Intel) integers with a linear scaling, so a frame is
one little-endian integer of ``8 * length`` bits, and each signal is ``(word >> start) & mask``,
two's complement when signed, times scale plus offset. The tests hold this module to cantools'
``encode(strict=False)`` and ``decode(decode_choices=False)`` bit for bit.
"""

from __future__ import annotations

from cantools.database.can.message import Message as DbcMessage


class FrameLayout:
    """The bit layout of one DBC message; raises ValueError for layouts it does not cover."""

    def __init__(self, message: DbcMessage) -> None:
        plan = []
        for s in message.signals:
            if s.byte_order != "little_endian" or s.is_float or s.is_multiplexer or s.multiplexer_ids:
                raise ValueError(f"{message.name}.{s.name}: only little-endian, integer, non-multiplexed "
                                 "signals are supported")
            scale, offset = float(s.scale), float(s.offset)
            # (name, start, mask, sign bit or 0, scale, offset, identity) for the loops below
            plan.append((s.name, s.start, (1 << s.length) - 1, (1 << (s.length - 1)) if s.is_signed else 0,
                         scale, offset, scale == 1 and offset == 0))
        self.name = message.name
        self.length = message.length
        self._plan = tuple(plan)

    def pack(self, values: dict[str, float]) -> bytearray:
        """Encode scaled values (every signal named) like cantools ``encode(strict=False)``.

        A value whose raw integer does not fit its bits raises OverflowError, as in cantools.
        """
        word = 0
        for name, start, mask, sign, scale, offset, identity in self._plan:
            v = values[name]
            raw = round(v) if identity else round((v - offset) / scale)
            if not (-sign if sign else 0) <= raw <= (sign - 1 if sign else mask):
                raise OverflowError(f"{self.name}.{name} = {v!r} needs raw value {raw}, outside "
                                    f"[{-sign if sign else 0}, {sign - 1 if sign else mask}]")
            word |= (raw & mask) << start
        return bytearray(word.to_bytes(self.length, "little"))

    def unpack(self, data: bytes | bytearray) -> dict[str, float]:
        """Decode a payload of ``length`` bytes like cantools ``decode(decode_choices=False)``."""
        word = int.from_bytes(data, "little")
        out: dict[str, float] = {}
        for name, start, mask, sign, scale, offset, identity in self._plan:
            raw = (word >> start) & mask
            if sign and raw & sign:
                raw -= mask + 1
            out[name] = raw if identity else raw * scale + offset
        return out
