"""Where lock-step processes run: CPU pinning, and whether spinning on the bus can pay.

In lock-step the master and the controller run strictly one after another. A process that
sleeps in ``recv`` takes tens of microseconds to wake on a virtual machine; one that spins
sees the frame at once, but only if it has a CPU of its own: a spinner sharing a CPU with
the process it waits for only delays it (never three spinners on two cores).
"""

from __future__ import annotations

import os


def usable_cpus() -> int:
    """Number of CPUs this process may run on."""
    return len(os.sched_getaffinity(0))


def busy_poll_budget_us(requested_us: float, spinners: int, cpus: int | None = None) -> float:
    """The busy-poll each of ``spinners`` processes may use: ``requested_us`` when every one of them
    has a CPU of its own (``cpus`` defaults to :func:`usable_cpus`), else 0 (sleep in ``recv``)."""
    if spinners < 1:
        raise ValueError(f"spinners must be at least 1, got {spinners}")
    cpus = usable_cpus() if cpus is None else cpus
    return float(requested_us) if cpus >= spinners else 0.0


def pin_current_process(cpu: int | None = None) -> int:
    """Pin the calling process to ``cpu`` (default: the highest allowed CPU); return it.

    Children started afterwards (the controller) inherit the affinity.
    """
    allowed = sorted(os.sched_getaffinity(0))
    if cpu is None:
        cpu = allowed[-1]
    if cpu not in allowed:
        raise ValueError(f"cpu must be one of {allowed}, got {cpu}")
    os.sched_setaffinity(0, {cpu})
    return cpu
