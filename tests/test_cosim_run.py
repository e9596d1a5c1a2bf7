"""End-to-end co-simulation: FMU plant + controller process over rotorbus + MCAP log."""

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace

import numpy as np
import pytest

from controller.law import ControlLaw
from cosim.log.reader import read_messages, read_metadata
from cosim.run.executor import run_cosim
from cosim.run.setup import RunConfig
from plant.scenario import apply_overrides, load_scenario

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SUPER = apply_overrides(load_scenario(), ["bearing.length=0.0175"])


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    d = tmp_path_factory.mktemp("cosim")
    return RunConfig(name="t", speed_offset_rpm=2.0, duration_s=1.0, log_dir=d, plots=False,
                     law=ControlLaw.uniform(0.0, sample_rate_hz=2000.0))


def children_of(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True)
    return [int(x) for x in out.stdout.split()]


def test_supercritical_run_matches_cmr_reference(base):
    """Oracle: the CMR reference cycle (17.5 mm, +2 rpm, whirl): the FMU run stays on it within 0.5 %."""
    r = run_cosim(SUPER, base)
    assert r["end_reason"] == "completed"
    assert r["amplitude_rms_bearing1"] == pytest.approx(r["reference_amplitude_rms_bearing1"], rel=5e-3)
    assert r["frequency_hz"] == pytest.approx(r["reference_frequency_hz"], rel=1e-3)
    assert r["bus"]["missed_commands"] == 0
    assert r["timing"]["cycles"] == 2000
    # every sample is logged, plus both directions of CAN traffic, the reference and metadata
    counts = {}
    for m in read_messages(r["log_path"]):
        counts[m.topic] = counts.get(m.topic, 0) + 1
    assert counts["/plant"] == 2000 and counts["/timing"] == 2000 and counts["/reference"] == 1
    assert counts["/can"] >= 4000
    meta = read_metadata(r["log_path"])
    assert meta["scenario"]["bearing.length"] == "0.0175"
    assert meta["run"]["fmu_guid"].startswith("{") and "numpy" in meta["versions"]


def test_lockstep_runs_are_deterministic(base, tmp_path):
    """Oracle: lock-step semantics. Two runs with control log bit-identical plant signals."""
    # a generous command timeout: on a loaded machine a late answer is waited for, not held over
    cfg = replace(base, law=base.law.with_gamma(-8e13), duration_s=0.5, command_timeout_s=10.0)
    paths = []
    for i in range(2):
        r = run_cosim(SUPER, replace(cfg, log_path=tmp_path / f"d{i}.mcap"))
        paths.append(r["log_path"])
    a, b = ([m.data for m in read_messages(p, topics=["/plant"])] for p in paths)
    assert len(a) == len(b) == 1000
    for x, y in zip(a, b, strict=True):
        for k in x:
            np.testing.assert_array_equal(x[k], y[k])
    assert max(abs(x["command_force"][0]) for x in a) > 0  # the controller really acted


def test_killing_the_controller_stops_the_run_with_an_event(base, tmp_path):
    """Oracle: the fault contract. A SIGKILLed controller is detected, the run stops, the log says why."""
    import controller.launch as launch
    import cosim.run.loop as loop

    started, flushes = [], []
    original, original_flush = launch.ControllerProcess.start, loop.SampleLog.flush

    def start_and_remember(self):
        out = original(self)
        started.append(self.proc.pid)
        return out

    def flush_and_kill_once_running(self):  # the kill lands in the loop, however slow the start-up was
        original_flush(self)
        flushes.append(1)
        if len(flushes) == 200 and started:
            os.kill(started[0], signal.SIGKILL)

    launch.ControllerProcess.start, loop.SampleLog.flush = start_and_remember, flush_and_kill_once_running
    try:
        r = run_cosim(SUPER, replace(base, duration_s=30.0, log_path=tmp_path / "k.mcap"))
    finally:
        launch.ControllerProcess.start, loop.SampleLog.flush = original, original_flush
    assert r["end_reason"] == "controller_failure"
    assert r["simulated_s"] < 30.0
    kinds = [m.data["kind"] for m in read_messages(r["log_path"], topics=["/events"])]
    assert "controller_failure" in kinds and "controller_exit" in kinds and kinds[-1] in ("run_finished",
                                                                                          "controller_exit")


def _start_cli_run(tmp_path, duration):
    log = tmp_path / "cli.mcap"
    cmd = [sys.executable, "-m", "cosim.cli", "run", "--set", "bearing.length=0.0175", "--speed-offset-rpm", "2",
           "--gamma", "0", "--duration", str(duration), "--sample-rate", "1000", "--no-plots", "--log", str(log)]
    env = dict(os.environ, PYTHONPATH=ROOT)
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # wait until the loop is running: more than 100 /plant samples are on disk (the controller starts and
    # pairs after run_started is logged, so that event alone does not mean the loop runs)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if log.exists() and sum(1 for _ in read_messages(log, ["/plant"])) > 100:
            break
        time.sleep(0.5)
    else:
        proc.kill()
        raise AssertionError("run did not start")
    return proc, log


def test_ctrl_c_ends_children_and_finalizes_the_log(tmp_path):
    """Oracle: SIGINT contract. Exit soon, no child process left, a complete log that ends with the events."""
    proc, log = _start_cli_run(tmp_path, 300)
    kids = children_of(proc.pid)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert "Traceback" not in err
    with open(log, "rb") as fh:
        fh.seek(-8, 2)
        assert fh.read(8) == b"\x89MCAP0\r\n"  # finished, with its footer
    kinds = [m.data["kind"] for m in read_messages(log, ["/events"])]
    assert "interrupted" in kinds and "controller_exit" in kinds
    time.sleep(0.5)
    for k in kids:
        assert subprocess.run(["ps", "-p", str(k), "-o", "stat="], capture_output=True, text=True).stdout.strip() \
            in ("", "Z")


def test_log_is_readable_after_sigkill(tmp_path):
    """Oracle: crash safety. SIGKILL of the master mid-run leaves a log readable up to its last chunk."""
    proc, log = _start_cli_run(tmp_path, 300)
    kids = children_of(proc.pid)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    for k in kids:  # the master cannot clean up after SIGKILL: end its controller ourselves, by PID
        with contextlib.suppress(ProcessLookupError):
            os.kill(k, signal.SIGTERM)
    plant = [m for m in read_messages(log, ["/plant"])]
    assert len(plant) > 100
    t = [m.log_time_s for m in plant]
    assert t == sorted(t)
    from cosim.log.reader import recover

    assert recover(log, tmp_path / "rec.mcap") >= len(plant)


def _cmdline(pid: int) -> str:
    try:
        return open(f"/proc/{pid}/cmdline", "rb").read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def test_no_process_left_behind(base):
    """Oracle: the process contract. After a run, this process has no child left running -- but for
    multiprocessing's resource tracker, which a process pool (a sweep run earlier in this session) leaves
    with the interpreter that started it and which ends with it (it reads a pipe from this process)."""
    run_cosim(SUPER, replace(base, duration_s=0.2))
    time.sleep(0.5)
    alive = [k for k in children_of(os.getpid())
             if subprocess.run(["ps", "-p", str(k), "-o", "stat="], capture_output=True, text=True).stdout.strip()
             not in ("", "Z") and "multiprocessing.resource_tracker" not in _cmdline(k)]
    assert alive == []


def test_summary_json_written(base):
    """Oracle: the documented summary contract (keys of --json), beside the log."""
    r = run_cosim(SUPER, replace(base, duration_s=0.3))
    with open(r["log_path"].replace(".mcap", ".json")) as fh:
        d = json.load(fh)
    for key in ("amplitude_rms_bearing1", "reference_amplitude_rms_bearing1", "log_path", "timing", "bus"):
        assert key in d
    size = os.path.getsize(r["log_path"])  # the log's bytes per simulated second (issue 26)
    assert d["log_bytes"] == size and d["log_bytes_per_simulated_s"] == pytest.approx(size / d["simulated_s"])


def test_realtime_mode_paces_to_the_wall_clock_and_counts_misses(base):
    """Oracle: the wall clock. A 1 kHz real-time run of 0.5 s takes about 0.5 s and reports its deadline misses."""
    r = run_cosim(SUPER, replace(base, mode="realtime", law=base.law.with_sample_rate(1000.0), duration_s=0.5))
    t = r["timing"]
    assert r["end_reason"] == "completed" and t["cycles"] == 500
    assert 0.45 < t["wall_s"] < 1.5
    assert 0.3 < t["realtime_factor"] <= 1.1
    assert isinstance(t["deadline_misses"], int) and 0 <= t["deadline_misses"] <= 500
    assert r["control_force_peak_n"] == 0.0  # gamma = 0 in this base config: the zero-order hold kept zero


def test_busy_poll_applies_to_lockstep_on_the_embedded_bus_only(monkeypatch):
    """Both ends spin only where they wait for each other every sample; explicit settings win."""
    from cosim.run.bus_session import busy_poll as _busy_poll

    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_CONFIG", "ROTORBUS_BUSY_POLL_US"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", "/nonexistent")  # no ~/can.conf
    monkeypatch.setattr("buscontract.affinity.usable_cpus", lambda: 2)  # a quiet 2-CPU machine
    monkeypatch.setattr("buscontract.affinity.runnable_others", lambda: 0)
    kwargs, env = _busy_poll(RunConfig(busy_poll_us=150.0, bus_interface="rotorbus"))
    assert kwargs == {"busy_poll_us": 150.0} and env["ROTORBUS_BUSY_POLL_US"] == "150.0"
    assert _busy_poll(RunConfig(mode="realtime", bus_interface="rotorbus")) == ({}, None)
    assert _busy_poll(RunConfig(bus_interface="socketcan", bus_channel="vcan0")) == ({}, None)
    monkeypatch.setenv("ROTORBUS_BUSY_POLL_US", "0")
    assert _busy_poll(RunConfig(bus_interface="rotorbus")) == ({}, None)
    with pytest.raises(ValueError, match=r"busy_poll_us = -5.0 is outside its allowed range \[0, 100000\] us"):
        RunConfig(busy_poll_us=-5.0)


def test_log_time_never_decreases_in_file_order(base, tmp_path):
    """Oracle: the MCAP ordering contract (replay reads in file order); a whole run, stop included."""
    from mcap.reader import make_reader

    r = run_cosim(SUPER, replace(base, duration_s=0.2, log_path=tmp_path / "order.mcap"))
    with open(r["log_path"], "rb") as fh:
        stamps = [(ch.topic, m.log_time) for _, ch, m in make_reader(fh).iter_messages(log_time_order=False)]
    bad = [(a, b) for a, b in zip(stamps, stamps[1:], strict=False) if b[1] < a[1]]
    assert not bad, bad[:3]
    assert stamps[-1][0] in ("/can", "/events") and {"/plant", "/can", "/events"} <= {t for t, _ in stamps}


def test_external_controller_that_never_answers_is_one_clear_error(base, tmp_path):
    """Oracle: the pairing rule. With --external-controller and no free controller on the run's
    channel, the run fails with the reason a HIL user can act on, not the child-process message."""
    from cosim.errors import RunError

    cfg = replace(base, duration_s=0.01, external_controller=True, controller_start_timeout_s=0.5,
                  log_path=tmp_path / "x.mcap")
    with pytest.raises(RunError, match="no free controller answered the pairing request within 0.5 s"):
        run_cosim(SUPER, cfg)
