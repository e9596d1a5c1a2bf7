"""The shift-and-mask frame packer against cantools, the DBC's reference codec."""

from __future__ import annotations

import random

import pytest

from buscontract.bitlayout import FrameLayout
from buscontract.spec import Contract

CONTRACT = Contract.load()


def _random_values(message, rng: random.Random) -> dict[str, float]:
    """Scaled values anywhere in each signal's raw range, including both ends and zero."""
    out = {}
    for s in message.signals:
        lo = -(1 << (s.length - 1)) if s.is_signed else 0
        hi = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
        raw = rng.choice((lo, hi, 0, rng.randint(lo, hi), rng.randint(lo, hi)))
        frac = rng.choice((0.0, 0.3, -0.3, 0.49)) if raw not in (lo, hi) else 0.0
        out[s.name] = (raw + frac) * s.scale + s.offset
        if s.scale == 1 and s.offset == 0:
            out[s.name] = raw
    return out


@pytest.mark.parametrize("name", sorted(CONTRACT.frames))
def test_pack_and_unpack_equal_cantools_bit_for_bit(name: str) -> None:
    """Oracle: cantools encode(strict=False) and decode(decode_choices=False) on 2000 random frames."""
    message = CONTRACT.frames[name].message
    layout = FrameLayout(message)
    rng = random.Random(name)
    for _ in range(2000):
        values = _random_values(message, rng)
        packed = layout.pack(values)
        assert bytes(packed) == bytes(message.encode(values, strict=False)), values
        reference = message.decode(packed, decode_choices=False)
        mine = layout.unpack(packed)
        assert mine.keys() == reference.keys()
        for k, v in reference.items():
            assert mine[k] == v, (k, mine[k], v)
        data = bytes(rng.getrandbits(8) for _ in range(message.length))
        assert layout.unpack(data) == message.decode(data, decode_choices=False)


@pytest.mark.parametrize(("signal", "value"), [("UyfBearing1", 1.0), ("UyfBearing2", -0.0014),
                                               ("SampleIndex", 1 << 32), ("ShaftSpeed", -1.0)])
def test_values_that_do_not_fit_their_bits_raise_like_cantools(signal: str, value: float) -> None:
    """Oracle: cantools encode(strict=False) raises for a raw value outside the signal's bits."""
    message = CONTRACT.frames["PlantMeasurement"].message
    values = {s.name: 0 for s in message.signals} | {signal: value}
    with pytest.raises(Exception):  # noqa: B017, PT011 - cantools' own exception type varies by signal kind
        message.encode(values, strict=False)
    with pytest.raises(OverflowError, match=signal):
        FrameLayout(message).pack(values)


def test_refuses_layouts_it_does_not_cover() -> None:
    """A big-endian signal is not packed silently wrong: the layout refuses it with a reason."""
    import cantools

    db = cantools.database.load_string(
        'VERSION ""\nBU_: A\nBO_ 1 M: 8 A\n SG_ S : 7|16@0+ (1,0) [0|65535] "" A\n', database_format="dbc")
    with pytest.raises(ValueError, match="little-endian"):
        FrameLayout(db.get_message_by_name("M"))
