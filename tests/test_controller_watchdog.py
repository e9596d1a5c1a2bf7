"""Watchdog, tick scheduling and the controller state machine with an injected clock."""

from __future__ import annotations

import pytest

from buscontract.messages import ControllerState, Measurement
from controller.core import ControllerCore, CoreConfig, Mode
from controller.law import ControlLaw, CubicLaw
from controller.watchdog import TickScheduler, Watchdog, WatchdogState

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


def test_tick_scheduler_counts_skipped_and_late_ticks() -> None:
    """Oracle: tick k due at k*T, deadline (k+1)*T; skipped and late ticks are misses."""
    s = TickScheduler(0.001, 0.0)
    assert s.on_wake(0.0) == 0 and not s.complete(0.0005)
    assert s.on_wake(0.0009) == -1
    assert s.on_wake(0.0035) == 3 and s.misses == 2  # ticks 1 and 2 skipped
    assert s.complete(0.0041) and s.misses == 3  # deadline of tick 3 was 0.004
    assert s.next_release == pytest.approx(0.004)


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


def test_realtime_ticks_hold_latest_sample_and_fail_safe() -> None:
    """Oracle: real-time contract — zero-order hold of the latest sample, failsafe before the
    first sample and after the timeout, delay line emptied on a trip."""
    core = ControllerCore(CoreConfig(ControlLaw.uniform(-8e13, 50.0, 0, 1000.0), Mode.REALTIME,
                                     watchdog_timeout=0.01))
    first = core.on_tick(0.000)
    assert first.failsafe and first.force == (0.0, 0.0)
    assert core.state is ControllerState.INIT
    assert core.on_measurement(meas(7, 5e-5), 0.0005) is None
    a, b = core.on_tick(0.001), core.on_tick(0.002)
    assert not a.failsafe and a.force == b.force == pytest.approx((-10.0, 10.0))
    assert a.sample_index == b.sample_index == 7
    tripped = core.on_tick(0.0106)
    assert tripped.failsafe and tripped.force == (0.0, 0.0) and tripped.sample_index == 7
    assert core.state is ControllerState.FAILSAFE and core.stats.watchdog_trips == 1
    core.on_measurement(meas(8, 1e-4), 0.02)
    back = core.on_tick(0.021)
    assert not back.failsafe and back.force == (-50.0, 50.0) and back.saturated == (True, True)


def test_realtime_trip_clears_delayed_forces() -> None:
    """Oracle: after a trip with N = 2, the first two ticks after recovery send zero force."""
    core = ControllerCore(CoreConfig(ControlLaw.uniform(-8e13, 50.0, 2, 1000.0), Mode.REALTIME,
                                     watchdog_timeout=0.01))
    core.on_measurement(meas(1, 1e-4), 0.0)
    for t in (0.001, 0.002, 0.003):
        core.on_tick(t)
    assert core.on_tick(0.004).force == (-50.0, 50.0)
    assert core.on_tick(0.02).failsafe
    core.on_measurement(meas(2, 1e-4), 0.03)
    assert [core.on_tick(t).force for t in (0.031, 0.032, 0.033)] == [
        (0.0, 0.0), (0.0, 0.0), (-50.0, 50.0)]


def test_core_config_validation() -> None:
    """Oracle: parameter ranges — sample rate (0, 1e5] Hz, watchdog (0, 3600] s."""
    with pytest.raises(ValueError, match="sample_rate must be in"):
        PARAMS.with_sample_rate(0.0)
    with pytest.raises(ValueError, match="watchdog_timeout must be in"):
        CoreConfig(PARAMS, watchdog_timeout=-1.0)
    assert CoreConfig(PARAMS.with_sample_rate(5000.0), Mode.REALTIME).timeout == pytest.approx(0.05)
    assert CoreConfig(PARAMS.with_sample_rate(100.0), Mode.REALTIME).timeout == pytest.approx(0.2)
    assert CoreConfig(PARAMS.with_sample_rate(100.0), Mode.LOCKSTEP).timeout == 1.0
