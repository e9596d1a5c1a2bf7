"""Real time with a latency budget (docs/timing.md): the command answering sample k takes effect at k + L.

Oracle of the equivalence: the lock-step run with N + L samples of controller delay, which no clock enters.
A real-time run without a missed deadline must equal it bit for bit on /plant and /controller; a run that
missed some (a loaded machine) equals it with the force held at exactly those samples.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from controller.law import ControlLaw
from cosim.log.reader import read_messages
from cosim.run.exchange import InProcessExchange
from cosim.run.executor import execute
from cosim.run.latency import LatencyBudget
from cosim.run.setup import RunConfig
from plant.scenario import resolve_scenario

SC = resolve_scenario(None, [])  # the default job's rotor (L_b = 20 mm), 5 rpm past omega_w


def _rows(path, topic: str) -> list[tuple]:
    """Each message's values as plain tuples (arrays as tuples of floats), to compare bit for bit."""
    out = []
    for m in read_messages(path, [topic]):
        out.append(tuple(tuple(np.asarray(v).ravel().tolist()) if np.ndim(v) else v for v in m.data.values()))
    return out


class _HeldAt(InProcessExchange):
    """The in-process lock-step controller, whose answers to the given samples never come (the loop holds
    the previous force there, as a real-time run does at a missed deadline)."""

    def __init__(self, law, missed: set[int]) -> None:
        super().__init__(law)
        self.missed = missed

    def receive(self, meas):
        if meas.sample_index in self.missed:
            raise TimeoutError(f"sample {meas.sample_index}: held, as in the real-time run")
        return super().receive(meas)


def _missed_samples(path, rate: float) -> set[int]:
    return {int(round(m.log_time_s * rate)) for m in read_messages(path, ["/events"])
            if m.data["kind"] == "deadline_miss"}


@pytest.mark.parametrize(("rate", "budget"), [(1000.0, 1), (1000.0, 2), (5000.0, 1), (5000.0, 2)])
def test_a_realtime_run_equals_the_lockstep_run_with_the_total_delay(tmp_path, monkeypatch, rate, budget):
    """Oracle: the lock-step run with N + L samples of delay (the controller code in-process, which the bus
    run equals bit for bit: tests/test_sweep.py), holding its force at exactly the samples where the
    real-time run missed its deadline (none on a quiet machine). A clean run is the lock-step run itself."""
    import cosim.run.executor as executor

    duration = 0.15 if rate == 1000.0 else 0.06  # 150 and 300 samples
    n = int(round(duration * rate))
    base = RunConfig(name="eq", duration_s=duration, plots=False, log_dir=tmp_path, command_timeout_s=5.0,
                     law=ControlLaw.uniform(-8e13, 1.0, 0, rate),
                     exact_reference=False)  # the two runs are compared with each other (the series' reference)
    rt = execute(SC, replace(base, name="rt", mode="realtime", latency_budget_samples=budget,
                             log_path=tmp_path / "rt.mcap"))
    s = rt.summary
    assert s["end_reason"] == "completed"
    assert s["total_delay_samples"] == budget and s["latency_budget_samples"] == budget
    assert f"{budget}-sample delay" in s["reference_model"]  # the reference of N + L samples
    missed = _missed_samples(tmp_path / "rt.mcap", rate)
    assert len(missed) == s["timing"]["deadline_misses"]
    delayed = ControlLaw.uniform(-8e13, 1.0, budget, rate)
    monkeypatch.setattr(executor, "InProcessExchange", lambda law: _HeldAt(law, missed))
    lock = execute(SC, replace(base, name="lock", law=delayed, log_path=tmp_path / "lock.mcap"),
                   controller="inprocess")
    assert lock.summary["total_delay_samples"] == budget
    assert lock.summary["reference_model"] == s["reference_model"]
    for topic in ("/plant", "/controller"):
        a, b = _rows(tmp_path / "lock.mcap", topic), _rows(tmp_path / "rt.mcap", topic)
        assert len(a) == len(b) == n
        assert a == b, topic
    if not missed:
        assert s["latency"]["late_commands"] == 0 and s["outcome"] == lock.summary["outcome"]
        assert s["amplitude_rms_bearing1"] == lock.summary["amplitude_rms_bearing1"]


def test_the_latency_budget_applies_each_command_at_k_plus_l():
    """Oracle: the rule itself, by hand -- a command answering j applies at j + L; one that arrives later is a
    miss at its deadline and late when it comes; a lock-step command is 0 samples late by construction."""
    from buscontract.messages import Command

    def cmd(j: int) -> Command:
        return Command(j, (float(j), 0.0))

    b = LatencyBudget(2)
    assert b.due(0) is None and b.due(1) is None and b.misses == 0  # before sample L nothing is due
    b.arrive(cmd(0), 1)
    b.arrive(cmd(1), 1)  # early: held back to sample 3
    assert b.due(2).sample_index == 0 and b.due(3).sample_index == 1
    assert b.due(4) is None and b.misses == 1  # the command answering 2 has not come
    b.arrive(cmd(2), 5)  # 3 samples after its measurement: after its deadline
    assert b.late == 1 and b.due(5) is None and b.misses == 2
    assert b.counts == {1: 1, 0: 1, 3: 1}
    s = b.summary()
    assert s["max_samples"] == 3 and s["deadline_misses"] == 2 and s["late_commands"] == 1
    lock = LatencyBudget(None)
    assert lock.arrive(cmd(7), 7) == 0 and lock.summary()["budget_samples"] is None


def test_a_realtime_run_reports_its_latency_and_the_lockstep_run_its_own(tmp_path):
    """Oracle: the run's own /can channel -- every ActuatorCommand's SampleIndexEcho against the sample at
    which the master logged it; the summary's distribution counts the same commands."""
    cfg = RunConfig(name="lat", duration_s=0.2, plots=False, log_dir=tmp_path, mode="realtime",
                    law=ControlLaw.uniform(-8e13, 1.0, 0, 1000.0), command_timeout_s=5.0)
    r = execute(SC, cfg)
    lat = r.summary["latency"]
    assert lat["budget_samples"] == 1 and lat["commands"] > 0
    from buscontract.codec import Codec

    codec = Codec()
    echoes = []
    for m in read_messages(r.summary["log_path"], ["/can"]):
        d = m.data
        if d["is_rx"] and d["id"] == codec.command.frame_id:
            c = codec.decode(codec.command, d["data"])
            k = int(round(m.log_time_s * 1000.0))
            if not c.failsafe and k < r.summary["timing"]["cycles"]:  # seen by the loop, not in the final drain
                echoes.append(k - c.sample_index)
    assert sorted(np.unique(echoes).tolist()) == sorted(int(k) for k in lat["counts_by_samples"])
    assert len(echoes) == lat["commands"]
    lock = execute(SC, replace(cfg, name="lat-lock", mode="lockstep"))
    assert lock.summary["latency"]["counts_by_samples"] == {"0": lock.summary["timing"]["cycles"]}
    assert lock.summary["latency_budget_samples"] == 0 and lock.summary["total_delay_samples"] == 0
