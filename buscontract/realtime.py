"""Real-time scheduling of a bus process: SCHED_FIFO, CPU affinity, the garbage collector out of the loop.

Each of these is asked of the OS, which may refuse it (no CAP_SYS_NICE or RLIMIT_RTPRIO, a cpuset that
excludes the CPU); :func:`realtime_grant` records what was granted and why not, for the run's JSON, and
never raises for a refusal.

A SCHED_FIFO task runs until it blocks: one that spins starves every normal task of its CPU (the other
side of a lock-step pair, the shell, other people's jobs) until the kernel's RT throttling
(``/proc/sys/kernel/sched_rt_runtime_us`` of every second) stops it, which costs the FIFO task itself
tens of milliseconds. So a FIFO task sleeps on the futex; its busy-poll is clamped to
:data:`FIFO_SPIN_CAP_US` per wait and :data:`FIFO_SPIN_DUTY` of every 10 ms (:func:`spin_policy`, applied
by ``RotorBus`` when it opens).
"""

from __future__ import annotations

import contextlib
import gc
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

FIFO_SPIN_CAP_US = 50.0  # longest spin of one receive under SCHED_FIFO/RR
FIFO_SPIN_DUTY = 0.5  # share of every 10 ms window such spins may take
_RT_POLICIES = (os.SCHED_FIFO, os.SCHED_RR)
_POLICY_NAMES = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR",
                 getattr(os, "SCHED_BATCH", -1): "SCHED_BATCH", getattr(os, "SCHED_IDLE", -2): "SCHED_IDLE"}


def policy_name(policy: int | None = None) -> str:
    """The calling thread's scheduling policy (or ``policy``) by name."""
    policy = os.sched_getscheduler(0) if policy is None else policy
    return _POLICY_NAMES.get(policy, f"policy {policy}")


def is_realtime() -> bool:
    """True when the calling thread runs under SCHED_FIFO or SCHED_RR."""
    return os.sched_getscheduler(0) in _RT_POLICIES


def spin_policy(busy_poll_s: float, spin_duty: float | None = None) -> tuple[float, float]:
    """(busy-poll [s], spin duty) a bus opened now may use.

    ``spin_duty`` None: as asked under a normal policy (duty 1: no limit), clamped to
    :data:`FIFO_SPIN_CAP_US` and :data:`FIFO_SPIN_DUTY` under a real-time one. A duty given explicitly
    (e.g. for a CPU set aside for the controller) is used with the busy-poll as asked; under a real-time
    policy it must stay below 1 (ValueError), so that the kernel's RT throttling is never what stops a spin.
    """
    rt = is_realtime()
    if spin_duty is None:
        return (min(busy_poll_s, FIFO_SPIN_CAP_US * 1e-6), FIFO_SPIN_DUTY) if rt else (busy_poll_s, 1.0)
    if not 0.0 <= spin_duty <= 1.0 or (rt and spin_duty >= 1.0):
        raise ValueError(f"spin_duty must be in [0, {'1)' if rt else '1]'}{' under a real-time policy' if rt else ''}"
                         f", got {spin_duty}")
    return busy_poll_s, spin_duty


def rt_runtime_us() -> int | None:
    """The kernel's RT throttling budget per second (``sched_rt_runtime_us``; -1: none), None if unknown."""
    try:
        with open("/proc/sys/kernel/sched_rt_runtime_us") as f:
            return int(f.read().strip())
    except (OSError, ValueError):
        return None


@dataclass
class RealtimeGrant:
    """What :func:`realtime_grant` asked for and got. ``fifo``/``pinned`` False when refused or not asked."""

    requested_priority: int | None
    requested_cpu: int | None
    policy: str
    priority: int
    cpu: int | None  # the one CPU this thread may use, None when not pinned
    fifo: bool = False
    pinned: bool = False
    notes: list[str] = field(default_factory=list)
    rt_runtime_us: int | None = None
    _saved: tuple[int, int, set[int]] | None = field(default=None, repr=False)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the run summary's and the controller statistics' ``scheduling``."""
        return {"policy": self.policy, "priority": self.priority, "requested_priority": self.requested_priority,
                "fifo_granted": self.fifo, "cpu": self.cpu, "requested_cpu": self.requested_cpu,
                "affinity_granted": self.pinned, "rt_runtime_us": self.rt_runtime_us, "notes": list(self.notes)}

    def restore(self) -> None:
        """Back to the policy, priority and affinity from before the grant."""
        if self._saved is None:
            return
        policy, priority, cpus = self._saved
        self._saved = None
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, policy, os.sched_param(priority))
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, cpus)


def realtime_grant(priority: int | None = None, cpu: int | None = None) -> RealtimeGrant:
    """Ask for SCHED_FIFO at ``priority`` (1-99; None: stay as is) and the one CPU ``cpu`` (None: any).

    Applies to the calling thread. ValueError for a priority outside the range or a CPU this process may
    not use; a refusal by the OS is recorded in the grant's ``notes``.
    """
    lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
    if priority is not None and not lo <= priority <= hi:
        raise ValueError(f"the SCHED_FIFO priority must be in [{lo}, {hi}], got {priority}")
    allowed = os.sched_getaffinity(0)
    if cpu is not None and cpu not in allowed:
        raise ValueError(f"cpu must be one of {sorted(allowed)}, got {cpu}")
    saved = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority, set(allowed))
    notes = []
    pinned = False
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
            pinned = True
        except OSError as exc:
            notes.append(f"CPU {cpu} not granted: {exc}")
    fifo = False
    if priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            fifo = True
        except OSError as exc:
            notes.append(f"SCHED_FIFO priority {priority} not granted: {exc} (needs CAP_SYS_NICE or an "
                         f"RLIMIT_RTPRIO of at least {priority})")
    runtime = rt_runtime_us()
    if fifo and runtime is not None and runtime >= 0:
        notes.append(f"RT throttling: FIFO tasks get {runtime} us of every second; this one sleeps on the bus, "
                     f"spinning at most {FIFO_SPIN_CAP_US:g} us per wait and {FIFO_SPIN_DUTY:.0%} of the time")
    now = os.sched_getaffinity(0)
    return RealtimeGrant(priority, cpu, policy_name(), os.sched_getparam(0).sched_priority,
                         next(iter(now)) if len(now) == 1 else None, fifo, pinned, notes, runtime, saved)


@contextlib.contextmanager
def gc_paused() -> Iterator[None]:
    """Keep the cyclic garbage collector out of a loop: collect, freeze what lives, disable; undo after.

    The objects alive before the loop move to the permanent generation (``gc.freeze``), so no collection
    walks them, and none runs during the loop; reference counting still frees everything acyclic the loop
    makes. Afterwards the collector is as it was.
    """
    was = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.unfreeze()
        if was:
            gc.enable()


def kernel_preemption() -> str:
    """The running kernel's preemption model: ``full``, ``voluntary``, ``none``, ``rt`` (PREEMPT_RT), or
    ``unknown``. Under ``none`` (and less so ``voluntary``) a real-time task that wakes waits until the process on
    its CPU leaves a kernel section: milliseconds of latency a HIL machine avoids with PREEMPT_RT or
    ``preempt=full`` on the kernel's command line (docs/timing.md)."""
    import gzip
    import re

    try:  # a PREEMPT_DYNAMIC kernel marks the model it runs now: "none voluntary (full) lazy" -> "full"
        with open("/sys/kernel/debug/sched/preempt") as fh:
            text = fh.read()
        m = re.search(r"\((\w+)\)", text)
        if m:
            return m.group(1)
    except OSError:
        pass
    try:
        with gzip.open("/proc/config.gz", "rt") as fh:
            config = fh.read()
    except OSError:
        return "unknown"
    for key, name in (("CONFIG_PREEMPT_RT=y", "rt"), ("CONFIG_PREEMPT=y", "full"),
                      ("CONFIG_PREEMPT_VOLUNTARY=y", "voluntary"), ("CONFIG_PREEMPT_NONE=y", "none")):
        if key in config:
            return name
    return "unknown"
