"""Why a branch ended (:class:`Status`) and what was found on it (:class:`EventKind`).

Both are ``str`` enums: a member compares equal to its value and serialises to it in JSON
(``Status.LOWER_BOUND == "lower_bound"``), so the values are stable identifiers for scripts and
the members carry a human message.
"""

from __future__ import annotations

from enum import StrEnum

__all__ = ["EventKind", "Status"]


class Status(StrEnum):
    """The reason a continuation ended; :attr:`message` says it in words."""

    message: str

    def __new__(cls, value: str, message: str) -> Status:
        obj = str.__new__(cls, value)
        obj._value_ = value
        obj.message = message
        return obj

    MAX_STEPS = "max_steps", "took the maximum number of steps"
    STEP_MIN = "step_min", "the step size fell below step_min: the corrector did not converge"
    UPPER_BOUND = "upper_bound", "stopped at the upper parameter bound"
    LOWER_BOUND = "lower_bound", "stopped at the lower parameter bound"
    LIMIT = "limit", "a monitored quantity reached its limit"
    CALLBACK = "callback", "stopped by the callback"


class EventKind(StrEnum):
    """Kinds of events (Kuznetsov, *Elements of Applied Bifurcation Theory*, ch. 3, 5 and 10)."""

    LP = "LP"  # limit point (fold): dp/ds changes sign
    H = "H"  # Hopf point of equilibria: a complex pair crosses the imaginary axis
    PD = "PD"  # period doubling: a real multiplier crosses -1
    NS = "NS"  # Neimark--Sacker (torus): a complex pair of multipliers crosses the unit circle
    BP = "BP"  # a real multiplier crosses +1 (branch point of cycles)
    BOUND = "bound"  # the parameter reached a bound (an affine test function)
    LIMIT = "limit"  # a monitored quantity reached its limit (amplitude, contact, ...)
