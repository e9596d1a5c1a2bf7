"""Run the selected checks against the controller on a bus and make the report.

The drive checks run first, in :data:`~cosim.conformance.registry.ORDER` (a check whose ``requires`` failed, or
whose controller process ended, is reported as not run, with the exit status and stderr), then the trace
checks judge the recorded traffic, then the process checks each end a fresh instance of a controller the
checker started. When nothing at all answered and the checker started nothing, the report is one line saying
so and how to start a controller.
"""

from __future__ import annotations

import time

import can

from cosim.conformance.context import Context, NotRun
from cosim.conformance.launcher import ControllerUnderTest
from cosim.conformance.registry import DRIVE, PROCESS, TRACE, CheckDef, select
from cosim.conformance.report import CheckResult, Outcome, Report, not_run
from cosim.conformance.spec import ControllerSpec


def check_controller(bus: can.BusABC, spec: ControllerSpec, *, bus_name: str = "",
                     controller: ControllerUnderTest | None = None, only: tuple[str, ...] | list[str] = (),
                     bus_option: str = "") -> Report:
    """Drive the controller listening on ``bus`` (or ``controller``, started here and stopped at the end) through
    the checks named in ``only`` (all when empty, with what they require); ``bus`` stays open."""
    spec.validate()
    checks = select(only)
    t0 = time.monotonic()
    ctx = Context(bus, spec, controller)
    name = bus_name or str(getattr(bus, "channel_info", ""))
    if controller is not None:
        controller.start()
    try:
        for kind in (DRIVE, TRACE, PROCESS):
            for chk in checks:
                if chk.kind == kind:
                    ctx.results[chk.name] = _run(ctx, chk)
    finally:
        if controller is not None:
            controller.stop()
    results = [ctx.results[c.name] for c in checks]
    report = Report(bus=name, contract=ctx.main.codec.contract.database.version or "",
                    spec=_spec_dict(spec), results=results, duration_s=time.monotonic() - t0,
                    controller=controller.description if controller is not None else "")
    hs = ctx.results.get("handshake")
    if controller is None and hs is not None and not hs.passed and not list(ctx.main.trace.from_controller()) \
            and not ctx.main.trace.third_party:
        report.no_controller = no_controller_line(spec, name, bus_option)
    return report


def _run(ctx: Context, chk: CheckDef) -> CheckResult:
    for need in chk.requires:
        got = ctx.results.get(need)
        if got is None or not got.passed:
            why = "it failed" if got is not None and got.outcome is Outcome.FAIL else "it was not run"
            return not_run(chk.name, f"needs {need} ({why})")
    try:
        return chk.fn(ctx)
    except NotRun as exc:
        return not_run(chk.name, exc.why, *exc.details)


def no_controller_line(spec: ControllerSpec, bus_name: str, bus_option: str = "") -> str:
    """One line: nothing answered, and how to start a controller for the check."""
    law = f"--gamma {spec.gammas[0]:g} --force-limit {spec.force_limits[0]:g}"
    on = f" --bus {bus_option}" if bus_option else ""
    return (f"no controller answered on {bus_name} within {spec.startup_timeout:g} s: start one with --controller "
            f"'python -m controller {law}' (or --controller builtin), or run `rotor-cosim controller {law}{on}` "
            "first")


def _spec_dict(spec: ControllerSpec) -> dict:
    return {"law": spec.law.to_dict(), "mode": spec.mode, "latency_budget": spec.latency_budget,
            "watchdog_timeout": spec.watchdog, "status_period": spec.status_period,
            "heartbeat_timeout": spec.heartbeat_timeout, "command_timeout": spec.command_timeout,
            "force_tolerance": spec.force_tolerance, "startup_timeout": spec.startup_timeout,
            "reply_timeout": spec.reply_timeout, "session": spec.session}
