"""The checker's report: one result per check (passed, failed, skipped, not run), as text and as JSON."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from enum import StrEnum
from typing import Any


class Outcome(StrEnum):
    """PASS and SKIP (the rule does not apply here) pass; FAIL and NOT_RUN (could not be judged) fail."""

    PASS = "pass"
    FAIL = "fail"
    SKIP = "skip"
    NOT_RUN = "not_run"


@dataclass
class CheckResult:
    """One check: its outcome, a one-line summary, for a failure the frame with expected and observed values,
    and ``details`` (further lines: a CRC computed against received, the controller's last stderr lines)."""

    name: str
    outcome: Outcome
    summary: str
    frame: str = ""
    expected: str = ""
    observed: str = ""
    details: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return self.outcome in (Outcome.PASS, Outcome.SKIP)

    @property
    def skipped(self) -> bool:
        return self.outcome is Outcome.SKIP

    def line(self) -> str:
        """``PASS name  summary`` or ``FAIL name  frame: expected ..., observed ... (summary)``; details indented."""
        word = {Outcome.PASS: "PASS", Outcome.SKIP: "SKIP"}.get(self.outcome, "FAIL")
        if self.outcome is Outcome.NOT_RUN:
            text = f"not run: {self.summary}"
        elif self.outcome is Outcome.FAIL:
            text = f"{self.frame}: expected {self.expected}, observed {self.observed}" + (
                f" ({self.summary})" if self.summary else "")
        else:
            text = self.summary
        return "\n".join([f"{word} {self.name:<30} {text}", *(f"     {d}" for d in self.details)])

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["outcome"] = self.outcome.value
        d["passed"], d["skipped"] = self.passed, self.skipped
        return d


def passed(name: str, summary: str, *details: str) -> CheckResult:
    return CheckResult(name, Outcome.PASS, summary, details=list(details))


def failed(name: str, frame: str, expected: str, observed: str, summary: str = "", *details: str) -> CheckResult:
    return CheckResult(name, Outcome.FAIL, summary, frame, expected, observed, list(details))


def skipped(name: str, why: str) -> CheckResult:
    return CheckResult(name, Outcome.SKIP, why)


def not_run(name: str, why: str, *details: str) -> CheckResult:
    return CheckResult(name, Outcome.NOT_RUN, why, details=list(details))


@dataclass
class Report:
    """All checks of one run of the checker; ``no_controller``: the one line when nothing answered at all."""

    bus: str
    contract: str
    spec: dict[str, Any]
    results: list[CheckResult] = field(default_factory=list)
    duration_s: float = 0.0
    no_controller: str = ""
    controller: str = ""

    @property
    def passed(self) -> bool:
        """True when no check failed (and a controller answered)."""
        return not self.no_controller and all(r.passed for r in self.results)

    def result(self, name: str) -> CheckResult:
        """The result of the named check (KeyError if it was not selected)."""
        for r in self.results:
            if r.name == name:
                return r
        raise KeyError(name)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready view."""
        out: dict[str, Any] = {"bus": self.bus, "contract": self.contract, "passed": self.passed,
                               "duration_s": round(self.duration_s, 3), "controller": self.spec,
                               "checks": [r.to_dict() for r in self.results]}
        if self.controller:
            out["process"] = self.controller
        if self.no_controller:
            out["error"] = self.no_controller
        return out

    def text(self) -> str:
        """The human-readable report: one line per check (details indented) and a summary line."""
        if self.no_controller:
            return self.no_controller
        counts = {o: sum(r.outcome is o for r in self.results) for o in Outcome}
        lines = [r.line() for r in self.results]
        extra = ", ".join(f"{counts[o]} {w}" for o, w in ((Outcome.SKIP, "skipped"), (Outcome.NOT_RUN, "not run"))
                          if counts[o])
        lines.append(f"{len(self.results)} checks: {counts[Outcome.PASS] + counts[Outcome.SKIP]} passed, "
                     f"{counts[Outcome.FAIL] + counts[Outcome.NOT_RUN]} failed" + (f" ({extra})" if extra else "")
                     + f" in {self.duration_s:.1f} s")
        return "\n".join(lines)
