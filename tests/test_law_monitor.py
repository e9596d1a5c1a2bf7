"""cosim.conformance.law_monitor: the online law check a run's loop feeds every sample.

Oracles: the built-in controller's core (controller.core, which the process equals bit for bit) driven through
the DBC codec as a run does, whose every command the monitor must find right (0 differences), and the same core
with slot 2's gain of the wrong sign, whose differing commands are counted independently here (those whose
slot-2 force is not zero). The monitor's DBC scales are held to rotor.dbc.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from buscontract.codec import Codec
from buscontract.messages import Command, Measurement
from controller.core import ControllerCore, CoreConfig, Mode
from controller.law import ControlLaw, CubicLaw, SlotLaw
from cosim.conformance.law_monitor import F_SCALE, U_SCALE, LawMonitor

CODEC = Codec()
LAW = ControlLaw((SlotLaw(-8e13, 1.0, 2), SlotLaw(-3e13, 0.5, 4)), 5000.0)  # each slot its own law and delay


def _run(n: int, law: ControlLaw = LAW, wrong_sign_slot2: bool = False, seed: int = 3):
    """(measured u as sent, commands as received) of the built-in core for n random samples across saturation."""
    core = ControllerCore(CoreConfig(law, Mode.LOCKSTEP))
    if wrong_sign_slot2:
        core.law._g2 = -core.law._g2  # noqa: SLF001
    u = np.random.default_rng(seed).uniform(-4e-5, 4e-5, (n, 2))
    sent, got = [], []
    for k in range(n):
        m = Measurement(k, (float(u[k, 0]), float(u[k, 1])), 300.0)
        wire = CODEC.decode(CODEC.measurement, CODEC.encode_measurement(m, k & 0xFF))
        cmd = core.on_measurement(wire, k / 5000.0)
        got.append(CODEC.decode(CODEC.command, CODEC.encode_command(cmd, k & 0xFF)))
        sent.append(m.u_yf)
    return sent, got


def _wire(k: int, u: tuple[float, float]) -> tuple[float, float]:
    return CODEC.decode(CODEC.measurement, CODEC.encode_measurement(Measurement(k, u), 0)).u_yf  # type: ignore[union-attr]


def test_the_monitors_scales_are_the_dbcs():
    assert U_SCALE == CODEC.measurement.signal("UyfBearing1").scale == CODEC.measurement.signal("UyfBearing2").scale
    assert F_SCALE == CODEC.command.signal("ForceActuator1").scale == CODEC.command.signal("ForceActuator2").scale


@pytest.mark.parametrize("on_the_wire", [True, False])
def test_the_builtin_controllers_commands_differ_nowhere(on_the_wire):
    sent, got = _run(3000)
    mon = LawMonitor(LAW, quantize=not on_the_wire)
    for k, (u, cmd) in enumerate(zip(sent, got, strict=True)):
        if on_the_wire:  # as the loop passes them: after the DBC quantisation
            u = _wire(k, u)
        mon.observe(k, u[0], u[1], cmd)
    rep = mon.report()
    assert rep.ok and [s.checked for s in rep.slots] == [3000, 3000] and rep.unmatched == rep.failsafe == 0
    assert sum(any(c.saturated) for c in got) > 100  # the sequence crosses saturation
    assert rep.lines()[0] == "slot 1: 3000 commands, all sat(gamma u^3) of the law"


def test_a_wrong_sign_on_slot_2_is_reported_for_slot_2_with_its_count():
    sent, got = _run(2000, wrong_sign_slot2=True)
    _, right = _run(2000)
    mon = LawMonitor(LAW)
    for k, (u, cmd) in enumerate(zip(sent, got, strict=True)):
        mon.observe(k, *_wire(k, u), cmd)
    rep = mon.report()
    s1, s2 = rep.slots
    flipped = [k for k, c in enumerate(right) if c.force[1] != 0.0]  # a sign flip changes every non-zero force
    assert s1.differing == 0
    assert s2.differing == len(flipped) > 1000 and s2.first_sample == flipped[0]
    assert s2.expected_force == pytest.approx(right[flipped[0]].force[1], abs=1e-12)
    assert s2.received_force == pytest.approx(-right[flipped[0]].force[1], abs=1e-12)
    assert rep.lines()[1].startswith(f"slot 2: {len(flipped)} of 2000 commands differ from the law; first at sample "
                                     f"{flipped[0]}: expected ")


def test_commands_answering_earlier_samples_and_failsafe_ones():
    """Real time: a command answers the sample it echoes (here two samples late); a failsafe is not compared, and
    a real-time controller's failsafe empties the delay lines."""
    sent, got = _run(400)
    mon = LawMonitor(LAW, window=16)
    for k, u in enumerate(sent):
        mon.observe(k, *_wire(k, u), got[k - 2] if k >= 2 else None)
    assert mon.report().ok and mon.report().slots[0].checked == 398
    mon.observe(400, 0.0, 0.0, Command(123, (0.0, 0.0), failsafe=True))
    mon.observe(401, 0.0, 0.0, Command(5, (0.0, 0.0)))  # 5 left the window (16 samples) long ago
    rep = mon.report()
    assert (rep.failsafe, rep.unmatched, rep.ok) == (1, 1, True)

    empties = LawMonitor(LAW, empties_on_failsafe=True)
    law_u = (2e-5, -2e-5)
    for k in range(6):
        empties.measured(k, *law_u)
    empties.commanded(Command(5, (0.0, 0.0), failsafe=True))
    empties.measured(6, 0.0, 0.0)  # after the trip the line starts empty: zero force is due
    empties.commanded(Command(6, (0.0, 0.0)))
    assert empties.report().ok


def test_a_slot_without_an_actuator_is_not_checked():
    sent, got = _run(200, wrong_sign_slot2=True)
    mon = LawMonitor(LAW, slots=1)
    for k, (u, cmd) in enumerate(zip(sent, got, strict=True)):
        mon.observe(k, *_wire(k, u), cmd)
    rep = mon.report()
    assert rep.ok and len(rep.slots) == 1 and rep.to_dict()["slots"][0]["checked"] == 200


@pytest.mark.parametrize(("kw", "message"), [({"slots": 3}, "slots must be 1 or 2, got 3"),
                                             ({"window": 0}, "window must be a positive integer, got 0")])
def test_bad_parameters_name_themselves(kw, message):
    with pytest.raises(ValueError, match=message):
        LawMonitor(LAW, **kw)


def test_the_per_sample_cost_is_a_few_microseconds():
    """Measured: observe() with a measurement and the command answering it, best of 5 runs of 20,000 samples."""
    sent, got = _run(2000)
    samples = [(k, *_wire(k, u), c) for k, (u, c) in enumerate(zip(sent, got, strict=True))]
    best = float("inf")
    for _ in range(5):
        monitors = [LawMonitor(LAW) for _ in range(10)]
        t0 = time.perf_counter()
        for mon in monitors:
            observe = mon.observe
            for k, u1, u2, cmd in samples:
                observe(k, u1, u2, cmd)
        best = min(best, (time.perf_counter() - t0) / (10 * len(samples)))
        assert all(mon.report().ok for mon in monitors)
    print(f"law monitor: {best * 1e6:.2f} us per sample")
    assert best < 5e-6, f"{best * 1e6:.2f} us per sample"


def test_a_run_against_a_controller_wrong_on_slot_2_names_slot_2_and_its_count(tmp_path):
    """Oracle: the run's own log -- every ActuatorCommand in /can against sat(gamma u^3) of the measurement it
    answers (N = 2 samples back) recomputed here from the /can measurement frames, slot by slot. `run
    --external-controller` against a controller with the wrong sign on slot 2 reports slot 2 only, with that
    count, and says so in a warning."""
    import os
    import subprocess
    import sys

    from buscontract.codec import Codec
    from cosim.log.reader import read_messages

    root = Path(__file__).resolve().parent.parent
    channel = f"law2-{os.getpid()}"
    env = dict(os.environ, PYTHONPATH=str(root), CAN_INTERFACE="rotorbus", CAN_CHANNEL=channel)
    ctrl = subprocess.Popen([sys.executable, str(root / "tests" / "_broken_controller.py"), "wrong-sign-slot2"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        run = subprocess.run([sys.executable, "-m", "cosim.cli", "run", "--external-controller", "--bus",
                              f"rotorbus:{channel}", "--gamma", "-8e13", "--force-limit", "1", "--delay-samples",
                              "2", "--duration", "0.2", "--no-plots", "--json", "--log", str(tmp_path / "w.mcap"),
                              "--command-timeout", "10"], env=env, capture_output=True, text=True, timeout=600)
    finally:
        ctrl.terminate()
        ctrl.wait(timeout=30)
    assert run.returncode == 0, run.stderr[-1500:]
    s = json.loads(run.stdout)
    lc = s["law_check"]
    slot1, slot2 = lc["slots"]
    codec = Codec()
    law = CubicLaw(ControlLaw.uniform(-8e13, 1.0, 0, 5000.0))
    expected: dict[int, tuple[float, float]] = {}
    wrong = [0, 0]
    history: list[tuple[float, float]] = []
    for m in read_messages(tmp_path / "w.mcap", ["/can"]):
        d = m.data
        if not d["is_rx"] and d["id"] == codec.measurement.frame_id:
            meas = codec.decode(codec.measurement, d["data"])
            history.append(law.evaluate(*meas.u_yf).force)
            k = meas.sample_index
            expected[k] = history[k - 2] if k >= 2 else (0.0, 0.0)
        elif d["is_rx"] and d["id"] == codec.command.frame_id:
            cmd = codec.decode(codec.command, d["data"])
            if not cmd.failsafe and cmd.sample_index in expected:
                want = expected[cmd.sample_index]
                for slot in (0, 1):
                    if abs(cmd.force[slot] - want[slot]) > 0.5e-6:  # the frame's 1e-6 N step
                        wrong[slot] += 1
    assert wrong[0] == 0 and wrong[1] > 0
    assert slot1["differing"] == 0 and slot2["differing"] == wrong[1] and slot2["checked"] == 1000
    assert any("slot 2" in w and "differ" in w for w in s["warnings"])
    assert s["controller"]["source"] == "last ControllerStatus frame"  # an external controller's statistics
