"""MCAP run log: CDR round trips, Foxglove-readable layout, salvage of killed runs."""

import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from cosim.log.cdr import MessageType, parse_schema
from cosim.log.reader import read_messages, read_metadata, recover
from cosim.log.writer import RunLog

FRAME = MessageType("rotor_cosim/msg/CanFrame", (("float64", "t"), ("uint32", "id"), ("bool", "is_fd"),
                                                  ("uint8", "dlc"), ("uint8[]", "data")))
MIXED = MessageType("rotor_cosim/msg/Mixed", (("float64", "t"), ("string", "kind"), ("float64[]", "orbit"),
                                               ("uint32", "n"), ("float64[3]", "v")))


@settings(max_examples=60, deadline=None)
@given(t=st.floats(allow_nan=False, allow_infinity=False), can_id=st.integers(0, 2**29 - 1),
       fd=st.booleans(), data=st.binary(max_size=64))
def test_cdr_round_trip_frames(t, can_id, fd, data):
    """Oracle: decode(encode(x)) == x for every field, through the schema text (as a reader sees it)."""
    payload = FRAME.encode(t, can_id, fd, len(data), data)
    out = parse_schema(FRAME.name, FRAME.schema_text).decode(payload)
    assert out == {"t": t, "id": can_id, "is_fd": fd, "dlc": len(data), "data": data}


def test_cdr_alignment_matches_xcdr1():
    """Oracle: XCDR1 rules. 4-byte header; a float64 after a uint32 sequence length is padded to 8."""
    b = MIXED.encode(1.0, "ab", [2.0], 7, [1, 2, 3])
    body = b[4:]
    assert b[:4] == b"\x00\x01\x00\x00"
    # t(8) | len(4)=3 'ab\0' pad(1) | seq len(4) at 16 | pad to 24 | 2.0 at 24 | n at 32 | pad | v at 40
    assert int.from_bytes(body[8:12], "little") == 3 and body[12:15] == b"ab\x00"
    assert int.from_bytes(body[16:20], "little") == 1
    assert np.frombuffer(body[24:32], "<f8")[0] == 2.0
    assert int.from_bytes(body[32:36], "little") == 7
    assert list(np.frombuffer(body[40:64], "<f8")) == [1.0, 2.0, 3.0]


def test_log_is_complete_and_ordered(tmp_path):
    """Oracle: the mcap library's own strict reader: summary, metadata, attachment, messages in time order."""
    p = tmp_path / "run.mcap"
    with RunLog(p, {"/f": FRAME}, metadata={"run": {"speed_rad_s": "263.1"}},
                attachments={"scenario.toml": ("text/plain", b"[bearing]\nlength = 0.02\n")}) as log:
        log.started("/f", 0.0, 0.0, 1, False, 0, b"")
        for i in range(1, 1000):
            log.write("/f", i * 1e-3, i * 1e-3, i, False, 8, bytes(8))
    with open(p, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary.statistics.message_count == 1000
        assert summary.statistics.metadata_count == 1 and summary.statistics.attachment_count == 1
        times = [m.log_time for _, _, m in reader.iter_messages()]
    assert times == sorted(times) and times[-1] == 999_000_000
    assert read_metadata(p)["run"]["speed_rad_s"] == "263.1"


def test_killed_writer_is_salvaged_and_recovered(tmp_path):
    """Oracle: SIGKILL of a writing process; every chunk flushed before the kill is read back and recovered."""
    p = tmp_path / "killed.mcap"
    script = textwrap.dedent(f"""
        import sys, time
        from cosim.log.writer import RunLog
        from tests.test_runlog import FRAME
        log = RunLog({str(p)!r}, {{"/f": FRAME}}, metadata={{"run": {{"k": "v"}}}}, flush_every_messages=500)
        log.started("/f", 0.0, 0.0, 0, False, 0, b"")
        i = 1
        while True:
            log.write("/f", i * 1e-3, i * 1e-3, i, False, 8, bytes(8))
            if i == 5000:
                print("ready", flush=True)
            i += 1
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True,
                            cwd=os.path.dirname(os.path.dirname(__file__)))
    try:
        assert proc.stdout.readline().strip() == "ready"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    got = [m.data["id"] for m in read_messages(p)]
    # chunks close every 500 messages; the writer thread may not have written the last one or two yet
    assert len(got) >= 4000 and got == list(range(len(got)))
    out = tmp_path / "recovered.mcap"
    assert recover(p, out) == len(got)
    with open(out, "rb") as fh:
        assert make_reader(fh).get_summary().statistics.message_count == len(got)
    assert read_metadata(out)["run"] == {"k": "v"}


def _write_sample_file(writer) -> None:
    """The same calls a run log makes: metadata, an attachment, schemas and channels, messages, a flush."""
    import random

    writer.start(profile="ros2", library="rotor-cosim")
    writer.add_metadata("scenario", {"bearing.length": "0.0175"})
    writer.add_attachment(5, 0, "scenario.toml", "application/toml", b"[bearing]\nlength = 0.0175\n")
    sid = writer.register_schema("rotor_cosim/msg/Blob", "ros2msg", b"uint8[] data")
    channels = [writer.register_channel(t, "cdr", sid) for t in ("/plant", "/can", "/events")]
    rng = random.Random(7)
    for i in range(20000):
        data = rng.randbytes(rng.randrange(1, 80))
        writer.add_message(channels[i % 3 if i % 7 else 2], i * 200_000, data, i * 200_000, i)
        if i in (10, 5000):
            writer.flush()
    writer.finish()


def test_fast_chunked_writer_is_byte_identical_to_the_mcap_package_writer():
    """Oracle: ``mcap.writer.Writer`` (zstd chunks, all indexes, statistics, summary CRC) given the
    same calls writes the same bytes; the mcap reader validates the CRCs and returns every message."""
    import io

    from mcap.writer import CompressionType, Writer

    from cosim.log.mcap_writer import ChunkedWriter

    ours, theirs = io.BytesIO(), io.BytesIO()
    _write_sample_file(ChunkedWriter(ours, chunk_size=1 << 16))
    _write_sample_file(Writer(theirs, chunk_size=1 << 16, compression=CompressionType.ZSTD))
    assert ours.getvalue() == theirs.getvalue()
    ours.seek(0)
    reader = make_reader(ours, validate_crcs=True)
    summary = reader.get_summary()
    assert summary.statistics.message_count == 20000 and summary.statistics.chunk_count > 3
    assert sum(1 for _ in reader.iter_messages()) == 20000
