"""``rotor-cosim check-controller``: conforming controllers pass every check, broken ones fail the checks of their
defect with a message that names the rule and the expected and observed values.

Oracles: the built-in controller (controller/, whose law, watchdog and E2E handling have their own tests) and the
C example controller (which gives the built-in's answers bit for bit, tests/test_c_controller.py) must pass every
check. Copies of the built-in controller with deliberate defects (tests/_conformance_fixtures.py) must fail
exactly the checks of their defects among those run; several independent defects share one controller and one
check run, so that the suite stays fast. The contract's own list of checks (docs/controller-contract.md,
section 8) must name exactly the registered checks.
"""

from __future__ import annotations

import json
import re
import sys
import time
from pathlib import Path

import pytest
from _conformance_fixtures import FMAX, GAMMA, RealTime, ThreadController, spec

from buscontract.busconfig import open_bus
from buscontract.codec import Codec
from buscontract.messages import Command
from controller.law import ControlLaw
from cosim.cli import main
from cosim.conformance.launcher import ProcessController, bus_environment
from cosim.conformance.registry import ORDER, all_checks, select
from cosim.conformance.runner import check_controller
from cosim.conformance.spec import MASTER_COMMAND_TIMEOUT_S
from tests._c_build import controller_binary, controller_with_defect, have_gcc

ROOT = Path(__file__).resolve().parent.parent
LAW_ARGS = ["--gamma", str(GAMMA), "--force-limit", str(FMAX), "--delay-samples", "2", "--watchdog-timeout", "0.4",
            "--heartbeat-timeout", "0.5"]


def _run(defects: tuple[str, ...], only: list[str], **kw):  # type: ignore[no-untyped-def]
    channel = f"chk-{'-'.join(defects)[:40] or 'none'}-{time.monotonic_ns() % 10**6}"
    bus = open_bus("rotorbus", channel)
    try:
        return check_controller(bus, spec(**kw), controller=ThreadController(channel, defects), only=only)
    finally:
        bus.shutdown()


def _failed(report) -> dict:  # type: ignore[no-untyped-def]
    return {r.name: r for r in report.results if not r.passed}


# (defects, the checks run, {failing check: fragments of its report line}); every other check run must pass
CASES = [
    (("wrong-sign",), ["law", "saturation"], {
        "law": ["expected ForceActuator1 = -0.001000 N, observed +0.001000 N"],
        "saturation": ["expected ForceActuator1 = -1.000000 N, observed +1.000000 N"]}),
    (("wrong-sign-slot2",), ["law"], {"law": ["expected ForceActuator2 = ", "N, observed "]}),
    (("ignores-crc",), ["e2e_bad_crc", "e2e_wrong_data_id"], {
        "e2e_bad_crc": ["a measurement with a bad CRC", "expected no command", "the frame was acted on"],
        "e2e_wrong_data_id": ["PlantStatus' data id", "expected no command"]}),
    (("no-watchdog",), ["watchdog"], {"watchdog": ["expected within [0.4, 0.9] s, observed none within 1.4 s"]}),
    (("failsafe-holds-force", "watchdog-empties-line", "repeats-failsafe"),
     ["failsafe_command", "watchdog_once", "watchdog_delay_line", "watchdog_recovery"], {
         "failsafe_command": ["expected force (0, 0) N, flags clear", "observed force (-0.0", "non-zero forces"],
         "watchdog_once": ["after the failsafe one: expected none, observed", "Failsafe=1"],
         "watchdog_delay_line": ["(recovery): expected ForceActuator1 = +0.054872 N, observed +0.000000 N",
                                 "must be kept (lock-step)"]}),
    (("late-reply",), ["reply_deadline"], {
        "reply_deadline": ["expected within 0.25 s (the lock-step master's command timeout), observed after 0.3"]}),
    (("answers-twice",), ["one_answer_per_measurement"], {
        "one_answer_per_measurement": ["expected exactly one, observed 2", "answered more than once"]}),
    (("every-other",), ["sampling_delay", "one_answer_per_measurement"], {
        "sampling_delay": ["expected a reply, observed none within 2 s (no frame came)"],
        "one_answer_per_measurement": ["observed none", "(every other one)"]}),
    (("acts-on-foreign",), ["foreign_session"], {
        "foreign_session": ["of session 0x", "expected no command", "the frame was acted on"]}),
    (("counter-before-session",), ["foreign_session"], {
        "foreign_session": ["RejectedCounter +", "checked the counter before the session"]}),
    (("ignores-version", "ignores-heartbeat-loss", "sigterm-exit-1"),
     ["contract_version", "heartbeat_loss", "signal_shutdown"], {
         "contract_version": ["PlantStatus of contract version 3: expected exit code 1 within 2 s, observed it kept "
                              "running"],
         "heartbeat_loss": ["expected within [0.5, 1] s of the last PlantStatus, observed none"],
         "signal_shutdown": ["after SIGTERM: expected exit code 0, observed exit code 1"]}),
    (("no-shutdown-status",), ["shutdown"], {"shutdown": ["expected SHUTDOWN within 3 s, observed none"]}),
    (("crc-swapped-id",), ["e2e_tx"], {
        "handshake": ["controller frames dropped", "the data id high byte first (11 20)"],
        "e2e_tx": ["with a wrong CRC", "computed 0x", "the received value is the CRC with the data id high byte "
                   "first"]}),
    (("crc-no-data-id",), ["e2e_tx"], {
        "handshake": ["dropped by the receive checks", "the CRC without the data id"],
        "e2e_tx": ["received 0x", "computed 0x", "over bytes 2..63, then the data id 0x1120 as 20 11"]}),
    (("frozen-counter",), ["sampling_delay", "e2e_tx"], {
        "sampling_delay": ["dropped by the receive checks", "E2E counter 0x00 repeats the previous frame's"],
        "e2e_tx": ["repeating the previous counter"]}),
    (("session-zero",), ["tx_frames"], {
        "handshake": ["it binds to PlantStatus INIT with PairRequest = 1 but keeps sending as unbound (session 0)"],
        "tx_frames": ["CmdSession 0x0000: the controller sends as unbound (session 0)"]}),
    (("command-before-first",), ["silent_before_first_measurement"], {
        "silent_before_first_measurement": ["expected none before the first measurement, observed one"]}),
    (("binds-without-pair-request",), ["pairing"], {
        "handshake": ["which did not ask for it"],
        "pairing": ["it bound to PlantStatus INIT without PairRequest"]}),
    (("delay-by-index", "dirty-unused-bits", "fed-by-dropped"),
     ["sample_index_gaps", "tx_unused_bits", "watchdog_ignores_dropped"], {
         "sample_index_gaps": ["after a gap in the indices", "counts law evaluations, not sample indices"],
         "tx_unused_bits": ["ActuatorCommand bits 115-127, 144-159 (unused): expected 0, observed bits 127 set"],
         "watchdog_ignores_dropped": ["observed none within", "they fed the watchdog"]}),
    (("remote-as-id", "own-kind-rejected", "classic-as-format", "unknown-id-as-dlc", "dlc-as-format"),
     ["e2e_remote_frame", "own_kind_ignored", "e2e_classic_frame", "e2e_unknown_id", "e2e_wrong_length",
      "status_rejected", "status_frames_ignored"], {
         "e2e_remote_frame": ["ControllerStatus.RejectedId: expected +0, observed +1"],
         "own_kind_ignored": ["ControllerStatus.RejectedId: expected +0, observed +2"],
         "e2e_classic_frame": ["ControllerStatus.RejectedDlc: expected +1, observed +0"],
         "e2e_unknown_id": ["ControllerStatus.RejectedDlc: expected +0, observed +1"],
         "e2e_wrong_length": ["ControllerStatus.RejectedDlc: expected +1, observed +0"],
         "status_rejected": ["expected RejectedFormat "],
         "status_frames_ignored": ["expected FramesIgnored "]}),
    (("repeat-accepted",), ["e2e_repeated_counter"], {
        "e2e_repeated_counter": ["a measurement repeating the previous counter", "expected no command",
                                 "the frame was acted on"]}),
    (("first-counter-after-255", "no-recovery", "wrong-delay"),
     ["e2e_first_counter", "sampling_delay", "watchdog_recovery"], {
         "e2e_first_counter": ["expected LostFrames +0, RejectedCounter +0, observed LostFrames +16"],
         "sampling_delay": ["expected delay 2, 2 samples (slots 1, 2), observed delay 1, 1 samples",
                            "later checks use the observed delay"],
         "watchdog_recovery": ["CtrlState after recovery: expected RUNNING, observed FAILSAFE"]}),
    (("extended-accepted",), ["e2e_extended_id"], {
        "e2e_extended_id": ["extended id 0x00000100", "expected no command", "acted on"]}),
    (("undefined-enum-as-stop",), ["e2e_undefined_enum"], {
        "e2e_undefined_enum": ["PlantState 7: expected it goes on, observed a SHUTDOWN status"]}),
    (("stops-on-paused",), ["plant_states_informational"], {
        "plant_states_informational": ["(PlantStatus PAUSED): expected a reply, observed none: the controller "
                                       "process ended"]}),
    (("slow-status",), ["status_rate"], {"status_rate": ["expected every 100 ms +- 20 %, observed median ",
                                                         "(3 frames in 1.0 s)"]}),
    # counting defects; the status's cut is pinned by its (right) LastSampleIndex, so an off-by-one shows
    (("frames-sent-commands-only", "received-accepted-only", "lost-not-counted"),
     ["status_frames_sent", "status_frames_received", "status_lost_frames", "e2e_skipped_counter", "e2e_bad_crc",
      "status_rejected", "status_frames_ignored", "status_control_samples", "status_last_sample_index"], {
         "status_frames_sent": ["expected FramesSent = ", "counted from the controller's own frames"],
         "status_frames_received": ["expected FramesReceived "],
         "status_lost_frames": ["expected LostFrames "],
         "e2e_skipped_counter": ["ControllerStatus.LostFrames: expected +2, observed +0"],
         "e2e_bad_crc": ["ControllerStatus.LostFrames: expected +1, observed +0"]}),
    (("stale-last-index", "duty-slots-swapped", "samples-count-failsafe", "deadline-misses-ticking", "mode-flips"),
     ["status_last_sample_index", "status_saturation_duty", "status_control_samples", "status_deadline_misses",
      "status_identity", "watchdog", "status_frames_sent"], {
         "status_last_sample_index": ["(the latest accepted measurement), observed"],
         "status_saturation_duty": ["expected SaturationDuty1 = "],
         "status_control_samples": ["expected ControlSamples "],
         "status_deadline_misses": ["(lock-step), observed"],
         "status_identity": ["expected CtrlMode LOCKSTEP, observed REALTIME"]}),
    (("state-always-running", "trips-not-counted"), ["status_state", "status_watchdog_trips", "watchdog"], {
        "status_state": ["expected CtrlState INIT, observed RUNNING"],
        "status_watchdog_trips": ["expected WatchdogTrips = 1, observed 0"],
        "watchdog": ["expected FAILSAFE, WatchdogTrips 1, observed RUNNING, WatchdogTrips 0"]}),
]


@pytest.mark.parametrize(("defects", "only", "failing"), CASES, ids=["+".join(c[0]) for c in CASES])
def test_a_broken_controller_fails_the_checks_of_its_defects(defects, only, failing):
    report = _run(defects, only, startup_timeout=1.0 if "crc" in defects[0] or "session" in defects[0] else 5.0)
    failed = _failed(report)
    assert set(failed) - {n for n, r in failed.items() if r.outcome == "not_run"} == set(failing), report.text()
    for name, fragments in failing.items():
        line = failed[name].line()
        for fragment in fragments:
            assert fragment in line, f"{fragment!r} not in:\n{line}"
    assert all(r.frame and r.expected and r.observed for r in failed.values() if r.outcome == "fail")


RT_LAW = ControlLaw.uniform(GAMMA, FMAX, 2, 200.0)
RT = {"law": RT_LAW, "mode": "realtime", "latency_budget": 2, "watchdog_timeout": None}  # 200 Hz: the checker
# streams from Python on a shared machine (and an in-thread controller shares its interpreter)
RT_ARGS = ["--mode", "realtime", "--sample-rate", "200", "--latency-budget", "2", "--watchdog-timeout", "0.1",
           "--max-late-fraction", "0.05"]  # a loaded machine stalls the checker's stream now and then


def _run_realtime(rt: RealTime, only: list[str]):  # type: ignore[no-untyped-def]
    channel = f"chk-rt-{time.monotonic_ns() % 10**6}"
    bus = open_bus("rotorbus", channel)
    try:
        return check_controller(bus, spec(**RT), controller=ThreadController(channel, realtime=rt), only=only)
    finally:
        bus.shutdown()


def test_builtin_realtime_controller_passes_every_check(capsys):
    code = main(["check-controller", "--controller", "builtin", *LAW_ARGS, *RT_ARGS, "--json"])
    report = json.loads(capsys.readouterr().out)
    checks = {c["name"]: c for c in report["checks"]}
    assert code == 0, [c for c in report["checks"] if not c["passed"]]
    assert "INIT, REALTIME" in checks["handshake"]["summary"]
    assert "delay line emptied (real time)" in checks["watchdog_delay_line"]["summary"]
    assert "later than 2 samples: latency median" in checks["reply_deadline"]["summary"]


@pytest.mark.skipif(not have_gcc(), reason="needs gcc and make")
def test_c_realtime_controller_passes_every_check_over_the_stdio_bridge(capsys):
    own = ["--mode", "realtime", "--sample-rate", "200", "--watchdog-timeout", "0.1"]  # not the master's budget
    program = f"{controller_binary()} --stdio " + " ".join([*LAW_ARGS, *own])
    code = main(["check-controller", "--controller-stdio", program, *LAW_ARGS, *RT_ARGS])
    out = capsys.readouterr().out
    assert code == 0, out


@pytest.mark.parametrize(("rt", "name", "fragments"), [
    (RealTime(RT_LAW, 0.1, extra_latency=0.015), "reply_deadline",
     ["expected before sample k + 2 starts (10 ms at 200 Hz), observed ", "samples later", "answers late"]),
    (RealTime(RT_LAW, 0.1, keeps_line=True), "watchdog_delay_line",
     ["(recovery): expected ForceActuator1 = +0.000000 N, observed ", "must be emptied (real time)"]),
], ids=["late", "keeps-the-delay-line"])
def test_a_broken_realtime_controller_fails_its_check(rt, name, fragments):
    report = _run_realtime(rt, [name])
    failed = _failed(report)
    assert set(failed) == {name}, report.text()
    for fragment in fragments:
        assert fragment in failed[name].line(), failed[name].line()


def test_every_defect_of_the_fixtures_is_caught():
    """No fixture defect goes unchecked: each one is in a case above (or the process cases below)."""
    from _conformance_fixtures import DEFECTS

    covered = {d for defects, _, _ in CASES for d in defects} | {"crash"}
    assert covered == set(DEFECTS)


@pytest.mark.slow  # the built-in controller's full run below is the oracle of the suite; this one the fixtures'
def test_the_correct_in_thread_controller_passes_every_check():
    report = _run((), [])
    assert report.passed, report.text()
    assert [r.name for r in report.results] == list(ORDER)


def test_builtin_controller_passes_every_check_json(capsys):
    code = main(["check-controller", "--controller", "builtin", *LAW_ARGS, "--json"])
    report = json.loads(capsys.readouterr().out)
    failed = [c for c in report["checks"] if not c["passed"]]
    assert code == 0 and report["passed"] and not failed, failed
    assert [c["name"] for c in report["checks"]] == list(ORDER)
    assert report["contract"] == "rotor-cosim bus contract 2"
    assert report["bus"].startswith("rotorbus channel 'check-controller-")  # the embedded bus, a private channel
    shutdown = next(c for c in report["checks"] if c["name"] == "shutdown")
    assert "process exit code 0" in shutdown["summary"]
    assert {c["name"] for c in report["checks"] if c["skipped"]} == set()


def test_builtin_controller_with_its_own_law_per_slot_passes(capsys):
    slot2 = ["--gamma2", "-3e13", "--force-limit2", "0.5", "--delay-samples2", "4"]
    code = main(["check-controller", "--controller", "builtin", *LAW_ARGS, *slot2, "--checks",
                 "sampling_delay,law,saturation,sample_index_gaps,watchdog_delay_line,status_saturation_duty"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "(slot 2: gamma = -3e+13 N/m^3, F_max = 0.5 N, delay 4)" in out.splitlines()[0]
    assert "2 and 4 samples (slots 1, 2)" in out


@pytest.mark.skipif(not have_gcc(), reason="needs gcc and make")
def test_c_controller_passes_every_check_over_the_stdio_bridge(capsys):
    program = f"{controller_binary()} --stdio --sample-rate 5000 " + " ".join(LAW_ARGS)
    code = main(["check-controller", "--controller-stdio", program, *LAW_ARGS])
    out = capsys.readouterr().out
    assert code == 0, out
    n = len(ORDER)
    assert out.rstrip().splitlines()[-1].startswith(f"{n} checks: {n} passed, 0 failed"), out


@pytest.mark.slow  # two gcc builds; the in-thread cases above show the same diagnoses
@pytest.mark.skipif(not have_gcc(), reason="needs gcc and make")
@pytest.mark.parametrize(("defect", "fragments"), [
    ("CRC_SWAPPED_ID", ["with a wrong CRC", "computed 0x", "the data id high byte first (11 20)"]),
    ("FROZEN_COUNTER", ["repeating the previous counter", "E2E counter 0x00 repeats the previous frame's"]),
])
def test_the_c_controller_built_with_an_e2e_defect_fails_e2e_tx(defect, fragments, capsys):
    program = f"{controller_with_defect(defect)} --stdio --sample-rate 5000 " + " ".join(LAW_ARGS)
    code = main(["check-controller", "--controller-stdio", program, *LAW_ARGS, "--startup-timeout", "2",
                 "--checks", "e2e_tx", "--json"])
    report = json.loads(capsys.readouterr().out)
    e2e_tx = next(c for c in report["checks"] if c["name"] == "e2e_tx")
    assert code == 1 and not e2e_tx["passed"]
    line = " ".join([e2e_tx["observed"], *e2e_tx["details"]])
    for fragment in fragments:
        assert fragment in line, line


def test_a_crashing_controller_shows_its_exit_status_and_stderr(monkeypatch):
    channel = f"chk-crash-{time.monotonic_ns() % 10**6}"
    monkeypatch.setenv("PYTHONPATH", str(ROOT))
    bus = open_bus("rotorbus", channel)
    ctrl = ProcessController([sys.executable, str(ROOT / "tests" / "_broken_controller.py"), "crash"],
                             bus_environment("rotorbus", channel))
    try:
        report = check_controller(bus, spec(), controller=ctrl, only=["saturation", "watchdog"])
    finally:
        bus.shutdown()
    sat = report.result("saturation")
    assert not sat.passed and "observed none: the controller process ended" in sat.line()
    assert sat.details[0] == "the controller process exited with status 1; its stderr ends:"
    assert "SignalRangeError: ActuatorCommand.ForceActuator1 = " in sat.details[-1]
    wd = report.result("watchdog")
    assert wd.outcome == "not_run" and wd.summary == "the controller process exited with status 1"


def test_a_controller_that_exits_at_once_is_named_with_its_status_and_stderr_at_once(tmp_path, capsys):
    script = tmp_path / "exits.py"
    script.write_text("import sys\nsys.stderr.write('rotor_ctrl: error: no CAN interface vcan7\\n')\nsys.exit(3)\n")
    t0 = time.monotonic()
    code = main(["check-controller", "--controller", f"{sys.executable} {script}", *LAW_ARGS, "--checks", "law"])
    assert code == 1 and time.monotonic() - t0 < 5.0  # not after the 10 s start-up timeout
    lines = capsys.readouterr().out.splitlines()
    assert lines[1].startswith("FAIL handshake") and "the controller process ended before it answered" in lines[1]
    assert lines[2].strip() == "the controller process exited with status 3; its stderr ends:"
    assert lines[3].strip() == "| rotor_ctrl: error: no CAN interface vcan7"


def test_nothing_on_the_bus_is_one_line_and_exit_1(capsys):
    code = main(["check-controller", "--bus", "rotorbus:chk-nobody", *LAW_ARGS, "--startup-timeout", "0.3"])
    out = capsys.readouterr().out.strip().splitlines()
    assert code == 1 and len(out) == 1, out
    assert out[0].startswith("no controller answered on rotorbus channel 'chk-nobody'") and "within 0.3 s" in out[0]
    assert "--controller 'python -m controller --gamma -8e+13 --force-limit 1'" in out[0]
    assert "`rotor-cosim controller --gamma -8e+13 --force-limit 1 --bus rotorbus:chk-nobody`" in out[0]


@pytest.mark.parametrize(("argv", "message"), [
    (["--gamma", "-8e13", "--force-limit", "500"], "force_limit must be in (0, 134.217727] N"),
    (["--gamma", "1e13", "--force-limit", "1"], "gamma must be a finite number in [-1e+16, 0]"),
    (["--gamma", "-8e13", "--force-limit", "1", "--status-period", "0"], "status_period must be in (0, 10] s"),
    (["--gamma", "-8e13", "--force-limit", "1", "--session", "0"], "session must be in [1, 65535], got 0"),
    (["--gamma", "-8e13", "--force-limit", "1", "--latency-budget", "0"], "latency_budget must be an integer in [1, "
                                                                          "1000] samples, got 0"),
    (["--gamma", "-8e13", "--force-limit", "1", "--checks", "law,nope"], "--checks: unknown check 'nope'"),
    (["--gamma", "-8e13", "--force-limit", "1", "--controller", ""], "--controller needs a program to run"),
])
def test_bad_input_is_one_line_and_exit_2(argv, message, capsys):
    assert main(["check-controller", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rotor-cosim check-controller: error: ") and message in err and "\n" not in err, err


def test_a_controller_of_another_contract_version_fails_the_handshake():
    channel = f"chk-version-{time.monotonic_ns() % 10**6}"
    bus = open_bus("rotorbus", channel)
    try:  # built on a later contract: its ControllerStatus says CtrlContractVersion 3
        report = check_controller(bus, spec(startup_timeout=1.0),
                                  controller=ThreadController(channel, version=3), only=["law"])
    finally:
        bus.shutdown()
    hs = report.result("handshake")
    assert not hs.passed and hs.frame == "contract version", hs
    assert hs.observed == "the sender of ControllerStatus speaks bus contract version 3, this side version 2", hs
    assert report.result("law").outcome == "not_run"


def test_checker_given_a_session_leaves_a_free_controller_on_the_bus_alone():
    """A bound controller is checked while a free one listens on the same channel: with a session given the checker
    sends no PairRequest, so the free one stays unbound (else it would answer as well)."""
    channel = f"chk-two-{time.monotonic_ns() % 10**6}"
    bus = open_bus("rotorbus", channel)
    free = ThreadController(channel)
    free.start()
    try:
        report = check_controller(bus, spec(session=0x0BB8), controller=ThreadController(channel, session=0x0BB8),
                                  only=["pairing", "law", "e2e_bad_crc", "status_frames_sent",
                                        "status_frames_ignored", "status_frames_received"])
        assert free.loop.session == 0 and free.loop.stats.commands_sent == 0
    finally:
        free.stop()
        bus.shutdown()
    assert report.passed, report.text()
    assert report.result("pairing").skipped
    assert "at least: other traffic on this bus" in report.result("status_frames_ignored").summary


@pytest.mark.skipif(not have_gcc(), reason="needs gcc and make")
def test_cli_session_option_checks_a_bound_c_controller(capsys):
    program = f"{controller_binary()} --stdio --sample-rate 5000 --session 513 " + " ".join(LAW_ARGS)
    code = main(["check-controller", "--controller-stdio", program, *LAW_ARGS, "--session", "513",
                 "--checks", "law,shutdown,heartbeat_loss"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "ControllerStatus of session 0x0201" in out


def test_the_contracts_list_of_checks_is_the_registry():
    """docs/controller-contract.md, section 8, lists every check once, in the registry's order, and no other."""
    text = (ROOT / "docs" / "controller-contract.md").read_text(encoding="utf-8")
    block = text.split("<!-- checks -->")[1].split("<!-- /checks -->")[0]
    listed = re.findall(r"^\d+\. `([a-z0-9_]+)` \(section ([^)]+)\): (.*)\.$", block, flags=re.M)
    assert [name for name, _, _ in listed] == list(ORDER)
    registered = {c.name: c for c in all_checks()}
    for name, section, rule in listed:  # the same section and rule in both
        assert (section, rule) == (registered[name].section, registered[name].rule), name


def test_list_checks_names_each_check_with_its_rule(capsys):
    assert main(["check-controller", "--gamma", "-8e13", "--force-limit", "1", "--list-checks"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [ln.split()[0] for ln in lines] == list(ORDER)
    assert lines[0].startswith("handshake") and "(section 6a)" in lines[0]


def test_selecting_checks_brings_what_they_need():
    names = [c.name for c in select(["watchdog_recovery"])]
    assert names == ["handshake", "watchdog", "watchdog_recovery"]
    with pytest.raises(ValueError, match="unknown check 'nope'; the checks are: handshake, pairing"):
        select(["nope"])


def test_the_checkers_master_deadline_is_the_runs():
    from cosim.run.setup import RunConfig

    assert RunConfig.__dataclass_fields__["command_timeout_s"].default == MASTER_COMMAND_TIMEOUT_S


def test_the_crc_diagnosis_names_each_wrong_variant():
    from cosim.conformance.diagnose import crc_diagnosis, crc_variants

    codec = Codec()
    spec_ = codec.command
    data = bytearray(codec.encode_command(Command(7, (0.5, -0.25)), 3))
    right = data[0] | data[1] << 8
    for what, crc in crc_variants(bytes(data), spec_, codec).items():
        if crc == right:
            continue  # a variant that happens to coincide says nothing
        bad = bytearray(data)
        bad[0], bad[1] = crc & 0xFF, crc >> 8
        text = crc_diagnosis(bytes(bad), spec_, codec)
        assert f"received 0x{crc:04X}, computed 0x{right:04X}" in text and text.endswith(what), text
