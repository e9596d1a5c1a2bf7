"""Real-time scheduling requests and the garbage collector pause (buscontract.realtime).

Oracles: the kernel's own view (``os.sched_getscheduler``, ``os.sched_getaffinity``) and the ``gc``
module's state. Whether SCHED_FIFO is granted depends on the machine (root, CAP_SYS_NICE, RLIMIT_RTPRIO):
the tests accept either outcome but demand that the grant says which one it was and why.
"""

from __future__ import annotations

import gc
import os

import pytest

from buscontract import realtime


def test_a_grant_reports_what_the_kernel_did_and_restores_it() -> None:
    before = (os.sched_getscheduler(0), os.sched_getaffinity(0))
    cpu = max(before[1])
    grant = realtime.realtime_grant(3, cpu)
    try:
        d = grant.to_dict()
        assert d["requested_priority"] == 3 and d["requested_cpu"] == cpu
        if d["fifo_granted"]:
            assert os.sched_getscheduler(0) == os.SCHED_FIFO and d["policy"] == "SCHED_FIFO" and d["priority"] == 3
            assert realtime.is_realtime()
            assert realtime.spin_policy(200e-6) == (realtime.FIFO_SPIN_CAP_US * 1e-6, realtime.FIFO_SPIN_DUTY)
        else:
            assert d["policy"] == realtime.policy_name() and any("SCHED_FIFO priority 3 not granted" in n
                                                                 for n in d["notes"])
        if d["affinity_granted"]:
            assert os.sched_getaffinity(0) == {cpu} and d["cpu"] == cpu
        else:
            assert any(f"CPU {cpu} not granted" in n for n in d["notes"])
    finally:
        grant.restore()
    assert (os.sched_getscheduler(0), os.sched_getaffinity(0)) == before
    assert realtime.spin_policy(200e-6) == (200e-6, 1.0)


def test_nothing_asked_nothing_changed_and_bad_requests_name_the_range() -> None:
    grant = realtime.realtime_grant()
    assert (grant.fifo, grant.pinned, grant.notes) == (False, False, [])
    assert grant.to_dict()["policy"] == realtime.policy_name()
    with pytest.raises(ValueError, match=r"priority must be in \[1, 99\], got 0"):
        realtime.realtime_grant(0)
    with pytest.raises(ValueError, match="cpu must be one of"):
        realtime.realtime_grant(None, 10_000)


def test_gc_paused_freezes_and_disables_then_restores() -> None:
    assert gc.isenabled()
    with realtime.gc_paused():
        assert not gc.isenabled() and gc.get_freeze_count() > 0
    assert gc.isenabled() and gc.get_freeze_count() == 0
    gc.disable()
    try:
        with realtime.gc_paused():
            pass
        assert not gc.isenabled()  # as it was
    finally:
        gc.enable()


def test_spin_policy_clamps_under_fifo_unless_a_duty_is_given() -> None:
    assert realtime.spin_policy(200e-6) == (200e-6, 1.0)
    assert realtime.spin_policy(200e-6, 0.3) == (200e-6, 0.3)
    with pytest.raises(ValueError, match=r"spin_duty must be in \[0, 1\], got 1.5"):
        realtime.spin_policy(200e-6, 1.5)
    grant = realtime.realtime_grant(2)
    try:
        if not grant.fifo:
            pytest.skip("SCHED_FIFO not granted here: " + "; ".join(grant.notes))
        assert realtime.spin_policy(200e-6) == (realtime.FIFO_SPIN_CAP_US * 1e-6, realtime.FIFO_SPIN_DUTY)
        assert realtime.spin_policy(150e-6, 0.8) == (150e-6, 0.8)  # a CPU set aside: the caller's duty
        with pytest.raises(ValueError, match="below|1\\) under a real-time policy"):
            realtime.spin_policy(150e-6, 1.0)
    finally:
        grant.restore()
