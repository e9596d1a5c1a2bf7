"""Validation helpers shared by the scenario formats: one clear line per mistake.

Layer 3 (model): may import layers 0-3 (jets, reduction core, actuator, model).
"""

from __future__ import annotations

import math
from typing import Any


class ScenarioError(ValueError):
    """A scenario value is missing, malformed or out of its allowed range."""


def check_number(key: str, value: Any, lo: float, hi: float, *, open_lo: bool = False) -> float:
    """``value`` as a float, or ScenarioError naming ``key``, the value and the allowed range."""
    if not isinstance(value, int | float) or isinstance(value, bool) or not math.isfinite(value):
        raise ScenarioError(f"{key} = {value!r} is not a finite number")
    bad_lo = value <= lo if open_lo else value < lo
    if bad_lo or value > hi:
        lo_bracket = "(" if open_lo else "["
        raise ScenarioError(f"{key} = {value!r} is outside its allowed range {lo_bracket}{lo:g}, {hi:g}]")
    return float(value)


def check_table(key: str, table: Any, allowed: set[str], *, required: set[str] = frozenset()) -> None:
    """``table`` is a dict whose keys are in ``allowed`` and include ``required``."""
    where = f"[{key}]" if key else "the scenario"
    if not isinstance(table, dict):
        raise ScenarioError(f"{where} must be a table")
    bad = set(table) - allowed
    if bad:
        prefix = f"{key}." if key else ""
        raise ScenarioError(f"unknown key(s) {sorted(prefix + b for b in bad)}; allowed in {where}: {sorted(allowed)}")
    missing = set(required) - set(table)
    if missing:
        prefix = f"{key}." if key else ""
        raise ScenarioError(f"missing key(s) {sorted(prefix + m for m in missing)} in {where}")
