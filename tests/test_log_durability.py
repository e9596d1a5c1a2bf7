"""Issue 26: no log ever lost. Recovery never over its input, cut and killed logs, failed writes, compression."""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from mcap.reader import make_reader

from cosim.log.reader import iter_raw, read_messages
from cosim.log.recover import recover_log
from cosim.log.schemas import CHANNELS
from cosim.log.writer import LogWriteError, RunLog
from tests._synthetic_log import METADATA, synthetic_log, write_samples

ROOT = Path(__file__).resolve().parent.parent
CLI = [sys.executable, "-m", "cosim.cli"]


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *args], capture_output=True, text=True, cwd=ROOT, timeout=120)


def _messages(path) -> list[tuple[str, int, bytes]]:
    """(topic, log_time in ns, CDR payload) of every message in file order (salvaging a cut file)."""
    return [(topic, t, bytes(data)) for topic, t, data in iter_raw(path)]


@pytest.fixture(scope="module")
def two_seconds(tmp_path_factory) -> Path:
    """A complete 2 s synthetic log at 1 kHz: chunks of 0.5 s, so five of them with messages."""
    p = tmp_path_factory.mktemp("durability") / "two.mcap"
    synthetic_log(p, 2.0, 1000.0)
    return p


# ------------------------------------------------------------------ recovery never writes over its input
@pytest.mark.parametrize("how", ["same path", "hard link", "symlink"])
def test_recover_refuses_to_write_over_its_input(tmp_path, two_seconds, how):
    """Oracle: the input's bytes. Every spelling of the input as the output is refused with one line, exit 2."""
    src = tmp_path / "cut.mcap"
    src.write_bytes(two_seconds.read_bytes()[: two_seconds.stat().st_size * 2 // 3])
    before = src.read_bytes()
    out = tmp_path / "out.mcap"
    if how == "same path":
        out = src
    elif how == "hard link":
        os.link(src, out)
    else:
        out.symlink_to(src)
    r = _cli("replay", str(src), "--recover", str(out))
    assert r.returncode == 2, r.stderr
    assert "is the input log itself" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert src.read_bytes() == before
    assert not list(tmp_path.glob(".*.part"))  # no temporary file left behind


def test_recover_into_a_new_file_says_what_it_saved(tmp_path, two_seconds):
    """Oracle: the source's own chunk index: the recovered messages are exactly those of its whole chunks."""
    src = tmp_path / "cut.mcap"
    data = two_seconds.read_bytes()
    with open(two_seconds, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    cut = chunks[3].chunk_start_offset + chunks[3].chunk_length // 2  # inside the fourth chunk
    src.write_bytes(data[:cut])
    out = tmp_path / "saved.mcap"
    r = _cli("replay", str(src), "--recover", str(out), "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    whole = _messages(two_seconds)[: d["messages"]]
    assert _messages(out) == whole
    assert d["messages"] == sum(n for _e, _i, n in _chunk_spans(two_seconds)[:3])
    assert d["chunks"] == 3 and d["chunks_dropped"] == 0 and d["bytes_cut"] == cut - chunks[3].chunk_start_offset
    assert d["simulated_s"] == pytest.approx((whole[-1][1] - whole[0][1]) / 1e9)
    text = _cli("replay", str(src), "--recover", str(out)).stdout
    assert f"recovered {d['messages']} messages ({d['simulated_s']:.3f} s of simulated time, 3 chunks)" in text


def _chunk_spans(path) -> list[tuple[int, int, int]]:
    """(end of the chunk record, end of its message indexes, messages in it) per chunk of a complete log."""
    with open(path, "rb") as fh:
        s = make_reader(fh).get_summary()
    out = []
    for ci in sorted(s.chunk_indexes, key=lambda c: c.chunk_start_offset):
        rec_end = ci.chunk_start_offset + ci.chunk_length
        n = (ci.message_index_length - 15 * len(ci.message_index_offsets)) // 16  # 15-byte head, 16 per entry
        out.append((rec_end, rec_end + ci.message_index_length, n))
    return out


def test_cut_log_is_recovered_to_its_last_complete_chunk(tmp_path, two_seconds):
    """Oracle: the messages of the complete log, in order. Cut at many byte offsets (inside a chunk, one byte
    short of its end, just after it, inside its message indexes, inside the summary), recovery keeps exactly
    the messages of every chunk whose record is whole, and salvage reads the same."""
    data = two_seconds.read_bytes()
    full = _messages(two_seconds)
    spans = _chunk_spans(two_seconds)
    rng = random.Random(26)
    offsets = {spans[0][0] - 1, spans[0][1], spans[1][0] - 1, spans[1][0], spans[1][0] + 7, spans[2][1],
               len(data) - 30, *(rng.randrange(spans[0][1], len(data)) for _ in range(4))}
    for cut in sorted(offsets):
        src = tmp_path / f"cut-{cut}.mcap"
        src.write_bytes(data[:cut])
        out = tmp_path / f"rec-{cut}.mcap"
        report = recover_log(src, out)
        whole = [n for end, _i, n in spans if end <= cut]
        got = _messages(out)
        assert len(got) == sum(whole) and got == full[: len(got)], cut
        assert report.messages == len(got) and report.chunks == len(whole), cut
        assert _messages(src) == got, cut  # the reader's salvage of the cut file agrees
        src.unlink()
        out.unlink()


# ------------------------------------------------------------------ a killed writer
KILLED_WRITER = textwrap.dedent("""
    import sys
    from cosim.log.schemas import CHANNELS
    from cosim.log.writer import RunLog
    from tests._synthetic_log import METADATA, write_samples

    def progress(k):
        if k % 500 == 0:
            print(k / 5000.0, flush=True)

    with RunLog(sys.argv[1], CHANNELS, metadata=METADATA) as log:
        log.started("/events", 0.0, 0.0, "run_started", "killed")
        write_samples(log, 600.0, on_sample=progress)
""")


def test_log_of_a_writer_killed_at_a_random_moment_loses_at_most_a_second(tmp_path):
    """Oracle: the simulated time the writer had reported before SIGKILL. replay --info reads the cut log and
    it holds all but at most ~1 s of it (the open 0.5 s chunk and at most one queued for the thread)."""
    p = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", KILLED_WRITER, str(p)], stdout=subprocess.PIPE, text=True,
                            cwd=ROOT)
    reached = 0.0
    try:
        goal = random.Random().uniform(1.5, 4.0)  # simulated seconds before the kill: a random moment
        for line in proc.stdout:
            reached = float(line)
            if reached >= goal:
                break
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        proc.stdout.close()
    assert reached >= 1.5
    r = _cli("replay", str(p), "--info", "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert not info["complete"]
    assert info["simulated_s"] >= reached - 1.0, (info["simulated_s"], reached)
    assert info["channels"]["/plant"] > 0


# ------------------------------------------------------------------ writes that fail
FSIZE_WRITER = textwrap.dedent("""
    import resource, signal, sys
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # else the kernel's SIGXFSZ ends the process
    limit = int(sys.argv[2])
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    from cosim.log.schemas import CHANNELS
    from cosim.log.writer import LogWriteError, RunLog
    from tests._synthetic_log import METADATA, write_samples

    raised = []
    log = RunLog(sys.argv[1], CHANNELS, metadata=METADATA)
    log.started("/events", 0.0, 0.0, "run_started", "limited")
    def write_all():
        try:
            write_samples(log, 20.0, 1000.0)
        except LogWriteError as exc:
            raised.append(str(exc))
    write_all()
    write_all()  # after the error every write does nothing: no second exception
    log.close()  # leaves the file readable, raises nothing more
    print(len(raised))
    print(raised[0] if raised else "")
    print(log.bytes_written)
""")


def test_write_over_a_file_size_limit_ends_with_one_clean_error_and_a_readable_file(tmp_path):
    """Oracle: RLIMIT_FSIZE (SIGXFSZ ignored) in a subprocess. One LogWriteError naming the file and the reason,
    the file within the limit and readable (salvage; the mcap package's strict reader when the summary fitted),
    its messages a prefix of the run's."""
    p = tmp_path / "limited.mcap"
    limit = 1_500_000
    r = subprocess.run([sys.executable, "-c", FSIZE_WRITER, str(p), str(limit)], capture_output=True, text=True,
                       cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    count, line, written = r.stdout.strip().splitlines()
    assert count == "1"
    assert str(p) in line and "File too large" in line and "readable" in line
    size = p.stat().st_size
    assert size <= limit and int(written) == size
    got = _messages(p)
    n = len(got)
    assert n > 10000
    if p.read_bytes().endswith(b"\x89MCAP0\r\n"):  # the summary fitted under the limit (it usually does)
        with open(p, "rb") as fh:
            assert sum(1 for _ in make_reader(fh, validate_crcs=True).iter_messages()) == n
    ref = tmp_path / "ref.mcap"
    with RunLog(ref, CHANNELS, metadata=METADATA) as log:
        log.started("/events", 0.0, 0.0, "run_started", "limited")
        write_samples(log, 20.0, 1000.0)
    assert got == _messages(ref)[:n]


FULL_DISK_WRITER = textwrap.dedent("""
    import sys
    from tests._synthetic_log import synthetic_log
    from cosim.log.writer import LogWriteError
    try:
        synthetic_log(sys.argv[1], 6.0, 1000.0)
    except LogWriteError as exc:
        print(exc)
""")


@pytest.mark.skipif(os.geteuid() != 0 or shutil.which("unshare") is None, reason="needs root and unshare(1)")
def test_full_file_system_ends_with_one_clean_error_and_a_readable_file(tmp_path):
    """Oracle: a 1 MB tmpfs mounted in a private mount namespace (gone with the process; no one else sees it).
    The write fails with ENOSPC, one line, and the file reads back as a prefix of the run."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    log = mnt / "full.mcap"
    keep = tmp_path / "kept.mcap"
    script = (f"mount -t tmpfs -o size=1m tmpfs {mnt} && {sys.executable} -c '{FULL_DISK_WRITER}' {log} "
              f"&& cp {log} {keep}")
    r = subprocess.run(["unshare", "-m", "--propagation", "private", "sh", "-c", script], capture_output=True,
                       text=True, cwd=ROOT, timeout=120)
    if r.returncode and "mount" in r.stderr:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    assert r.returncode == 0, r.stderr
    assert "No space left on device" in r.stdout and str(log) in r.stdout
    assert len(r.stdout.strip().splitlines()) == 1
    assert not any(mnt.iterdir())  # the tmpfs was private to the namespace
    got = _messages(keep)
    assert len(got) > 5000
    ref = tmp_path / "ref.mcap"
    synthetic_log(ref, 6.0, 1000.0)
    assert got == _messages(ref)[: len(got)]


def test_failed_write_raises_once_then_writes_nothing_and_close_keeps_the_file_readable(tmp_path):
    """Oracle: a chunk write made to fail (ENOSPC) in-process: exactly one LogWriteError, at the next write;
    then no-ops; close() raises nothing more and the file holds exactly the chunks written before."""
    import errno

    p = tmp_path / "fail.mcap"
    log = RunLog(p, CHANNELS, metadata=METADATA, chunk_duration_s=0.05)
    chunks = []

    def check():
        chunks.append(1)
        if len(chunks) == 4:
            raise OSError(errno.ENOSPC, "No space left on device")

    log._sink._check = check
    log.started("/events", 0.0, 0.0, "run_started", "x")
    raised = []
    for _ in range(3):
        try:
            write_samples(log, 0.3, 1000.0)
        except LogWriteError as exc:
            raised.append(exc)
    log.close()
    assert len(raised) == 1
    exc = raised[0]
    assert isinstance(exc, OSError) and exc.errno == errno.ENOSPC and exc.path == p
    assert exc is log.write_error and "No space left on device" in str(exc)
    got = _messages(p)
    with open(p, "rb") as fh:
        st = make_reader(fh).get_summary().statistics
    assert st.chunk_count == 3 and st.message_count == len(got)
    assert log.bytes_written == p.stat().st_size
    assert exc.kept_s == pytest.approx((got[-1][1] - got[0][1]) / 1e9)


def test_failure_of_the_last_chunk_is_raised_by_close(tmp_path):
    """Oracle: a failure no write has reported (the last chunk, written at close) is raised by close()."""
    import errno

    p = tmp_path / "last.mcap"
    log = RunLog(p, CHANNELS, metadata=METADATA)
    log.started("/events", 0.0, 0.0, "run_started", "x")

    def check():
        raise OSError(errno.EFBIG, "File too large")

    log._sink._check = check
    log.write("/events", 0.1, 0.1, "run_finished", "x")
    with pytest.raises(LogWriteError, match="File too large"):
        log.close()
    log.close()  # once
    assert [m[0] for m in _messages(p)] == ["/events"]


def test_file_removed_during_the_run_is_a_write_error(tmp_path):
    """Oracle: a log file deleted (its folder removed) mid-run stops the log with a clear reason."""
    d = tmp_path / "logs"
    d.mkdir()
    log = RunLog(d / "gone.mcap", CHANNELS, metadata=METADATA, chunk_duration_s=0.1)
    log.started("/events", 0.0, 0.0, "run_started", "x")
    shutil.rmtree(d)
    with pytest.raises(LogWriteError, match="removed during the run"):
        write_samples(log, 1.0, 1000.0)
    log.close()


# ------------------------------------------------------------------ compression and chunking
def test_compressed_logs_read_back_equal_to_an_uncompressed_one(tmp_path):
    """Oracle: the uncompressed log. zstd and lz4 logs hold the same messages, field for field, through our
    reader and the mcap package's; zstd is the smallest."""
    sizes, logs = {}, {}
    for comp in ("", "zstd", "lz4"):
        p = tmp_path / f"log-{comp or 'none'}.mcap"
        synthetic_log(p, 1.0, 1000.0, compression=comp)
        sizes[comp], logs[comp] = p.stat().st_size, p
    plain = [(m.topic, m.log_time_s, repr(m.data)) for m in read_messages(logs[""])]

    def raw(path) -> list[bytes]:
        with open(path, "rb") as fh:
            reader = make_reader(fh, validate_crcs=True)
            assert {c.compression for c in reader.get_summary().chunk_indexes} == {path.stem[4:].replace("none", "")}
            return [m.data for _s, _c, m in reader.iter_messages(log_time_order=False)]

    raw_plain = raw(logs[""])
    for comp in ("zstd", "lz4"):
        assert [(m.topic, m.log_time_s, repr(m.data)) for m in read_messages(logs[comp])] == plain
        assert raw(logs[comp]) == raw_plain
    assert sizes["zstd"] < sizes["lz4"] < sizes[""]


def test_chunks_span_at_most_the_chunk_duration_and_the_byte_count_is_the_file(tmp_path):
    """Oracle: the chunk index. No chunk spans more than 0.5 s of log time; bytes_written is the file's size,
    simulated_s the messages' span."""
    p = tmp_path / "c.mcap"
    log, _ = synthetic_log(p, 3.0, 1000.0)
    with open(p, "rb") as fh:
        s = make_reader(fh).get_summary()
    spans = [(c.message_end_time - c.message_start_time) / 1e9 for c in s.chunk_indexes]
    assert max(spans) <= 0.5 and len(spans) >= 6
    assert log.bytes_written == p.stat().st_size
    assert log.simulated_s == pytest.approx(3.0)
    assert log.bytes_per_simulated_s == pytest.approx(p.stat().st_size / 3.0)


@pytest.mark.parametrize("background", [False, True])
def test_threaded_writer_writes_the_bytes_of_the_mcap_package_writer(background):
    """Oracle: ``mcap.writer.Writer`` given the same calls, with and without the background thread."""
    import io

    from mcap.writer import CompressionType, Writer

    from cosim.log.mcap_writer import ChunkedWriter
    from tests.test_runlog import _write_sample_file

    ours, theirs = io.BytesIO(), io.BytesIO()
    _write_sample_file(ChunkedWriter(ours, chunk_size=1 << 16, background=background))
    _write_sample_file(Writer(theirs, chunk_size=1 << 16, compression=CompressionType.ZSTD))
    assert ours.getvalue() == theirs.getvalue()


@pytest.mark.slow
def test_run_over_a_file_size_limit_ends_log_write_failed_with_its_summary(tmp_path):
    """Oracle: the run contract under RLIMIT_FSIZE (the child ignores SIGXFSZ, as Python does by default): exit 1,
    end_reason log_write_failed with one line naming the log and the reason, the summary printed and its JSON
    written, the log readable by replay --info up to the limit, no process left behind."""
    import resource

    log = tmp_path / "limited.mcap"
    limit = 7_000_000  # above the bus ring's file (6.3 MB), below the log of 8 s at 5 kHz (12 MB)

    def limited() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    cmd = [*CLI, "run", "--set", "bearing.length=0.0175", "--speed-offset-rpm", "2", "--gamma", "-8e13",
           "--duration", "8", "--no-plots", "--log", str(log)]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=300, preexec_fn=limited,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr
    outcome = [line for line in r.stdout.splitlines() if line.startswith("outcome")]
    assert len(outcome) == 1 and "log_write_failed" in outcome[0] and "File too large" in outcome[0]
    assert str(log) in outcome[0] and "measured" in r.stdout  # the summary is printed
    summary = json.loads(log.with_suffix(".json").read_text())
    assert summary["end_reason"] == "log_write_failed" and summary["timing"]["cycles"] < 40000
    assert log.stat().st_size <= limit
    info = _cli("replay", str(log), "--info", "--json")
    assert info.returncode == 0, info.stderr
    kept = json.loads(info.stdout)["simulated_s"]
    assert 2.0 < kept < 8.0


def test_a_flush_never_waits_for_the_compression_of_an_earlier_chunk(tmp_path):
    """Oracle: the hand-over's contract. While the writer thread is held inside a chunk's write (its check
    blocks), a flush returns at once (before, it waited for the queue slot: the 6-7 ms stall once a
    second in real-time runs), a second closed chunk still may wait in the queue, and a third waits until
    the thread takes one -- then all three are in the file, in order."""
    import threading
    import time

    from cosim.log.mcap_writer import ChunkedWriter

    gate = threading.Event()
    entered = threading.Event()

    def held():
        entered.set()
        assert gate.wait(10)

    out = open(tmp_path / "held.mcap", "wb", buffering=0)  # noqa: SIM115 - closed below
    w = ChunkedWriter(out, background=True)
    w.start(profile="ros2")
    sid = w.register_schema("s", "ros2msg", b"float64 t")
    cid = w.register_channel("/a", "cdr", sid)
    w.flush()
    w.sink.settle()
    w.sink._check = held
    w.add_message(cid, 1, b"\x00\x01\x00\x00" + bytes(8), 1)
    w.flush_chunk()  # chunk 1: the thread takes it and is held inside it
    assert entered.wait(10)
    t0 = time.monotonic()
    w.add_message(cid, 2, b"\x00\x01\x00\x00" + bytes(8), 2)
    w.flush()  # chunk 2 waits in the queue (depth 1); the flush job takes no slot
    assert time.monotonic() - t0 < 0.5 and not gate.is_set()
    w.add_message(cid, 3, b"\x00\x01\x00\x00" + bytes(8), 3)
    third = threading.Thread(target=w.flush_chunk)  # chunk 3: no room until the thread takes chunk 2
    third.start()
    third.join(0.3)
    assert third.is_alive(), "a third chunk did not wait for room"
    gate.set()
    third.join(10)
    assert not third.is_alive()
    w.finish()
    out.close()
    with open(tmp_path / "held.mcap", "rb") as fh:
        times = [m.log_time for _, _, m in make_reader(fh).iter_messages()]
    assert times == [1, 2, 3]


def test_the_wall_clock_flush_does_not_cut_a_chunk_that_closed_on_its_own(tmp_path):
    """Oracle: counting chunks. With chunks closing every 0.1 s of log time on their own and a wall-clock
    flush due at every check, no extra (short) chunk appears: 1 s of 1 kHz messages makes 10 chunks plus the
    first one (schemas) and the last; with the chunks closing only by the flush, every check cuts one."""
    from mcap.reader import make_reader as reader

    def chunks(path, **kw):
        log = RunLog(path, CHANNELS, metadata=METADATA, flush_every_s=0.0, **kw)
        log.started("/events", 0.0, 0.0, "run_started", "x")
        for k in range(1, 1001):
            log.write("/events", k * 1e-3, k * 1e-3, "tick", "x")
        log.close()
        with open(path, "rb") as fh:
            return reader(fh).get_summary().statistics.chunk_count

    assert chunks(tmp_path / "own.mcap", chunk_duration_s=0.1) <= 12
    assert chunks(tmp_path / "cut.mcap", chunk_duration_s=100.0) >= 1000 // 256
