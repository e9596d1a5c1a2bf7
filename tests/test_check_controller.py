"""``rotor-cosim check-controller`` on the embedded bus: conforming controllers pass, broken ones fail the right checks.

Oracles: the built-in controller (controller/, whose law, watchdog and E2E handling have their own tests)
must pass every check; three deliberately broken copies of it -- the law with the wrong sign, a receiver
that ignores the E2E CRC, no watchdog -- must fail exactly the checks of their flaw and pass the others.
The C example controller, bridged onto the bus over stdio, must pass every check too.
"""

from __future__ import annotations

import contextlib
import json
import threading

import can
import pytest

from buscontract import e2e
from buscontract.busconfig import open_bus
from buscontract.codec import Codec
from controller.core import CoreConfig, Mode
from controller.law import ControlLaw
from controller.process import ControllerLoop, LoopConfig
from cosim.cli import main
from cosim.conformance.checker import Checker, ControllerSpec, check_controller
from cosim.conformance.stdio_bridge import StdioBridge
from tests._c_build import controller_binary, have_gcc

GAMMA, FMAX, DELAY, WATCHDOG = -8e13, 1.0, 2, 0.4
LAW_ARGS = ["--gamma", str(GAMMA), "--force-limit", str(FMAX), "--delay-samples", str(DELAY),
            "--watchdog-timeout", str(WATCHDOG)]


class _CrcBlindCodec(Codec):
    """Accepts any CRC: recomputes it before the real checks."""

    def validate(self, msg: can.Message):
        spec = None if msg.is_extended_id else self.spec_for_id(msg.arbitration_id)
        if spec is not None and len(msg.data) == spec.length:
            data = e2e.apply_profile5(bytearray(msg.data), spec.data_id)  # pretend the CRC was right
            msg = can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False, is_fd=msg.is_fd,
                              bitrate_switch=msg.bitrate_switch, data=data, check=False)
        return super().validate(msg)


def _broken_loop(flaw: str, bus: can.BusABC, session: int | None = None) -> ControllerLoop:
    """The built-in controller's loop with one flaw ("none": none), free or bound to ``session``."""
    law = ControlLaw.uniform(GAMMA, FMAX, DELAY, 5000.0)
    config = LoopConfig(CoreConfig(law, Mode.LOCKSTEP, WATCHDOG), 0.1, session)
    loop = ControllerLoop(bus, config, codec=_CrcBlindCodec() if flaw == "ignores-crc" else None)
    if flaw == "wrong-sign":
        loop.core.law._g1 = loop.core.law._g2 = -GAMMA  # both actuator slots
    elif flaw == "no-watchdog":
        loop.core.poll_watchdog = lambda now: None
    return loop


@contextlib.contextmanager
def _loops_on(channel: str, *loops: tuple[str, int | None], version: int | None = None):
    """Controller loops (flaw, session) running in threads on a rotorbus channel; yields the checker's bus."""
    buses = [open_bus("rotorbus", channel) for _ in loops]
    bus = open_bus("rotorbus", channel)
    running = [_broken_loop(flaw, b, session) for (flaw, session), b in zip(loops, buses, strict=True)]
    threads = [threading.Thread(target=loop.run, daemon=True) for loop in running]
    for loop, thread in zip(running, threads, strict=True):
        if version is not None:
            loop.version = version
        thread.start()
    try:
        yield bus, running
    finally:
        for loop, thread in zip(running, threads, strict=True):
            loop.stop.set("test over")
            thread.join(5.0)
        for b in (bus, *buses):
            b.shutdown()


def _check(bus: can.BusABC, startup_timeout: float = 5.0, session: int | None = None):
    return check_controller(bus, ControllerSpec(GAMMA, FMAX, DELAY, watchdog_timeout=WATCHDOG,
                                                startup_timeout=startup_timeout), session=session)


@pytest.mark.parametrize(("flaw", "failing"), [
    ("wrong-sign", {"law", "saturation"}),
    ("ignores-crc", {"e2e_bad_crc", "e2e_wrong_data_id"}),
    ("no-watchdog", {"watchdog"}),
])
def test_a_broken_controller_fails_the_checks_of_its_flaw(flaw, failing):
    with _loops_on(f"chk-{flaw}", (flaw, None)) as (bus, _):
        report = _check(bus)
    failed = {r.name for r in report.results if not r.passed}
    assert failed == failing, report.text()
    assert {r.name for r in report.results} == set(Checker.ALL)
    first = next(r for r in report.results if not r.passed)
    assert first.frame.startswith("ActuatorCommand") and first.expected and first.observed, first
    if flaw == "wrong-sign":
        law = report.result("law")
        assert "ForceActuator" in law.expected and law.expected.split("= ")[1][0] != law.observed[0], law


def test_builtin_controller_passes_every_check_json(capsys):
    code = main(["check-controller", "--controller", "builtin", *LAW_ARGS, "--json"])
    report = json.loads(capsys.readouterr().out)
    failed = [c for c in report["checks"] if not c["passed"]]
    assert code == 0 and report["passed"] and not failed, failed
    assert [c["name"] for c in report["checks"]] == list(Checker.ALL)
    assert report["contract"] == "rotor-cosim bus contract 2"
    assert report["bus"].startswith("rotorbus channel 'check-controller-")  # the embedded bus, a private channel
    assert "exit code 0" in report["checks"][-1]["summary"]


@pytest.mark.skipif(not have_gcc(), reason="needs gcc and make")
def test_c_controller_passes_every_check_over_the_stdio_bridge(capsys):
    binary = controller_binary()
    program = f"{binary} --stdio --sample-rate 5000 " + " ".join(LAW_ARGS)
    code = main(["check-controller", "--controller-stdio", program, *LAW_ARGS])
    out = capsys.readouterr().out
    assert code == 0, out
    assert out.rstrip().splitlines()[-1].startswith(f"{len(Checker.ALL)} checks: {len(Checker.ALL)} passed, 0 failed")


def test_nothing_listening_fails_the_handshake_and_skips_the_rest(capsys):
    code = main(["check-controller", "--bus", "rotorbus:chk-nobody", "--gamma", "-8e13", "--force-limit", "1",
                 "--startup-timeout", "0.3"])
    lines = capsys.readouterr().out.splitlines()
    assert code == 1
    assert lines[1].startswith("FAIL handshake") and "ControllerStatus: expected a frame within 0.3 s" in lines[1]
    assert all(line.startswith("FAIL") and "not run" in line for line in lines[2:-1])


@pytest.mark.parametrize(("argv", "message"), [
    (["--gamma", "-8e13", "--force-limit", "500"], "force_limit must be in (0, 134.217727] N"),
    (["--gamma", "1e13", "--force-limit", "1"], "gamma must be a finite number in [-1e+16, 0]"),
    (["--gamma", "-8e13", "--force-limit", "1", "--status-period", "0"], "status_period must be in (0, 10] s"),
    (["--gamma", "-8e13", "--force-limit", "1", "--session", "0"], "--session must be in [1, 65535], got 0"),
])
def test_bad_input_is_one_line_and_exit_2(argv, message, capsys):
    assert main(["check-controller", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rotor-cosim check-controller: error: ") and message in err and "\n" not in err


def test_a_controller_of_another_contract_version_fails_the_handshake():
    # built on a later contract: its ControllerStatus says CtrlContractVersion 3
    with _loops_on("chk-version", ("none", None), version=3) as (bus, _):
        report = _check(bus, startup_timeout=1.0)
    hs = report.result("handshake")
    assert not hs.passed and hs.frame == "contract version", hs
    assert hs.observed == "the sender of ControllerStatus speaks bus contract version 3, this side version 2", hs
    assert all(not r.passed and r.summary == "not run" for r in report.results[1:])


def test_checker_given_a_session_leaves_a_free_controller_on_the_bus_alone():
    """A bound controller is checked while a free one listens on the same channel: with a session given
    the checker sends no PairRequest, so the free one stays unbound (else it would answer as well)."""
    with _loops_on("chk-two", ("none", 0x0BB8), ("none", None)) as (bus, (bound, free)):
        report = _check(bus, session=0x0BB8)
        assert free.session == 0 and free.stats.commands_sent == 0
    assert report.passed, report.text()
    assert bound.session == 0x0BB8


@pytest.mark.skipif(not have_gcc(), reason="needs gcc and make")
def test_a_bound_c_controller_passes_when_the_checker_uses_its_session():
    channel = "chk-bound-c"
    ctrl_bus, bus = open_bus("rotorbus", channel), open_bus("rotorbus", channel)
    argv = [str(controller_binary()), "--stdio", "--sample-rate", "5000", *LAW_ARGS, "--session", "4660"]
    bridge = StdioBridge(argv, ctrl_bus).start()
    try:
        report = check_controller(bus, ControllerSpec(GAMMA, FMAX, DELAY, watchdog_timeout=WATCHDOG,
                                                      startup_timeout=5.0), session=4660)
        bridge.proc.wait(timeout=5)
    finally:
        code = bridge.stop()
        bus.shutdown()
        ctrl_bus.shutdown()
    assert report.passed, report.text()
    assert "session 0x1234" in report.result("handshake").summary
    assert code == 0 and '"session": "0x1234"' in bridge.stderr


@pytest.mark.skipif(not have_gcc(), reason="needs gcc and make")
def test_cli_session_option_checks_a_bound_c_controller(capsys):
    program = f"{controller_binary()} --stdio --sample-rate 5000 --session 513 " + " ".join(LAW_ARGS)
    code = main(["check-controller", "--controller-stdio", program, *LAW_ARGS, "--session", "513"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "ControllerStatus of session 0x0201" in out
