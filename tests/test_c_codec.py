"""The generated C codec and the C E2E profile 5 against the Python codec, bit for bit.

Oracles: buscontract.codec.Codec (held to cantools' encode/decode by test_buscontract_bitlayout) for
the payload bytes and the decoded values, cantools' ``compute_profile5_crc`` for the CRC, and
buscontract.e2e.CounterMonitor for the counter rules. The C side is built with gcc into a shared
library (tests/c_codec_harness.c) and called through ctypes on random frames.
"""

from __future__ import annotations

import ctypes
import math
import struct

import can
import numpy as np
import pytest
from cantools.autosar.end_to_end import compute_profile5_crc

from buscontract import e2e
from buscontract.c import generate
from buscontract.codec import Codec, FrameRejected, SignalRangeError
from buscontract.messages import (
    Command,
    ControllerMode,
    ControllerState,
    ControllerStatus,
    Measurement,
    PlantState,
    PlantStatus,
)
from tests._c_build import build_codec_library, have_gcc

pytestmark = pytest.mark.skipif(not have_gcc(), reason="needs gcc and make")

N_RANDOM = 1000
U8P = ctypes.POINTER(ctypes.c_uint8)
STATUS_FIELDS = ("frames_received", "frames_sent", "rejected_dlc", "rejected_id", "rejected_crc",
                 "rejected_counter", "rejected_format", "lost_frames", "deadline_misses", "watchdog_trips",
                 "last_sample_index", "frames_ignored", "control_samples")
REJECT_NAMES = (None, "dlc", "unknown_id", "crc", "counter", "format")  # enum rotor_reject


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    so = ctypes.CDLL(str(build_codec_library(tmp_path_factory.mktemp("ccodec"))))
    d, u32, i = ctypes.c_double, ctypes.c_uint32, ctypes.c_int
    u8, u16 = ctypes.c_uint8, ctypes.c_uint16
    so.h_encode_measurement.argtypes = [u32, d, d, d, u16, u8, U8P]
    so.h_encode_command.argtypes = [u32, d, d, i, i, i, u16, u8, U8P]
    so.h_encode_plant_status.argtypes = [i, d, u32, u16, u8, i, u8, U8P]
    so.h_encode_controller_status.argtypes = [i, i, ctypes.POINTER(u32), d, d, u16, u8, u8, U8P]
    so.h_validate.argtypes = [u32, i, i, i, U8P, ctypes.c_uint8, ctypes.POINTER(i)]
    so.e2e_p5_crc.argtypes = [U8P, ctypes.c_size_t, ctypes.c_uint16]
    so.e2e_p5_crc.restype = ctypes.c_uint16
    return so


@pytest.fixture(scope="module")
def codec():
    return Codec()


def _buf(n: int = 64):
    return (ctypes.c_uint8 * n)()


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def _ties(rng, scale: float, lo: float, hi: float, n: int) -> np.ndarray:
    """Values at half a raw step, where round-half-even and round-half-away differ."""
    raw = rng.integers(int(lo / scale), int(hi / scale), n)
    return (raw + 0.5) * scale


def test_generated_codec_follows_the_dbc():
    """The committed rotor_dbc.[ch] and rotor_contract.h are what the DBC generates today."""
    assert generate.main(["--check"]) == 0


def test_e2e_crc_equals_cantools_profile5(lib):
    rng = np.random.default_rng(5)
    for _ in range(400):
        n = int(rng.integers(4, 65))
        payload = bytes(rng.integers(0, 256, n, dtype=np.uint8))
        data_id = int(rng.integers(0, 65536))
        arr = (ctypes.c_uint8 * n).from_buffer_copy(payload)
        assert lib.e2e_p5_crc(arr, n, data_id) == compute_profile5_crc(payload, data_id)


def test_counter_monitor_equals_python(lib):
    rng = np.random.default_rng(6)
    counters = rng.choice([0, 1, 1, 1, 2, 5, 255], 3000).cumsum() % 256  # successors, repeats, gaps, wraps
    out = (ctypes.c_int * len(counters))()
    lib.h_monitor((ctypes.c_uint8 * len(counters))(*counters.tolist()), len(counters), out)
    mon = e2e.CounterMonitor()
    assert list(out) == [mon.check(int(c)) for c in counters]


def test_measurement_bit_for_bit(lib, codec):
    rng = np.random.default_rng(1)
    lim, scale = 1.34217727e-3, 1e-11
    u = np.concatenate([rng.uniform(-lim, lim, (N_RANDOM, 2)),
                        _ties(rng, scale, -lim, lim, 2 * N_RANDOM).reshape(-1, 2),
                        [[lim, -1.34217728e-3], [0.0, -0.0]]])
    speed = rng.uniform(0, 3276.75, len(u))
    speed[: N_RANDOM // 2] = _ties(rng, 0.05, 0, 3276.7, N_RANDOM // 2)
    index = rng.integers(0, 2**32, len(u))
    session = rng.integers(0, 2**16, len(u))
    out, idx, vals, sess = _buf(), ctypes.c_uint32(), (ctypes.c_double * 3)(), ctypes.c_uint16()
    for k in range(len(u)):
        m = Measurement(int(index[k]), (float(u[k, 0]), float(u[k, 1])), float(speed[k]), int(session[k]))
        expected = codec.encode_measurement(m, k & 0xFF)
        assert lib.h_encode_measurement(m.sample_index, *m.u_yf, m.shaft_speed, m.session, k & 0xFF, out) == 0
        assert bytes(out[:20]) == bytes(expected), m
        decoded = codec.decode(codec.measurement, expected)
        assert lib.h_decode_measurement(out, ctypes.byref(idx), vals, ctypes.byref(sess)) == 0
        assert (idx.value, sess.value) == (decoded.sample_index, decoded.session)
        assert [_bits(v) for v in vals] == [_bits(v) for v in (*decoded.u_yf, decoded.shaft_speed)]


def test_command_bit_for_bit(lib, codec):
    rng = np.random.default_rng(2)
    lo, hi = -134.217728, 134.217727
    f = np.concatenate([rng.uniform(lo, hi, (N_RANDOM, 2)), _ties(rng, 1e-6, lo, hi, 2 * N_RANDOM).reshape(-1, 2),
                        [[hi, lo]]])
    flags = rng.integers(0, 2, (len(f), 3))
    index = rng.integers(0, 2**32, len(f))
    session = rng.integers(0, 2**16, len(f))
    out, idx, sess = _buf(), ctypes.c_uint32(), ctypes.c_uint16()
    force, fl = (ctypes.c_double * 2)(), (ctypes.c_int * 3)()
    for k in range(len(f)):
        c = Command(int(index[k]), (float(f[k, 0]), float(f[k, 1])), (bool(flags[k, 0]), bool(flags[k, 1])),
                    bool(flags[k, 2]), int(session[k]))
        expected = codec.encode_command(c, (3 * k) & 0xFF)
        assert lib.h_encode_command(c.sample_index, *c.force, *map(int, flags[k]), c.session, (3 * k) & 0xFF,
                                    out) == 0
        assert bytes(out[:20]) == bytes(expected), c
        decoded = codec.decode(codec.command, expected)
        lib.h_decode_command(out, ctypes.byref(idx), force, fl, ctypes.byref(sess))
        assert (idx.value, [_bits(v) for v in force], [bool(v) for v in fl], sess.value) == (
            decoded.sample_index, [_bits(v) for v in decoded.force], [*decoded.saturated, decoded.failsafe],
            decoded.session)


def test_status_frames_bit_for_bit(lib, codec):
    rng = np.random.default_rng(3)
    out = _buf()
    state, rate, idx = ctypes.c_int(), ctypes.c_double(), ctypes.c_uint32()
    svp = (ctypes.c_int * 3)()
    for k in range(N_RANDOM):
        s = PlantStatus(PlantState(int(rng.integers(0, 4))), float(rng.uniform(0, 4294967.295)),
                        int(rng.integers(0, 2**32)), int(rng.integers(0, 2**16)), int(rng.integers(0, 256)),
                        bool(rng.integers(0, 2)))
        expected = codec.encode_plant_status(s, k & 0xFF)
        assert lib.h_encode_plant_status(int(s.state), s.sample_rate, s.sample_index, s.session,
                                         s.contract_version, int(s.pair_request), k & 0xFF, out) == 0
        assert bytes(out[:16]) == bytes(expected), s
        lib.h_decode_plant_status(out, ctypes.byref(state), ctypes.byref(rate), ctypes.byref(idx), svp)
        d = codec.decode(codec.plant_status, expected)
        assert (state.value, _bits(rate.value), idx.value, list(svp)) == (
            int(d.state), _bits(d.sample_rate), d.sample_index, [d.session, d.contract_version, int(d.pair_request)])

    counts_in, counts_out = (ctypes.c_uint32 * 13)(), (ctypes.c_uint32 * 13)()
    sm, duty, sv = (ctypes.c_int * 2)(), (ctypes.c_double * 2)(), (ctypes.c_int * 2)()
    for k in range(N_RANDOM):
        counts = [int(v) for v in rng.integers(0, 2**32, 13)]
        s = ControllerStatus(ControllerState(int(rng.integers(0, 4))), ControllerMode(int(rng.integers(0, 2))),
                             saturation_duty=(float(rng.uniform(0, 1)), float(rng.uniform(0, 1))),
                             session=int(rng.integers(0, 2**16)), contract_version=int(rng.integers(0, 256)),
                             **dict(zip(STATUS_FIELDS, counts, strict=True)))
        expected = codec.encode_controller_status(s, k & 0xFF)
        counts_in[:] = counts
        assert lib.h_encode_controller_status(int(s.state), int(s.mode), counts_in, *s.saturation_duty,
                                              s.session, s.contract_version, k & 0xFF, out) == 0
        assert bytes(out[:64]) == bytes(expected), s
        lib.h_decode_controller_status(out, sm, counts_out, duty, sv)
        d = codec.decode(codec.controller_status, expected)
        assert list(counts_out) == [getattr(d, name) for name in STATUS_FIELDS]
        assert list(sv) == [d.session, d.contract_version]
        assert (list(sm), [_bits(v) for v in duty]) == ([int(d.state), int(d.mode)],
                                                        [_bits(v) for v in d.saturation_duty])


def test_out_of_range_values_are_refused_by_both(lib, codec):
    out = _buf()
    for u in (math.nan, math.inf, -math.inf, 1.34217728e-3, -1.3421773e-3):
        with pytest.raises(SignalRangeError):
            codec.encode_measurement(Measurement(0, (u, 0.0)), 0)
        assert lib.h_encode_measurement(0, u, 0.0, 0.0, 1, 0, out) == -1
    for f in (math.nan, 134.2177271, -134.2177281):
        with pytest.raises(SignalRangeError):
            codec.encode_command(Command(0, (0.0, f)), 0)
        assert lib.h_encode_command(0, 0.0, f, 0, 0, 0, 1, 0, out) == -1
    assert lib.h_encode_measurement(0, 0.0, 0.0, -0.01, 1, 0, out) == -1  # speed below 0
    assert lib.h_encode_plant_status(4, 1.0, 0, 1, 2, 0, 0, out) == -1  # undefined PlantState


def test_undefined_enum_values_are_a_format_error(lib, codec):
    sm, counts, duty, sv = (ctypes.c_int * 2)(), (ctypes.c_uint32 * 13)(), (ctypes.c_double * 2)(), (ctypes.c_int * 2)()
    data = bytearray(64)
    data[3] = 0x07  # CtrlState 7
    with pytest.raises(FrameRejected) as exc:
        codec.decode(codec.controller_status, e2e.apply_profile5(data, codec.controller_status.data_id))
    assert exc.value.reason.value == "format"
    assert REJECT_NAMES[lib.h_decode_controller_status((ctypes.c_uint8 * 64)(*data), sm, counts, duty, sv)] == "format"


def test_receive_checks_give_the_python_reasons(lib, codec):
    """Random valid frames, mutated in id, length, CRC, data id, FD flag or remote flag."""
    rng = np.random.default_rng(4)
    specs = list(codec.contract.frames.values())
    frame = ctypes.c_int()
    seen = set()
    for k in range(N_RANDOM):
        spec = specs[k % len(specs)]
        data = e2e.apply_profile5(bytearray(rng.integers(0, 256, spec.length, dtype=np.uint8)), spec.data_id)
        fid, ext, remote, fd = spec.frame_id, False, False, True
        match k // len(specs) % 7:
            case 1:
                data[int(rng.integers(0, len(data)))] ^= 1 << int(rng.integers(0, 8))
            case 2:
                data = e2e.apply_profile5(data, spec.data_id ^ int(rng.integers(1, 65536)))
            case 3:
                data = e2e.apply_profile5(data[: int(rng.choice([8, 12, 20, 24, 32, 48]))], spec.data_id)
            case 4:
                fid = int(rng.choice([0x102, 0x111, 0x7FF, 0x0]))
            case 5:
                ext = True
            case 6:
                fd = bool(rng.integers(0, 2))
                remote = not fd
        msg = can.Message(arbitration_id=fid, is_extended_id=ext, is_remote_frame=remote, is_fd=fd,
                          data=bytes(data), check=False)
        try:
            codec.validate(msg)
            expected = None
        except FrameRejected as exc:
            expected = exc.reason.value
        n = len(data)
        rc = lib.h_validate(fid, ext, remote, fd, (ctypes.c_uint8 * max(n, 1))(*data), n, ctypes.byref(frame))
        assert REJECT_NAMES[rc] == expected, (spec.name, k, fid, ext, remote, fd, n)
        seen.add(expected)
    assert seen == {None, "dlc", "unknown_id", "crc", "format"}
