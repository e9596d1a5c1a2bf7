"""Tie a child process's life to its parent's: the Linux parent-death signal.

``prctl(PR_SET_PDEATHSIG, SIGTERM)`` asks the kernel to send SIGTERM to this process when
the thread that forked it ends, whatever killed the parent (SIGKILL included). The parent
may already be gone before the call; so the caller passes the parent's pid and the check
``os.getppid() == parent_pid`` after the call closes that window.
"""

from __future__ import annotations

import ctypes
import os
import signal

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def exit_with_parent(parent_pid: int, sig: int = signal.SIGTERM) -> bool:
    """Arrange ``sig`` on the parent's death; False if the parent is already gone.

    Raises OSError where prctl is unavailable (not Linux).
    """
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, ctypes.c_ulong(sig), 0, 0, 0) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"prctl(PR_SET_PDEATHSIG) failed: {os.strerror(err)}")
    return os.getppid() == parent_pid


def parent_alive(parent_pid: int) -> bool:
    """True while ``parent_pid`` is still this process's parent."""
    return os.getppid() == parent_pid
