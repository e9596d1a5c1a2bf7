"""Where lock-step processes run: CPU pinning, and whether spinning on the bus can pay.

In lock-step the master and the controller run strictly one after another. A process that
sleeps in ``recv`` takes tens of microseconds to wake on a virtual machine; one that spins
sees the frame at once, but only if it has a CPU of its own: a spinner sharing a CPU with
the process it waits for, or with another job, only delays it (its ``sched_yield`` hands the
CPU over for a whole time slice: 10 ms per yield was measured under load average 29). So
spin only when the CPUs cover the spinners and whatever else is runnable (never three
spinners on two cores).
"""

from __future__ import annotations

import os
import time


def usable_cpus() -> int:
    """Number of CPUs this process may run on."""
    return len(os.sched_getaffinity(0))


def runnable_others(samples: int = 5, interval_s: float = 0.002) -> int:
    """Runnable tasks on the machine besides the caller (median of ``procs_running`` in /proc/stat)."""
    counts = []
    for i in range(samples):
        try:
            with open("/proc/stat") as f:
                counts.append(next(int(line.split()[1]) for line in f if line.startswith("procs_running")))
        except (OSError, StopIteration, ValueError):
            return 0  # not Linux: assume a quiet machine
        if i + 1 < samples:
            time.sleep(interval_s)
    counts.sort()
    return max(counts[len(counts) // 2] - 1, 0)


def busy_poll_budget_us(requested_us: float, spinners: int, cpus: int | None = None,
                        others: int | None = None) -> float:
    """The busy-poll each of ``spinners`` processes may use: ``requested_us`` when the CPUs (``cpus``,
    default :func:`usable_cpus`) cover the spinners plus the other runnable tasks (``others``, default
    :func:`runnable_others`), else 0 (sleep in ``recv``)."""
    if spinners < 1:
        raise ValueError(f"spinners must be at least 1, got {spinners}")
    cpus = usable_cpus() if cpus is None else cpus
    if cpus < spinners:
        return 0.0
    others = runnable_others() if others is None else others
    return float(requested_us) if cpus >= spinners + others else 0.0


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
