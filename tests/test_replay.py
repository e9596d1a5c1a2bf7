"""Replay of MCAP logs: every mode, on a short real co-simulation log."""

import json
import subprocess
import sys
import threading
from pathlib import Path

import can
import pytest

from controller.law import ControlLaw
from cosim import replay
from cosim.log.reader import read_metadata
from cosim.log.writer import RunLog
from cosim.run.executor import run_cosim
from cosim.run.setup import RunConfig
from plant.scenario import apply_overrides, load_scenario


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("replay")
    sc = apply_overrides(load_scenario(), ["bearing.length=0.0175"])
    base = RunConfig(name="r", speed_offset_rpm=2.0, duration_s=0.6, log_dir=d, plots=False,
                     law=ControlLaw.uniform(-8e13, sample_rate_hz=2000.0))
    a = run_cosim(sc, base)
    from dataclasses import replace

    b = run_cosim(sc, replace(base, name="r2", law=base.law.with_gamma(0.0)))
    return a, b, d


def cli(*args):
    return subprocess.run([sys.executable, "-m", "cosim.cli", "replay", *args], capture_output=True, text=True,
                          timeout=120)


def test_info_reports_channels_and_run(logs):
    """Oracle: the run itself. Message counts equal the samples run; parameters come back from metadata."""
    a, _, _ = logs
    d = replay.log_info(a["log_path"])
    assert d["complete"] and d["channels"]["/plant"] == 1200 and d["channels"]["/timing"] == 1200
    assert d["law"]["slots"][0]["gamma"] == -8e13 and d["summary"]["outcome"] == a["outcome"]
    assert d["simulated_s"] == pytest.approx(0.6, abs=1e-3)
    p = cli(a["log_path"], "--info", "--json")
    assert p.returncode == 0 and json.loads(p.stdout)["channels"]["/plant"] == 1200


def test_controller_replay_is_bit_identical_and_detects_a_change(logs, tmp_path, monkeypatch):
    """Oracle: determinism of the lock-step law; a changed law (gamma x 1.01) must diverge at once."""
    a, _, _ = logs
    d = replay.replay_controller(a["log_path"])
    assert d["identical"] and d["commands_compared"] == 1200
    import controller.law as law

    original = law.CubicLaw.__init__

    def changed(self, params, *args, **kw):
        original(self, params.with_gamma(params.gammas[0] * 1.01), *args, **kw)

    monkeypatch.setattr(law.CubicLaw, "__init__", changed)
    d2 = replay.replay_controller(a["log_path"])
    assert not d2["identical"] and d2["first_divergence"] is not None
    assert d2["first_divergence"]["recorded"]["force"] != d2["first_divergence"]["replayed"]["force"]


def test_plot_writes_pngs(logs, tmp_path):
    """Oracle: the run's own summary. The files are PNGs whose titles name the case (L_b, offset, gamma) with
    labelled axes, and the spectrum's whirl line carries the summary's frequency."""
    a, _, _ = logs
    from _figure_checks import assert_figure

    from reports.replay_plots import plot_log

    keep: list = []
    files = plot_log(replay.figure_data(a["log_path"]), tmp_path, keep=keep)
    stems = [Path(f).stem.rsplit("-", 1)[1] for f in files]
    assert stems == ["time", "orbit", "spectrum", "force", "timing", "bearings"]
    for fig, f in zip(keep, files, strict=True):
        assert_figure(fig, f, "L_b = 17.5 mm", "ω_w +2.0 rpm", "γ = −8e13 N/m³")
    spectrum = [t.get_text() for leg in keep[2].legends for t in leg.get_texts()]
    assert f"whirl {a['frequency_hz']:.3f} Hz (run summary)" in spectrum
    assert keep[2].axes[0].get_ylim()[0] > 1e-8 * keep[2].axes[0].get_ylim()[1]


def test_compare_two_runs(logs):
    """Oracle: each run's own summary; the difference is B - A of the recomputed values."""
    a, b, _ = logs
    d = replay.compare_logs(a["log_path"], b["log_path"])
    assert d["difference_b_minus_a"]["control_force_peak_n"] == pytest.approx(-a["control_force_peak_n"], rel=1e-6)
    assert d["a"]["amplitude_rms_bearing1"] == pytest.approx(a["amplitude_rms_bearing1"], rel=1e-3)
    # the /timing channel decodes to the same cycle times the run measured
    assert d["a"]["cycle_median_us"] == pytest.approx(a["timing"]["cycle_median_us"], rel=1e-9)


def test_export_csv(logs, tmp_path):
    """Oracle: row counts equal message counts; the first row's time is the first sample."""
    a, _, _ = logs
    plant_csv, can_csv = replay.export_log(a["log_path"], "csv", tmp_path)
    rows = Path(plant_csv).read_text().splitlines()
    assert len(rows) == 1 + 1200 and rows[0].startswith("t,speed_rad_s,journal_displacement_0")
    assert float(rows[1].split(",")[0]) == pytest.approx(1 / 2000)
    assert len(Path(can_csv).read_text().splitlines()) > 2400


def test_to_bus_puts_every_frame_back(logs):
    """Oracle: a second bus on the same rotorbus channel receives every recorded frame, in order."""
    a, _, _ = logs
    chan = "replay-test"
    rx = can.Bus(interface="rotorbus", channel=chan)
    tx = can.Bus(interface="rotorbus", channel=chan)
    got = []
    stop = threading.Event()

    def listen():
        while not stop.is_set():
            m = rx.recv(0.2)
            if m is not None:
                got.append(m.arbitration_id)

    th = threading.Thread(target=listen)
    th.start()
    try:
        sent = replay.frames_to_bus(a["log_path"], tx, rate=50.0)
        import time

        deadline = time.monotonic() + 10
        while len(got) < sent and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        stop.set()
        th.join()
        tx.shutdown()
        rx.shutdown()
    assert sent == a["bus"]["frames_tx"] + a["bus"]["frames_rx"]
    assert len(got) == sent


def test_cut_short_log_is_read(logs, tmp_path):
    """Oracle: a log truncated mid-file (as after SIGKILL) still gives its first chunks in every mode."""
    from cosim.log.schemas import CHANNELS

    p = tmp_path / "cut.mcap"
    with RunLog(p, CHANNELS, metadata={"run": {"gamma": "0.0"}}, flush_every_messages=100) as log:
        log.started("/events", 0.0, 0.0, "run_started", "")
        for i in range(1, 2001):
            import numpy as np

            from cosim.log.cdr import encode_f64_block

            blk = np.zeros(28)
            blk[0] = i * 1e-3
            blk[2] = 1e-5 * np.sin(2 * np.pi * 20 * i * 1e-3)
            log.write_raw("/plant", i * 1e-3, encode_f64_block(blk))
    data = p.read_bytes()
    p.write_bytes(data[: len(data) * 2 // 3])
    d = replay.log_info(p)
    assert not d["complete"] and 500 < d["channels"]["/plant"] < 2000
    cols = replay.plant_columns(p)
    assert len(cols.t) == d["channels"]["/plant"]
    assert read_metadata(p)["run"]["gamma"] == "0.0"
