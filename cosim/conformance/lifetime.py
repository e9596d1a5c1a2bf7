"""No controller outlives the checker: the Linux parent-death signal for the children it starts."""

from __future__ import annotations

import ctypes
import signal

_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
try:
    _PRCTL = ctypes.CDLL(None, use_errno=True).prctl
except (OSError, AttributeError):  # not Linux: children are stopped explicitly only
    _PRCTL = None


def die_with_parent() -> None:
    """``preexec_fn`` of a child: SIGTERM it when the thread that started it ends, whatever ended it."""
    if _PRCTL is not None:
        _PRCTL(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
