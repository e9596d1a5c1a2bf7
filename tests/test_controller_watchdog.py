"""Watchdog, tick scheduling and the controller state machine with an injected clock."""

from __future__ import annotations

import pytest

from buscontract.messages import ControllerState, Measurement
from controller.core import ControllerCore, CoreConfig, Mode
from controller.law import ControlLaw, CubicLaw
from controller.watchdog import Watchdog, WatchdogState

PARAMS = ControlLaw.uniform(-8e13, 50.0, 1, 1000.0)


def meas(k: int, u: float = 1e-5) -> Measurement:
    return Measurement(k, (u, -u), 100.0)


def test_watchdog_trips_after_timeout_and_recovers() -> None:
    """Oracle: definition — trips when now - last_feed > timeout, once; feed recovers."""
    wd = Watchdog(0.1)
    assert not wd.poll(10.0) and wd.state is WatchdogState.WAITING
    assert not wd.feed(0.0) and wd.healthy
    assert wd.expires_at == pytest.approx(0.1)
    assert not wd.poll(0.1)
    assert wd.poll(0.1001) and wd.state is WatchdogState.TRIPPED
    assert not wd.poll(0.5)
    assert wd.feed(0.6) and wd.healthy and (wd.trips, wd.recoveries) == (1, 1)


def test_lockstep_failsafe_frame_keeps_the_answers_reproducible() -> None:
    """Oracle: lock-step contract — a watchdog trip sends one zero-force failsafe command and
    leaves the law untouched, so the answers equal an uninterrupted run bit for bit."""
    core = ControllerCore(CoreConfig(PARAMS, Mode.LOCKSTEP, watchdog_timeout=1.0))
    ref = CubicLaw(PARAMS)
    us = [1e-5, 3e-5, 1e-4, -2e-5]
    got = [core.on_measurement(meas(0, us[0]), 0.0), core.on_measurement(meas(1, us[1]), 0.5)]
    assert core.poll_watchdog(1.4) is None
    fs = core.poll_watchdog(1.6)
    assert fs is not None and fs.failsafe and fs.force == (0.0, 0.0) and fs.sample_index == 1
    assert core.state is ControllerState.FAILSAFE and core.poll_watchdog(5.0) is None
    got += [core.on_measurement(meas(2, us[2]), 9.0), core.on_measurement(meas(3, us[3]), 9.1)]
    assert core.state is ControllerState.RUNNING
    assert [c.force for c in got] == [ref.step(u, -u).force for u in us]
    assert [c.sample_index for c in got] == [0, 1, 2, 3]
    s = core.stats
    assert (s.watchdog_trips, s.watchdog_recoveries, s.failsafe_commands) == (1, 1, 1)
    assert s.commands_sent == 5 and s.control_samples == 4


def test_realtime_answers_each_measurement_and_fails_safe() -> None:
    """Oracle: the real-time contract (docs/controller-contract.md, section 6) -- every measurement is
    answered at once with the law of sample k - N, exactly as in lock-step (the master applies it at
    k + L); a trip sends one zero-force failsafe command echoing the last sample and empties the line."""
    law = ControlLaw.uniform(-8e13, 50.0, 2, 1000.0)
    core = ControllerCore(CoreConfig(law, Mode.REALTIME, watchdog_timeout=0.01))
    lock = ControllerCore(CoreConfig(law, Mode.LOCKSTEP, watchdog_timeout=0.01))
    us = [5e-5, 1e-4, -3e-5, 2e-5]
    rt = [core.on_measurement(meas(k, u), 0.001 * k) for k, u in enumerate(us)]
    assert rt == [lock.on_measurement(meas(k, u), 0.001 * k) for k, u in enumerate(us)]
    assert [c.force[0] for c in rt] == [0.0, 0.0, -10.0, -50.0] and rt[3].saturated == (True, True)
    assert core.state is ControllerState.RUNNING and core.poll_watchdog(0.012) is None
    tripped = core.poll_watchdog(0.0131)
    assert tripped.failsafe and tripped.force == (0.0, 0.0) and tripped.sample_index == 3
    assert core.state is ControllerState.FAILSAFE and core.stats.watchdog_trips == 1
    assert core.poll_watchdog(0.5) is None  # one failsafe command per trip
    back = [core.on_measurement(meas(10 + k, 1e-4), 0.02 + 0.001 * k).force for k in range(3)]
    assert back == [(0.0, 0.0), (0.0, 0.0), (-50.0, 50.0)]  # the line was emptied: no stale force returns
    core.answered_late(1.0, 1.0 + 0.0011)  # answered more than one period after it arrived
    core.answered_late(2.0, 2.0 + 0.0009)
    assert core.stats.deadline_misses == 1


def test_core_config_validation() -> None:
    """Oracle: parameter ranges — sample rate (0, 1e5] Hz, watchdog (0, 3600] s."""
    with pytest.raises(ValueError, match="sample_rate must be in"):
        PARAMS.with_sample_rate(0.0)
    with pytest.raises(ValueError, match="watchdog_timeout must be in"):
        CoreConfig(PARAMS, watchdog_timeout=-1.0)
    assert CoreConfig(PARAMS.with_sample_rate(5000.0), Mode.REALTIME).timeout == pytest.approx(0.05)
    assert CoreConfig(PARAMS.with_sample_rate(100.0), Mode.REALTIME).timeout == pytest.approx(0.2)
    assert CoreConfig(PARAMS.with_sample_rate(100.0), Mode.LOCKSTEP).timeout == 1.0
