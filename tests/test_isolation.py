"""Runs that cannot disturb each other: private channels, sessions, heartbeat, lifetime, version.

The oracles: the in-process control law (a controller answering another master would differ from
it), the solo run of the same configuration (lock-step results depend only on the measurement
sequence, so a run next to another must equal it bit for bit), the DBC's cycle time, and the
process table (children found by parent PID before the kill, then watched until gone).
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import can
import pytest
from _bus_fixtures import REPO, bus_dir, process_gone

from buscontract import e2e
from buscontract.busconfig import PRIVATE_PREFIX, plan_run_bus
from buscontract.codec import Codec
from buscontract.endpoint import ContractMismatchError, PlantLink
from buscontract.messages import (
    Command,
    ControllerMode,
    ControllerState,
    ControllerStatus,
    Measurement,
    PlantState,
    PlantStatus,
)
from buscontract.rotorbus import RotorBus
from controller import cli
from controller.core import CoreConfig, Mode
from controller.launch import ControllerOptions, ControllerProcess
from controller.law import ControlLaw, CubicLaw
from controller.process import ControllerLoop, LoopConfig

__all__ = ["bus_dir"]
CODEC = Codec()
VERSION = CODEC.contract.version


class FakeBus:
    """Records sent messages; hands out queued ones on recv."""

    channel_info = "fake"

    def __init__(self, incoming: list[can.Message] | None = None) -> None:
        self.sent: list[can.Message] = []
        self.incoming = list(incoming or [])

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self.incoming.pop(0) if self.incoming else None


def decoded(msgs: list[can.Message]) -> list:
    return [CODEC.decode(CODEC.validate(m), m.data) for m in msgs]


def sample(k: int, scale: float = 1.0) -> Measurement:
    return Measurement(k, (scale * 1.1e-4 * math.sin(0.07 * k), -scale * 6e-5 * math.cos(0.02 * k)), 150.0)


def expected(law: CubicLaw, m: Measurement, session: int) -> Command:
    mq = CODEC.decode(CODEC.measurement, CODEC.encode_measurement(m, 0))
    out = law.step(*mq.u_yf)
    cmd = Command(m.sample_index, out.force, out.saturated, False, session)
    return CODEC.decode(CODEC.command, CODEC.encode_command(cmd, 0))  # type: ignore[return-value]


def bound_loop(session: int | None = 0x1234, heartbeat_timeout: float = 3.0) -> tuple[ControllerLoop, FakeBus]:
    bus = FakeBus()
    law = ControlLaw.uniform(-8e13, 50.0, 0, 1000.0)
    cfg = LoopConfig(CoreConfig(law, Mode.LOCKSTEP), 0.0, session, heartbeat_timeout)
    return ControllerLoop(bus, cfg, codec=CODEC, log=lambda line: None), bus  # type: ignore[arg-type]


# ---------------------------------------------------------------- private channels
def test_a_run_gets_a_private_channel_unless_one_is_named(monkeypatch: pytest.MonkeyPatch) -> None:
    """Oracle: the isolation rule — nothing named: a fresh rotorbus channel per run; a named
    channel (argument or python-can config) or another interface is used as given (shared)."""
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_CONFIG", "CAN_BITRATE"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", "/nonexistent")
    a, b = plan_run_bus(), plan_run_bus()
    assert a.private and b.private and a.interface == "rotorbus"
    assert a.channel.startswith(f"{PRIVATE_PREFIX}{os.getpid()}-") and a.channel != b.channel
    named = plan_run_bus("rotorbus", "rig1")
    assert (named.private, named.spec) == (False, "rotorbus:rig1")
    assert plan_run_bus("socketcan", "vcan0").spec == "socketcan:vcan0"
    monkeypatch.setenv("CAN_CHANNEL", "from-env")
    assert plan_run_bus().spec == "rotorbus:from-env" and not plan_run_bus().private


# ---------------------------------------------------------------- heartbeat and pairing (in-process)
def test_master_heartbeat_follows_the_dbc_cycle_time() -> None:
    """Oracle: the DBC's GenMsgCycleTime of PlantStatus (100 ms) — with measurements every 7 ms of
    injected time, consecutive heartbeats are between 100 and 107 ms apart, each RUNNING, of the
    run's session and contract version, carrying the latest sample index."""
    now = [0.0]
    sent_at: list[float] = []

    class Clocked(FakeBus):
        def send(self, msg: can.Message, timeout: float | None = None) -> None:
            super().send(msg)
            if msg.arbitration_id == CODEC.plant_status.frame_id:
                sent_at.append(now[0])

    bus = Clocked()
    link = PlantLink(bus, CODEC, session=0x0BEE, sample_rate=100.0, clock=lambda: now[0])  # type: ignore[arg-type]
    assert link.heartbeat_period == CODEC.plant_status.cycle_time == 0.1
    link._state = PlantState.RUNNING
    for k in range(300):
        now[0] = k * 0.007
        link.send_measurement(sample(k))
    gaps = [b - a for a, b in zip(sent_at, sent_at[1:], strict=False)]
    assert len(sent_at) == link.heartbeats >= 20 and all(0.1 <= g < 0.107 for g in gaps)
    statuses = [p for p in decoded(bus.sent) if isinstance(p, PlantStatus)]
    assert all(s.state is PlantState.RUNNING and s.session == 0x0BEE and s.contract_version == VERSION
               for s in statuses)
    assert [s.sample_index for s in statuses[1:]] == [round(t / 0.007) - 1 for t in sent_at[1:]]


def test_master_heartbeat_goes_on_while_it_waits_for_a_command() -> None:
    """Oracle: the DBC's cycle time of PlantStatus (100 ms) — a master waiting 0.45 s for a command that
    does not come sends the heartbeat about every 100 ms meanwhile (a slow controller keeps its master),
    then raises TimeoutError."""

    class Silent(FakeBus):
        def recv(self, timeout: float | None = None) -> can.Message | None:
            time.sleep(timeout or 0.0)
            return None

    bus = Silent()
    link = PlantLink(bus, CODEC, session=0x0BEF, sample_rate=100.0)  # type: ignore[arg-type]
    link._state = PlantState.RUNNING
    with pytest.raises(TimeoutError, match="no ActuatorCommand for sample 7 within 0.45 s"):
        link.wait_command(7, timeout=0.45)
    statuses = decoded(bus.sent)
    assert 4 <= len(statuses) == link.heartbeats <= 6, len(statuses)
    assert all(isinstance(s, PlantStatus) and s.session == 0x0BEF and s.state is PlantState.RUNNING
               for s in statuses)


def test_a_child_tied_to_its_master_gets_a_long_heartbeat_timeout() -> None:
    """Oracle: the lifetime rules (README, controller) — a child of ControllerProcess ends with its master by
    the parent-death signal, so its heartbeat timeout defaults to CHILD_HEARTBEAT_TIMEOUT; one given stays, and
    a controller tied to another process keeps the standalone default (no --heartbeat-timeout: 3 s)."""
    from controller.launch import CHILD_HEARTBEAT_TIMEOUT

    base = ControllerOptions(ControlLaw.uniform(-8e13, 1.0, 0, 1000.0))
    child = ControllerProcess(base).child_options()
    assert child.parent_pid == os.getpid() and child.heartbeat_timeout == CHILD_HEARTBEAT_TIMEOUT == 60.0
    assert "--heartbeat-timeout" in child.argv() and "60.0" in child.argv()
    given = ControllerProcess(replace(base, heartbeat_timeout=1.0)).child_options()
    assert given.heartbeat_timeout == 1.0
    other = ControllerProcess(replace(base, parent_pid=1)).child_options()
    assert other.heartbeat_timeout is None and "--heartbeat-timeout" not in other.argv()


def test_free_controller_binds_only_to_a_pair_request_and_then_ignores_other_masters() -> None:
    """Oracle: the pairing rule of docs/bus.md — an unbound controller ignores a master that does
    not ask, binds to the first that does, answers it only, and never re-binds."""
    loop, bus = bound_loop(session=None)
    quiet = PlantStatus(PlantState.INIT, 1000.0, 0, 0x0111, VERSION, False)
    ask = PlantStatus(PlantState.INIT, 1000.0, 0, 0x0222, VERSION, True)
    rival = PlantStatus(PlantState.INIT, 1000.0, 0, 0x0333, VERSION, True)
    loop._handle(CODEC.to_message(CODEC.plant_status, CODEC.encode_plant_status(quiet, 0)), 0.0)
    assert loop.session == 0 and not bus.sent
    loop._handle(CODEC.to_message(CODEC.plant_status, CODEC.encode_plant_status(ask, 0)), 0.0)
    assert loop.session == 0x0222
    (status,) = decoded(bus.sent)
    assert isinstance(status, ControllerStatus) and status.session == 0x0222
    loop._handle(CODEC.to_message(CODEC.plant_status, CODEC.encode_plant_status(rival, 0)), 0.0)
    for session in (0x0333, 0x0222):
        m = CODEC.to_message(CODEC.measurement, CODEC.encode_measurement(sample(5), 1, session))
        loop._handle(m, 0.01)
    answers = [p for p in decoded(bus.sent) if isinstance(p, Command)]
    assert loop.session == 0x0222 and [(a.session, a.sample_index) for a in answers] == [(0x0222, 5)]
    # the pair request itself was foreign when it came (the controller had no session yet)
    assert loop.stats.rx.foreign_sessions == {0x0111: 1, 0x0222: 1, 0x0333: 2}


def test_bound_controller_stops_when_its_master_heartbeat_stops() -> None:
    """Oracle: --heartbeat-timeout — alive while PlantStatus of its session arrives within the
    timeout (a foreign master's heartbeat does not count), a failure stop just after it."""
    loop, _ = bound_loop(session=0x0AAA, heartbeat_timeout=3.0)
    own = PlantStatus(PlantState.RUNNING, 1000.0, 0, 0x0AAA, VERSION)
    foreign = PlantStatus(PlantState.RUNNING, 1000.0, 0, 0x0BBB, VERSION)
    loop._handle(CODEC.to_message(CODEC.plant_status, CODEC.encode_plant_status(own, 0)), 10.0)
    loop._handle(CODEC.to_message(CODEC.plant_status, CODEC.encode_plant_status(foreign, 0)), 12.5)
    loop._housekeeping(12.9)
    assert not loop.stop.requested
    loop._housekeeping(13.1)
    assert loop.stop.requested and loop.stop.failure and "heartbeat lost" in loop.stop.reason


def test_a_descheduled_controller_reads_the_queued_heartbeat_before_judging_it() -> None:
    """Oracle: the heartbeat rule applied to what was on the bus. The process wakes 5 s late (past its
    3 s timeout) with a measurement and a fresh heartbeat queued: it drains both before the check, so
    it answers and stays alive (test_bound_controller_stops_... covers the silent master)."""
    loop, bus = bound_loop(session=0x0AAA, heartbeat_timeout=3.0)
    status = PlantStatus(PlantState.RUNNING, 1000.0, 0, 0x0AAA, VERSION)
    m = replace(sample(0), session=0x0AAA)
    times = iter([10.0, 15.0, 15.0, 15.0, 15.0, 15.0])
    loop.clock = lambda: next(times, 15.0)
    loop._heartbeat_expires = 13.0
    bus.incoming = [CODEC.to_message(CODEC.measurement, CODEC.encode_measurement(m, 0, 0x0AAA)),
                    CODEC.to_message(CODEC.plant_status, CODEC.encode_plant_status(status, 0))]
    calls = []

    def recv_then_stop(timeout=None):
        calls.append(timeout)
        if len(calls) > 3:
            loop.stop.set("test over")
        return bus.incoming.pop(0) if bus.incoming else None

    bus.recv = recv_then_stop  # type: ignore[method-assign]
    loop._serve()
    assert loop.stop.reason == "test over" and not loop.stop.failure
    assert [type(p) for p in decoded(bus.sent)] == [Command]


# ---------------------------------------------------------------- contract version
def test_contract_version_mismatch_is_one_line_on_both_sides() -> None:
    """Oracle: the DBC's BusContractVersion — a master of version 3, a controller of version 1
    (its version field reads 0) and a 12-byte PlantStatus of contract 1 are each refused with a
    one-line reason naming both versions."""
    assert VERSION == 2
    loop, _ = bound_loop(session=0x0C0C)
    old_master = PlantStatus(PlantState.INIT, 1000.0, 0, 0x0C0C, 3)
    loop._handle(CODEC.to_message(CODEC.plant_status, CODEC.encode_plant_status(old_master, 0)), 0.0)
    assert loop.stop.failure and loop.stop.reason == (
        "the master speaks bus contract version 3, this controller version 2")
    v1 = ControllerStatus(ControllerState.INIT, ControllerMode.LOCKSTEP, session=0x0C0C, contract_version=0)
    frame = CODEC.to_message(CODEC.controller_status, CODEC.encode_controller_status(v1, 0))
    link = PlantLink(FakeBus([frame]), CODEC, session=0x0C0C)  # type: ignore[arg-type]
    with pytest.raises(ContractMismatchError) as exc:
        link.wait_for_controller(2.0)
    assert "version 1 (unversioned), this side version 2" in str(exc.value) and "\n" not in str(exc.value)
    old_status = e2e.apply_profile5(bytearray(12), CODEC.plant_status.data_id)
    why = CODEC.status_mismatch(can.Message(arbitration_id=0x101, is_extended_id=False, is_fd=True, data=old_status))
    assert why is not None and "12 bytes" in why and "version 2, 16 bytes" in why


# ---------------------------------------------------------------- real processes on one channel
def test_two_pairs_on_one_named_channel_answer_only_their_own_master(bus_dir: Path) -> None:
    """Oracle: the in-process law of each pair (different gamma and delay) bit for bit, while the
    other pair's frames share the channel; each side counts the other's frames as foreign."""
    n = 150
    laws = (ControlLaw.uniform(-8e13, 50.0, 0, 5000.0), ControlLaw.uniform(-2e13, 20.0, 3, 5000.0))
    with RotorBus("shared") as bus_a, RotorBus("shared") as bus_b:
        links = (PlantLink(bus_a, CODEC, sample_rate=5000.0), PlantLink(bus_b, CODEC, sample_rate=5000.0))
        opts = [ControllerOptions(p, bus_interface="rotorbus", bus_channel="shared", session=link.session)
                for p, link in zip(laws, links, strict=True)]
        with ControllerProcess(opts[0]) as cp_a, ControllerProcess(opts[1]) as cp_b:
            for link, cp in ((links[0], cp_a), (links[1], cp_b)):
                link.wait_for_controller(60.0, alive=cp.alive)
            oracle = [CubicLaw(p) for p in laws]
            for k in range(n):
                for i, link in enumerate(links):
                    m = sample(k, scale=1.0 + i)
                    assert link.exchange(m, timeout=5.0) == expected(oracle[i], m, link.session)
            stats = [cp_a.stop(), cp_b.stop()]
    for i, link in enumerate(links):
        other = links[1 - i]
        assert stats[i]["commands_sent"] == n and stats[i]["frames_foreign"] >= n
        assert f"0x{other.session:04X}" in stats[i]["foreign_sessions"]
        assert link.foreign_sessions.get(other.session, 0) >= n and link.unsolicited == 0


MASTER_SCRIPT = """
import sys, time
from buscontract.rotorbus import RotorBus
from buscontract.endpoint import PlantLink
from buscontract.messages import Measurement
from controller.launch import ControllerOptions, ControllerProcess
from controller.law import ControlLaw
pair = sys.argv[2] == "pair"
with RotorBus(sys.argv[1]) as bus:
    link = PlantLink(bus, sample_rate=1000.0)
    cp = None
    if not pair:
        cp = ControllerProcess(ControllerOptions(ControlLaw.uniform(-8e13, 1.0, 0, 1000.0), bus_interface="rotorbus",
                               bus_channel=sys.argv[1], session=link.session)).start()
    link.wait_for_controller(60.0, pair=pair)
    link.exchange(Measurement(0, (1e-5, 1e-5), 100.0), 5.0)
    print(cp.pid if cp else 0, flush=True)
    time.sleep(120)
"""


def _start_master(channel: str, mode: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-c", MASTER_SCRIPT, channel, mode], cwd=REPO, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _wait_gone(pid: int, seconds: float) -> float | None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        if process_gone(pid):
            return time.monotonic() - t0
        time.sleep(0.02)
    return None


def test_sigkill_of_the_master_ends_its_controller_child_within_5_s(bus_dir: Path) -> None:
    """Oracle: the process table — the controller child (its PID printed by the master) is gone
    within 5 s of SIGKILL to the master (parent-death signal); no ring file is left behind."""
    master = _start_master("orphan", "child")
    try:
        line = master.stdout.readline() if master.stdout else ""
        assert line.strip().isdigit(), master.stderr.read() if master.stderr else ""
        child = int(line)
        assert not process_gone(child)
        master.send_signal(signal.SIGKILL)
        master.wait(10)
        assert _wait_gone(child, 5.0) is not None, f"controller {child} still runs 5 s after its master's SIGKILL"
    finally:
        if master.poll() is None:
            master.kill()
            master.wait()


def test_standalone_controller_ends_after_its_master_dies_with_one_line(bus_dir: Path) -> None:
    """Oracle: --heartbeat-timeout 1 s — a controller started on its own, paired with a master that
    is then SIGKILLed, exits with code 1 within 5 s, naming the lost heartbeat, no traceback."""
    opts = ControllerOptions(ControlLaw.uniform(-8e13, 1.0, 0, 1000.0), bus_interface="rotorbus", bus_channel="hil",
                             heartbeat_timeout=1.0)
    with ControllerProcess(opts) as cp:
        master = _start_master("hil", "pair")
        try:
            assert master.stdout is not None and master.stdout.readline().strip() == "0"
            master.send_signal(signal.SIGKILL)
            master.wait(10)
            t0 = time.monotonic()
            assert cp.proc is not None
            cp.proc.wait(5.0)
            assert time.monotonic() - t0 < 5.0
        finally:
            if master.poll() is None:
                master.kill()
                master.wait()
        _, err = cp.proc.communicate(timeout=5)
    assert cp.proc.returncode == 1
    text = err.decode()
    assert "master heartbeat lost" in text and "Traceback" not in text


def test_controller_of_another_contract_version_exits_1_with_one_line(bus_dir: Path) -> None:
    """Oracle: BusContractVersion — a controller process whose master announces version 3 exits
    with code 1 and the one-line reason, no traceback."""
    with RotorBus("ver") as bus:
        link = PlantLink(bus, CODEC)
        opts = ControllerOptions(ControlLaw.uniform(-8e13, 1.0, 0, 1000.0), bus_interface="rotorbus", bus_channel="ver",
                                 session=link.session)
        with ControllerProcess(opts) as cp:
            link.wait_for_controller(60.0, alive=cp.alive)
            wrong = PlantStatus(PlantState.INIT, 1000.0, 0, link.session, 3)
            bus.send(link.endpoint.encode(wrong))
            assert cp.proc is not None
            cp.proc.wait(10.0)
            _, err = cp.proc.communicate(timeout=5)
    text = err.decode()
    assert cp.proc.returncode == 1 and "Traceback" not in text
    assert "rotor-cosim controller: the master speaks bus contract version 3, this controller version 2" in text


def test_controller_cli_json_table_and_its_own_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    """Oracle: CLI standard — an unknown option is refused with the controller's usage (exit 2);
    the statistics table and --json carry the same counts."""
    with pytest.raises(SystemExit) as exc:
        cli.build_parser(__import__("argparse").ArgumentParser(prog="rotor-cosim controller")).parse_args(
            ["--gamma", "-1e13", "--force-limit", "5", "--sample-rate", "10", "--jsno"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "usage: rotor-cosim controller" in err and "unrecognized arguments: --jsno" in err
    loop, _ = bound_loop()
    result = loop.stats.to_dict() | {"stop_reason": "SIGINT", "session": "0x1234"}
    table = cli.format_stats(result)
    assert "session            0x1234" in table and "stopped            SIGINT" in table
    assert json.loads(json.dumps(result))["frames_foreign"] == 0


# ---------------------------------------------------------------- whole runs (rotor-cosim run)
# a generous command timeout: on a loaded machine a late answer must be waited for, not held over
RUN_ARGS = ["--duration", "0.05", "--gamma", "-8e13", "--speed-offset-rpm", "5", "--no-plots", "--json",
            "--command-timeout", "10"]


def _run(tmp: Path, name: str, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen([str(Path(sys.executable).parent / "rotor-cosim"), "run", *RUN_ARGS,
                             "--log", str(tmp / f"{name}.mcap"), *extra], cwd=REPO, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))


def _result(proc: subprocess.Popen[str]) -> dict:
    out, err = proc.communicate(timeout=900)
    assert proc.returncode == 0, err[-2000:]
    return json.loads(out)


def _same_as(solo: tuple[dict, Path], other: tuple[dict, Path]) -> None:
    sys.path.insert(0, str(REPO))
    from tools.vcan.vm_checks import same_run

    ok, detail = same_run(other[0], other[1], solo[0], solo[1])
    assert ok, detail


@pytest.fixture(scope="module")
def solo(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    tmp = tmp_path_factory.mktemp("solo")
    return _result(_run(tmp, "solo")), tmp / "solo.mcap"


@pytest.mark.slow
def test_two_default_runs_side_by_side_equal_their_solo_run(solo, tmp_path: Path) -> None:
    """Oracle: the solo run, bit for bit (summary physics, /plant, /controller): two runs at once
    on the default options each get a private channel and never see each other's frames."""
    a, b = _run(tmp_path, "a"), _run(tmp_path, "b")
    ra, rb = _result(a), _result(b)
    for r, name in ((ra, "a"), (rb, "b")):
        assert r["bus"]["private_channel"] and r["bus"]["foreign_frames"] == 0
        _same_as(solo, (r, tmp_path / f"{name}.mcap"))
    assert ra["bus"]["spec"] != rb["bus"]["spec"]


@pytest.mark.slow
def test_two_runs_on_one_named_channel_equal_their_solo_run(solo, tmp_path: Path) -> None:
    """Oracle: the solo run, bit for bit, for two runs sharing rotorbus channel `bench`: they pair
    with their own controllers by session and count each other's frames as foreign."""
    a, b = _run(tmp_path, "a", "--bus", "rotorbus:bench"), _run(tmp_path, "b", "--bus", "rotorbus:bench")
    ra, rb = _result(a), _result(b)
    for r, name in ((ra, "a"), (rb, "b")):
        assert r["bus"]["spec"] == "rotorbus:bench" and not r["bus"]["private_channel"]
        _same_as(solo, (r, tmp_path / f"{name}.mcap"))
    # (whether their loops overlapped depends on the machine's load; the frames of a pair that did
    # overlap are foreign to the other: test_two_pairs_on_one_named_channel_answer_only_their_own_master)
    assert ra["bus"]["session"] != rb["bus"]["session"]


@pytest.mark.slow
def test_run_next_to_a_foreign_sender_finishes_and_reports_it(solo, tmp_path: Path) -> None:
    """Oracle: the solo run, bit for bit, although another 'master' floods the channel with
    heartbeats and measurements of its own session; the run reports them before and after."""
    stop = threading.Event()

    def stranger() -> None:
        with RotorBus("busy") as bus:
            link = PlantLink(bus, CODEC, session=0xF00D, sample_rate=50.0)
            k = 0
            while not stop.is_set():
                link.send_status(PlantState.RUNNING, 50.0, k)
                link.send_measurement(sample(k))
                k += 1
                time.sleep(0.02)

    th = threading.Thread(target=stranger, daemon=True)
    th.start()
    try:
        time.sleep(0.5)
        proc = _run(tmp_path, "busy", "--bus", "rotorbus:busy")
        out, err = proc.communicate(timeout=900)
    finally:
        stop.set()
        th.join(10)
    assert proc.returncode == 0, err[-2000:]
    r = json.loads(out)
    assert "other traffic on this bus: sessions 0xF00D" in err
    assert r["bus"]["foreign_sessions"].get("0xF00D", 0) > 0
    assert any("0xF00D" in w for w in r["warnings"])
    _same_as(solo, (r, tmp_path / "busy.mcap"))


@pytest.mark.slow
def test_hil_pattern_controller_first_then_a_master_that_finds_it(solo, tmp_path: Path) -> None:
    """Oracle: the solo run, bit for bit — `rotor-cosim controller` started alone on a named
    channel, then `run --external-controller` pairs with it; the controller ends on STOP, exit 0."""
    ctrl = subprocess.Popen([str(Path(sys.executable).parent / "rotor-cosim"), "controller", "--bus", "rotorbus:hil",
                             "--gamma", "-8e13", "--force-limit", "1", "--sample-rate", "5000", "--json"],
                            cwd=REPO, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        r = _result(_run(tmp_path, "hil", "--bus", "rotorbus:hil", "--external-controller"))
        out, err = ctrl.communicate(timeout=30)
    finally:
        if ctrl.poll() is None:
            ctrl.kill()
            ctrl.wait()
    assert ctrl.returncode == 0, err
    assert "STOP" in json.loads(out.splitlines()[-1])["stop_reason"]
    _same_as(solo, (r, tmp_path / "hil.mcap"))


def _children(pid: int) -> list[int]:
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                stat = fh.read()
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
            out.append(int(entry))
    return out


@pytest.mark.slow
def test_sigkill_of_rotor_cosim_run_leaves_no_process_within_5_s(tmp_path: Path) -> None:
    """Oracle: the process table — every child of a `rotor-cosim run` (found by its parent PID
    while it runs) is gone within 5 s of SIGKILL to the run."""
    proc = subprocess.Popen([str(Path(sys.executable).parent / "rotor-cosim"), "run", "--duration", "60",
                             "--gamma", "-8e13", "--no-plots", "--log", str(tmp_path / "k.mcap")],
                            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 600
        kids: list[int] = []
        while time.monotonic() < deadline and proc.poll() is None:
            kids = [c for c in _children(proc.pid) if "controller" in Path(f"/proc/{c}/cmdline").read_text()]
            if kids:
                break
            time.sleep(0.2)
        assert kids, "the run never started its controller"
        time.sleep(2.0)  # into the loop
        kids = _children(proc.pid)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        left = [k for k in kids if _wait_gone(k, 5.0) is None]
        assert not left, f"children {left} of the killed run still run 5 s later"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
