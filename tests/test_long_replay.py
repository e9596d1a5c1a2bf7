"""Issue 26: replay --info and --plot of long logs in bounded memory and time."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest

import cosim.log.reader as reader
import cosim.run.digest as digest
from cosim import replay
from cosim.log.reader import iter_raw, iter_table_batches, log_statistics, read_messages
from cosim.log.schemas import CHANNELS, TIMING
from tests._synthetic_log import synthetic_log


@pytest.fixture(scope="module")
def short_and_long(tmp_path_factory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("long")
    a, b = d / "short.mcap", d / "long.mcap"
    synthetic_log(a, 3.0)
    synthetic_log(b, 12.0)
    return a, b


def test_table_batches_hold_every_message_in_order(short_and_long):
    """Oracle: the schema decoder, message by message. The per-chunk gather through the message indexes gives
    the same rows, in the same order, for a complete and for a cut log."""
    path = short_and_long[0]
    cut = path.with_name("cut.mcap")
    data = path.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    for p in (path, cut):
        batches = list(iter_table_batches(p, {"/timing": TIMING, "/plant": CHANNELS["/plant"]}))
        timing = np.concatenate([b["/timing"] for b in batches])
        plant_t = np.concatenate([b["/plant"]["t"] for b in batches])
        decoded = [m.data for m in read_messages(p, ["/timing"])]
        assert len(timing) == len(decoded) > 1000
        assert timing["cycle_wall_s"].tolist() == [d["cycle_wall_s"] for d in decoded]
        assert plant_t.tolist() == [m.data["t"] for m in read_messages(p, ["/plant"])]


def test_info_of_a_complete_log_decodes_no_message(short_and_long, monkeypatch):
    """Oracle: the summary's statistics; reading any message fails the test, so --info takes time independent of
    the log's length."""

    def no(*_a, **_k):
        raise AssertionError("--info read messages")

    monkeypatch.setattr(reader, "iter_raw", no)
    monkeypatch.setattr(reader, "_chunk_messages", no)
    info = replay.log_info(short_and_long[1])
    assert info["complete"] and info["channels"]["/plant"] == 60000
    assert info["simulated_s"] == pytest.approx(12.0)


def test_info_of_a_cut_log_counts_from_the_message_indexes(short_and_long):
    """Oracle: counting the salvaged messages one by one. A cut log's statistics come from the indexes of its
    complete chunks (the last chunk, whose indexes may be cut, parsed) and agree exactly."""
    data = short_and_long[0].read_bytes()
    for frac in (0.3, 0.55, 0.9):
        cut = short_and_long[0].with_name(f"cut-{frac}.mcap")
        cut.write_bytes(data[: int(len(data) * frac)])
        complete, counts, t0, t1 = log_statistics(cut)
        expect: dict[str, int] = {}
        times = []
        for topic, t, _ in iter_raw(cut):
            expect[topic] = expect.get(topic, 0) + 1
            times.append(t)
        assert not complete and counts == expect and (t0, t1) == (min(times), max(times))


def _peak_bytes(path: Path, window: int | None = None) -> tuple[int, replay.LogFigureData]:
    tracemalloc.start()
    try:
        data = replay.figure_data(path, window=window)
        return tracemalloc.get_traced_memory()[1], data
    finally:
        tracemalloc.stop()


def test_plot_data_do_not_grow_with_the_log(short_and_long, monkeypatch, tmp_path):
    """Oracle: the figure data of a 3 s and a 12 s log (the run digest's limits scaled down so both exceed them):
    the same number of points, and the peak memory of reading the 4x longer log within 25 % of the shorter's."""
    monkeypatch.setattr(digest, "ENVELOPE_BINS", 128)
    short, long_ = short_and_long
    _peak_bytes(short, 4096)  # imports and caches first
    peak_short, d_short = _peak_bytes(short, 4096)
    peak_long, d_long = _peak_bytes(long_, 4096)
    for d, seconds in ((d_short, 3.0), (d_long, 12.0)):
        p = d.plant
        assert d.samples == seconds * 5000 and p.bin_t1[-1] == pytest.approx(seconds)
        assert p.t.size == 4096 and not p.whole and len(p.bin_t0) <= 128
        assert p.force.shape[0] == 2 and int(d.cycle_counts.sum()) == seconds * 5000
    assert peak_long < 1.25 * peak_short, (peak_short, peak_long)
    assert d_short.whirl_frequency_hz == pytest.approx(19.7, rel=1e-3)
    from reports.replay_plots import plot_log

    files = plot_log(d_long, tmp_path)
    assert len(files) == 6 and all(Path(f).stat().st_size > 10_000 for f in files)


def test_envelope_band_holds_every_sample(short_and_long):
    """Oracle: the raw /plant rows. Every bin of the digest's envelope spans exactly its samples' min and max
    (bearing 1's eccentricity), bins merge exactly when there would be too many, and they cover the whole log."""
    path = short_and_long[0]
    rows = reader.read_table(path, "/plant")
    c = 9e-05
    y = np.hypot(*(rows["journal_displacement"] - rows["foundation_displacement"])[:, :2].T) / c
    env = digest.Envelope(1)
    for k in range(0, len(rows), 777):  # batches that cut bins anywhere
        env.feed(rows["t"][k:k + 777], y[None, k:k + 777])
    t0, t1, lo, hi = env.bands()
    assert lo.min() == y.min() and hi.max() == y.max() and len(t0) <= digest.ENVELOPE_BINS
    assert t0[0] == rows["t"][0] and t1[-1] == rows["t"][-1]
    per = env.per_bin
    for k in (0, 7, 31):
        seg = y[k * per:(k + 1) * per]
        assert lo[k, 0] == seg.min() and hi[k, 0] == seg.max()


def test_info_of_a_cut_log_decodes_no_message(short_and_long, monkeypatch):
    """Oracle: the complete log's metadata and statistics. --info on a cut log reads its top-level records and
    message indexes only: streaming any record reader fails the test."""
    import mcap.stream_reader

    full = replay.log_info(short_and_long[0])
    data = short_and_long[0].read_bytes()
    cut = short_and_long[0].with_name("cut-info.mcap")
    cut.write_bytes(data[: len(data) // 2])

    def no(*_a, **_k):
        raise AssertionError("--info streamed the records")

    monkeypatch.setattr(reader, "iter_raw", no)
    monkeypatch.setattr(mcap.stream_reader.StreamReader, "__init__", no)
    info = replay.log_info(cut)
    assert not info["complete"] and info["run"] == full["run"] and info["scenario"] == full["scenario"]
    assert 0 < info["channels"]["/plant"] < full["channels"]["/plant"]
