"""The controller as a separate process on the embedded bus: lock-step, real time, shutdown."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _bus_fixtures import REPO, bus_dir, finish

from buscontract.codec import Codec
from buscontract.endpoint import PlantLink
from buscontract.messages import (
    Command,
    ControllerState,
    ControllerStatus,
    Measurement,
    PlantState,
)
from buscontract.rotorbus import RotorBus
from controller import cli
from controller.launch import ControllerOptions, ControllerProcess
from controller.law import ControlLaw, CubicLaw

__all__ = ["bus_dir"]
CODEC = Codec()
GAMMA, FMAX = -8e13, 50.0


def options(channel: str, **kw: object) -> ControllerOptions:
    law = kw.pop("law", ControlLaw.uniform(GAMMA, FMAX, 3, 5000.0))
    base = {"bus_interface": "rotorbus", "bus_channel": channel, "status_period": 0.05}
    base.update(kw)
    return ControllerOptions(law, **base)  # type: ignore[arg-type]


def expected_command(law: CubicLaw, m: Measurement, session: int) -> Command:
    """What the controller must answer: law on the quantized sample, then quantized."""
    mq = CODEC.decode(CODEC.measurement, CODEC.encode_measurement(m, 0))
    out = law.step(*mq.u_yf)
    cmd = Command(m.sample_index, out.force, out.saturated, False, session)
    return CODEC.decode(CODEC.command, CODEC.encode_command(cmd, 0))  # type: ignore[return-value]


def drain(link: PlantLink, seconds: float) -> tuple[list[Command], list[ControllerStatus]]:
    cmds, stats = [], []
    deadline = time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        p = link.endpoint.receive(left)
        if isinstance(p, Command):
            cmds.append(p)
        elif isinstance(p, ControllerStatus):
            stats.append(p)
    return cmds, stats


def sample(k: int) -> Measurement:
    return Measurement(k, (1.2e-4 * math.sin(0.05 * k), -7e-5 * math.cos(0.03 * k)), 150.0)


def test_lockstep_answers_n_frames_with_exactly_n_commands(bus_dir: Path) -> None:
    """Oracle: in-process CubicLaw on the same quantized samples — bit-identical commands,
    exactly one per measurement, none extra; SIGTERM ends it with a SHUTDOWN status."""
    n = 400
    with RotorBus("ls") as bus:
        link = PlantLink(bus, CODEC)
        cp = ControllerProcess(options("ls")).start()  # unbound: pairs on request
        try:
            assert link.wait_for_controller(10.0, pair=True).state is ControllerState.INIT
            law = CubicLaw(ControlLaw.uniform(GAMMA, FMAX, 3, 5000.0))
            for k in range(n):
                m = sample(k)
                assert link.exchange(m, timeout=5.0) == expected_command(law, m, link.session)
            stats = cp.stop(signal.SIGTERM)
        finally:
            cp.__exit__(None, None, None)
        extra, statuses = drain(link, 0.3)
    assert extra == [] and link.unsolicited == 0
    assert statuses[-1].state is ControllerState.SHUTDOWN
    assert stats["commands_sent"] == n and stats["control_samples"] == n
    # every frame the master sent: n measurements and its heartbeats, the first of them (the
    # pairing request) foreign to the still unbound controller
    # (heartbeats sent before the controller's bus was open reached no one, and on a quiet machine
    # the n exchanges can end before the next 100-ms heartbeat: none after the pairing is accepted)
    assert n <= stats["frames_accepted"] <= stats["frames_accepted"] + stats["frames_foreign"] \
        <= n + link.heartbeats
    assert stats["frames_foreign"] >= 1 and stats["rejected_total"] == 0
    assert stats["session"] == f"0x{link.session:04X}"
    assert stats["lost_frames"] == 0 and stats["stop_reason"] == "SIGTERM"
    assert statuses[-1].control_samples == n and statuses[-1].last_sample_index == n - 1
    assert 0 < stats["saturation_duty"][0] < 1 and stats["saturation_duty"][1] == 0
    assert cp.returncode == 0


@pytest.mark.parametrize("path", ["python", "compiled"])
def test_statistics_say_which_frame_path_gc_and_scheduling_the_loop_had(bus_dir: Path, path: str,
                                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """Oracle: the in-process law on both frame paths (bit-identical answers); the statistics name the path
    taken, the paused collector, and what the OS granted of SCHED_FIFO and the CPU (granted or not, said)."""
    import os

    from buscontract import fastpath

    if path == "compiled" and (why := fastpath.unavailable()) is not None:
        pytest.skip(why)
    monkeypatch.setenv("ROTORBUS_FRAME_PATH", path)
    cpu = max(os.sched_getaffinity(0))
    with RotorBus("fp") as bus:
        link = PlantLink(bus, CODEC)
        assert link.endpoint.frame_path == path
        cp = ControllerProcess(options("fp", session=link.session, rt_priority=5, cpu=cpu)).start()
        try:
            link.wait_for_controller(20.0, alive=cp.alive)
            law = CubicLaw(ControlLaw.uniform(GAMMA, FMAX, 3, 5000.0))
            for k in range(100):
                assert link.exchange(sample(k), timeout=5.0) == expected_command(law, sample(k), link.session)
            stats = cp.stop(signal.SIGTERM)
        finally:
            cp.__exit__(None, None, None)
    assert stats["frame_path"] == path and stats["gc_paused"] is True and stats["commands_sent"] == 100
    sch = stats["scheduling"]
    assert (sch["requested_priority"], sch["requested_cpu"]) == (5, cpu)
    assert sch["fifo_granted"] == (sch["policy"] == "SCHED_FIFO" and sch["priority"] == 5)
    assert sch["fifo_granted"] or any("SCHED_FIFO priority 5 not granted" in n for n in sch["notes"])
    assert sch["affinity_granted"] == (sch["cpu"] == cpu)


def test_sigint_clean_shutdown_writes_stats_json(bus_dir: Path, tmp_path: Path) -> None:
    """Oracle: shutdown contract — SIGINT gives exit 0, a final status frame, JSON stats."""
    out = tmp_path / "stats.json"
    with RotorBus("si") as bus:
        link = PlantLink(bus, CODEC)
        law = ControlLaw.uniform(GAMMA, FMAX, 0, 5000.0)
        with ControllerProcess(options("si", session=link.session, stats_json=out, law=law)) as cp:
            link.wait_for_controller(10.0)
            link.exchange(sample(0), timeout=5.0)
            stats = cp.stop(signal.SIGINT)
        _, statuses = drain(link, 0.2)
    assert cp.returncode == 0 and stats["stop_reason"] == "SIGINT"
    assert json.loads(out.read_text()) == stats
    assert statuses and statuses[-1].state is ControllerState.SHUTDOWN


def test_live_bad_frames_counted_and_plant_stop_ends_the_process(bus_dir: Path) -> None:
    """Oracle: reject counting over a real bus; PlantStatus STOP makes the process exit 0."""
    with RotorBus("bad") as bus:
        link = PlantLink(bus, CODEC)
        law = ControlLaw.uniform(GAMMA, FMAX, 0, 5000.0)
        with ControllerProcess(options("bad", session=link.session, law=law)) as cp:
            link.wait_for_controller(10.0)
            good = link.endpoint.encode(sample(0))
            corrupt = link.endpoint.encode(sample(1))
            corrupt.data[6] ^= 0xFF
            bus.send(corrupt)
            bus.send(type(good)(arbitration_id=0x7AB, is_extended_id=False, data=b"junk"))
            bus.send(good)
            assert link.wait_command(0, timeout=5.0).sample_index == 0
            link.send_status(PlantState.STOP, 5000.0, 1)
            assert cp.proc is not None and cp.proc.wait(10.0) == 0
            stats = cp.stop()
    assert stats["rejected"]["crc"] == 1 and stats["rejected"]["unknown_id"] == 1
    assert stats["commands_sent"] == 1 and "STOP" in stats["stop_reason"]


def test_realtime_mode_watchdog_trips_and_recovers(bus_dir: Path) -> None:
    """Oracle: real-time contract, generous tolerances — every measurement answered at once; one
    failsafe command about 0.2 s after measurements stop; normal forces when they return."""
    rate, timeout = 500.0, 0.2
    with RotorBus("rt") as bus:
        link = PlantLink(bus, CODEC)
        opts = options("rt", session=link.session, mode="realtime", watchdog_timeout=timeout,
                       law=ControlLaw.uniform(GAMMA, FMAX, 0, rate))
        with ControllerProcess(opts) as cp:
            link.wait_for_controller(10.0)
            log: list[tuple[float, Command]] = []

            def phase(seconds: float, send: bool) -> float:
                end = time.monotonic() + seconds
                last = 0.0
                while time.monotonic() < end:
                    if send:
                        link.send_measurement(Measurement(1, (5e-5, -5e-5), 100.0))
                        last = time.monotonic()
                    p = link.endpoint.receive(0.002)
                    while p is not None:
                        if isinstance(p, Command):
                            log.append((time.monotonic(), p))
                        p = link.endpoint.receive(0.0)
                return last

            t_last = phase(0.5, True)
            phase(0.8, False)
            t_resume = time.monotonic()
            phase(0.5, True)
            stats = cp.stop()
    running = [c for t, c in log if t < t_last and not c.failsafe]
    assert running and all(c.force == pytest.approx((-10.0, 10.0), abs=1e-5) for c in running)
    first_fs = next(t for t, c in log if t > t_last and c.failsafe)
    assert 0.5 * timeout < first_fs - t_last < timeout + 0.5
    back = next(t for t, c in log if t > t_resume and not c.failsafe)
    assert back - t_resume < 0.3
    assert stats["watchdog_trips"] == 1 and stats["watchdog_recoveries"] == 1
    assert stats["commands_sent"] > 0.3 * rate * 1.8
    assert isinstance(stats["deadline_misses"], int)


@pytest.mark.parametrize(
    ("argv", "message"),
    [(["--gamma", "5", "--force-limit", "10", "--sample-rate", "100"],
      "argument --gamma: must be a finite number in [-1e+16, 0] N/m^3"),
     (["--gamma", "abc", "--force-limit", "10", "--sample-rate", "100"], "argument --gamma: must be a finite number"),
     (["--gamma", "-1e13", "--force-limit", "500", "--sample-rate", "100"],
      "argument --force-limit: must be in (0, 134.217727] N"),
     (["--gamma", "-1e13", "--force-limit", "5", "--sample-rate", "0"],
      "argument --sample-rate: must be in [10, 20000] Hz"),
     (["--gamma", "-1e13", "--force-limit", "5", "--sample-rate", "10", "--delay-samples", "-2"],
      "argument --delay-samples: must be an integer in [0, 1000]"),
     (["--gamma", "-1e13", "--force-limit", "5", "--sample-rate", "10", "--mode", "fast"],
      "invalid choice: 'fast'"),
     (["--gamma", "-1e13", "--force-limit", "5", "--sample-rate", "10", "--watchdog-timeout",
       "0"], "argument --watchdog-timeout: must be a number in (0, 3600] s"),
     (["--gamma", "-1e13", "--force-limit", "5", "--sample-rate", "10", "--bus-interface",
       "nosuch"], "--bus-interface 'nosuch' is unknown; allowed:"),
     (["--gamma", "-1e13", "--force-limit", "5", "--sample-rate", "10", "--bus", "rotorbus:a",
       "--bus-channel", "b"], "--bus cannot be combined"),
     (["--gamma", "-1e13", "--force-limit", "5", "--sample-rate", "10", "--stats-json",
       "/nonexistent/dir/s.json"], "--stats-json directory")],
)
def test_bad_cli_input_exits_2_naming_the_parameter(argv: list[str], message: str,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    """Oracle: CLI standard — exit 2 and a message naming the parameter and its range."""
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_bad_cli_input_in_a_real_process_has_no_traceback() -> None:
    """Oracle: CLI standard, end to end — `python -m controller` exits 2 without traceback."""
    proc = subprocess.Popen([sys.executable, "-m", "controller", "--gamma", "1", "--force-limit",
                             "10", "--sample-rate", "100"], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    _, err = finish(proc)
    assert proc.returncode == 2 and "argument --gamma: must be" in err and "Traceback" not in err


def test_socketcan_unavailable_is_a_runtime_error_not_a_traceback(capsys) -> None:  # noqa: ANN001
    """Oracle: facts.md errno 97 — exit 1 with the reason when SocketCAN cannot be opened."""
    import socket

    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError:
        pass
    else:
        pytest.skip("this machine has AF_CAN; the error path cannot be exercised")
    saved = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    try:
        code = cli.main(["--gamma", "-1e13", "--force-limit", "5", "--sample-rate", "10",
                         "--bus", "socketcan:vcan0"])
    finally:
        signal.signal(signal.SIGINT, saved[0])
        signal.signal(signal.SIGTERM, saved[1])
    err = capsys.readouterr().err
    assert code == 1 and "Errno 97" in err and "rotorbus" in err and "Traceback" not in err


def test_controller_does_not_import_plant_cosim_or_fmu_export() -> None:
    """Oracle: issue requirement — the controller depends only on buscontract and itself."""
    code = ("import sys, controller.cli, controller.launch, controller.__main__\n"
            "print(sorted(m for m in sys.modules "
            "if m.split('.')[0] in ('plant', 'cosim', 'fmu_export')))")
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    out, err = finish(proc)
    assert proc.returncode == 0, err
    assert out.strip() == "[]"


def test_no_ring_left_after_a_controller_run(bus_dir: Path) -> None:
    """Oracle: lifetime — after master and controller close, the channel's ring file goes."""
    with RotorBus("gone") as bus:
        link = PlantLink(bus, CODEC)
        with ControllerProcess(options("gone", session=link.session)) as cp:
            link.wait_for_controller(10.0)
            cp.stop()
    assert not (bus_dir / "gone.ring").exists()
