"""The checks: one function per contract rule, registered with the rule it checks, listed in :data:`ORDER`.

A check is ``fn(ctx) -> CheckResult``. ``kind`` says when it runs: ``drive`` checks talk to the controller in
the order listed, ``trace`` checks then judge the recorded traffic (they run even when the drive checks could
not), ``process`` checks each end a fresh instance of a controller the checker started. ``requires``: checks
that must have passed (else this one is not run); ``uses``: checks whose traffic it judges (selected with it).
docs/controller-contract.md, section 8, lists the same names (tests/test_check_controller.py compares them).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from cosim.conformance.context import Context
    from cosim.conformance.report import CheckResult

DRIVE, TRACE, PROCESS = "drive", "trace", "process"

#: the checks in the order they run within their kind, and in which the report lists them
ORDER: tuple[str, ...] = (
    # start-up (section 6a)
    "handshake", "pairing", "silent_before_first_measurement", "e2e_first_counter",
    # the law and the delay line (section 6)
    "sampling_delay", "law", "saturation", "sample_index_gaps",
    # what a receiver does with every frame (section 5)
    "e2e_remote_frame", "e2e_unknown_id", "e2e_extended_id", "e2e_wrong_length", "e2e_classic_frame", "e2e_bad_crc",
    "e2e_wrong_data_id", "e2e_undefined_enum", "foreign_session", "own_kind_ignored", "e2e_repeated_counter",
    "e2e_skipped_counter",
    # PlantStatus and ControllerStatus (section 6)
    "plant_states_informational", "status_rate",
    # the watchdog (section 6, lock-step and real time)
    "watchdog", "failsafe_command", "watchdog_once", "watchdog_delay_line", "watchdog_recovery",
    "watchdog_ignores_dropped",
    "shutdown",
    # judged on the recorded traffic
    "one_answer_per_measurement", "reply_deadline", "e2e_tx", "tx_frames", "tx_unused_bits",
    "status_state", "status_identity", "status_frames_received", "status_frames_sent", "status_rejected",
    "status_lost_frames", "status_frames_ignored", "status_control_samples", "status_last_sample_index",
    "status_saturation_duty", "status_watchdog_trips", "status_deadline_misses",
    # each with a fresh controller the checker starts
    "contract_version", "heartbeat_loss", "signal_shutdown",
)

_MODULES = ("startup", "law", "receive", "plant_status", "watchdog", "lifecycle", "tx", "status")


@dataclass(frozen=True)
class CheckDef:
    """One registered check."""

    name: str
    section: str
    rule: str
    fn: Callable[[Context], CheckResult]
    kind: str
    requires: tuple[str, ...]
    uses: tuple[str, ...]


_REGISTRY: dict[str, CheckDef] = {}


def check(name: str, section: str, rule: str, *, kind: str = DRIVE, requires: tuple[str, ...] = ("handshake",),
          uses: tuple[str, ...] = ()) -> Callable[[Callable[[Context], CheckResult]], Callable[[Context], CheckResult]]:
    """Register ``fn`` as the check ``name`` of the contract's ``section``, stating ``rule``."""
    def register(fn: Callable[[Context], CheckResult]) -> Callable[[Context], CheckResult]:
        if name in _REGISTRY:
            raise ValueError(f"check {name!r} registered twice")
        _REGISTRY[name] = CheckDef(name, section, rule, fn, kind, requires, uses)
        return fn
    return register


def all_checks() -> list[CheckDef]:
    """Every check, in :data:`ORDER` (the check modules are imported here)."""
    for module in _MODULES:
        importlib.import_module(f"cosim.conformance.checks.{module}")
    missing = [n for n in ORDER if n not in _REGISTRY]
    extra = [n for n in _REGISTRY if n not in ORDER]
    if missing or extra:
        raise RuntimeError(f"check registry and ORDER differ: missing {missing}, unlisted {extra}")
    return [_REGISTRY[n] for n in ORDER]


def select(names: tuple[str, ...] | list[str] = ()) -> list[CheckDef]:
    """The named checks with what they require and use (all when ``names`` is empty), in :data:`ORDER`.

    Raises ValueError naming an unknown check and the known ones.
    """
    checks = {c.name: c for c in all_checks()}
    if not names:
        return list(checks.values())
    unknown = [n for n in names if n not in checks]
    if unknown:
        raise ValueError(f"unknown check {unknown[0]!r}; the checks are: {', '.join(ORDER)}")
    wanted: set[str] = set()
    todo = list(names)
    while todo:
        n = todo.pop()
        if n not in wanted:
            wanted.add(n)
            todo += [*checks[n].requires, *checks[n].uses]
    return [c for c in checks.values() if c.name in wanted]
