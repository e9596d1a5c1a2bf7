"""How a controller ends (contract sections 6 and 6a): PlantStatus STOP, a master of another contract version,
a lost master heartbeat, SIGTERM. All but STOP end a fresh instance the checker starts for the check."""

from __future__ import annotations

from buscontract.endpoint import ContractMismatchError, ControllerExitedError
from buscontract.messages import ControllerState, PlantState, PlantStatus
from cosim.conformance.checks.law import reach
from cosim.conformance.context import Context, NotRun
from cosim.conformance.launcher import LaunchError
from cosim.conformance.link import Master
from cosim.conformance.registry import PROCESS, check
from cosim.conformance.report import CheckResult, failed, passed, skipped

NEEDS_START = "needs a controller the checker starts (--controller or --controller-stdio): it ends the controller"


def _cannot_restart(ctx: Context, name: str) -> CheckResult | None:
    """A skip when the check would end a controller it may not (not started by the checker, or --keep-running)."""
    if ctx.controller is None:
        return skipped(name, NEEDS_START)
    if not ctx.spec.shutdown:
        return skipped(name, "--keep-running: the controller is not ended")
    return None


def _exit_code(ctx: Context, timeout: float) -> int | None:
    return ctx.controller.wait(timeout) if ctx.controller is not None else None


def _final_status(ctx: Context, since: float, within: float) -> tuple[float, object] | None:
    """The first SHUTDOWN status received after ``since`` within ``within`` s of it (the frames still queued
    when the process ends included)."""
    m = ctx.master

    def found() -> tuple[float, object] | None:
        return next(((t, s) for t, s in m.trace.statuses(since) if s.state is ControllerState.SHUTDOWN), None)
    while (left := since + within - m.clock()) > 0:
        m.poll(min(left, 0.1))
        if (got := found()) is not None:
            return got
        if not ctx.alive():
            m.listen(0.1)
            return found()
    return None


def _none_seen(ctx: Context, since: float) -> tuple[str, list[str]]:
    """(observed, details) when no SHUTDOWN status came: its frames dropped, or nothing came."""
    why, details = ctx.silence_reason(since)
    if ctx.controller is not None and not details:
        details = ctx.exit_details()
    return f"none ({why})", details


@check("shutdown", "6", "PlantStatus STOP brings a final ControllerStatus SHUTDOWN (within 3 s), then silence; a "
       "process the checker started exits with code 0")
def shutdown(ctx: Context) -> CheckResult:
    name = "shutdown"
    if not ctx.spec.shutdown:
        return skipped(name, "not asked (--keep-running: the controller keeps running)")
    ctx.require_alive()
    m = ctx.master
    t0 = m.clock()
    m.set_state(PlantState.STOP)
    final = _final_status(ctx, t0, 3.0)
    if final is None:
        states = ", ".join(s.state.name for _, s in m.trace.statuses(t0))
        observed, details = (states, ctx.exit_details()) if states else _none_seen(ctx, t0)
        return failed(name, "ControllerStatus.CtrlState", "SHUTDOWN within 3 s", observed, "after PlantStatus STOP",
                      *details)
    t_quiet = m.clock() + 0.3
    while (left := t_quiet - m.clock()) > 0:
        m.poll(left)
    extra = [r for r in m.trace.from_controller(final[0]) if r.t > final[0]]
    if extra:
        return failed(name, "controller frames after its SHUTDOWN status", "none", f"{len(extra)} more")
    summary = f"SHUTDOWN status {final[0] - t0:.3f} s after PlantStatus STOP, then silence"
    if ctx.controller is not None:
        code = _exit_code(ctx, 5.0)
        if code != 0:
            return failed(name, "the controller process", "exit code 0",
                          "still running after 5 s" if code is None else f"exit code {code}", "",
                          *ctx.exit_details())
        summary += "; process exit code 0"
    return passed(name, summary)


def _fresh(ctx: Context) -> Master:
    """Restart the controller and pair with it; NotRun when that fails."""
    spec = ctx.spec
    try:
        ctx.controller.restart()  # type: ignore[union-attr]
    except LaunchError as exc:
        raise NotRun(str(exc)) from None
    m = ctx.fresh_master()
    try:
        status = m.link.wait_for_controller(spec.startup_timeout, pair=spec.session is None, alive=ctx.alive)
    except (ContractMismatchError, ControllerExitedError, TimeoutError) as exc:
        raise NotRun(f"the restarted controller did not answer: {exc}", ctx.exit_details()) from None
    m.trace.handshake_at = m.clock()
    m.reference.fresh = status.control_samples == 0
    m.set_state(PlantState.RUNNING)
    us = reach(ctx)
    m.drive([(0.3 * us[0], -0.3 * us[1]), (0.0, 0.0), (-0.2 * us[0], 0.1 * us[1])])
    return m


@check("contract_version", "6a", "a PlantStatus of its session with another contract version ends the controller: "
       "one line naming the versions, exit code 1", kind=PROCESS, requires=("handshake",))
def contract_version(ctx: Context) -> CheckResult:
    name = "contract_version"
    if (skip := _cannot_restart(ctx, name)) is not None:
        return skip
    m = _fresh(ctx)
    theirs = m.link.version + 1
    m.endpoint.send(PlantStatus(PlantState.RUNNING, ctx.spec.sample_rate, 0, m.session, theirs))
    deadline = m.clock() + 2.0
    while m.clock() < deadline and ctx.alive():  # the heartbeat (version 2) goes on: only the mismatch ends it
        m.listen(0.05)
    code = ctx.controller.exit_status()
    lines = ctx.controller.stderr_tail(20)
    said = [ln for ln in lines if f"version {theirs}" in ln]
    frame = f"the controller after a PlantStatus of contract version {theirs}"
    if code is None:
        return failed(name, frame, "exit code 1 within 2 s", "it kept running", "", *ctx.exit_details())
    if code != 1:
        return failed(name, frame, "exit code 1", f"exit code {code}", "", *ctx.exit_details())
    if not said:
        return failed(name, frame, f"a stderr line naming version {theirs}", "none", "", *ctx.exit_details())
    return passed(name, f"exit code 1: {said[-1].strip()}")


@check("heartbeat_loss", "6a", "a bound controller that receives no PlantStatus of its session for its heartbeat "
       "timeout sends ControllerStatus SHUTDOWN and exits with code 1", kind=PROCESS, requires=("handshake",))
def heartbeat_loss(ctx: Context) -> CheckResult:
    name = "heartbeat_loss"
    if (skip := _cannot_restart(ctx, name)) is not None:
        return skip
    timeout = ctx.spec.heartbeat_timeout
    m = _fresh(ctx)
    m.heartbeat_on = False
    t_last = max(s.t for s in m.trace.sent if s.label == "PlantStatus")
    late = timeout + max(0.5, 0.5 * timeout)
    final = _final_status(ctx, t_last, late + 0.5)
    frame = f"ControllerStatus SHUTDOWN after the heartbeat stopped (timeout {timeout:g} s)"
    window = f"within [{timeout:g}, {late:g}] s of the last PlantStatus"
    if final is None:
        observed, details = _none_seen(ctx, t_last)
        return failed(name, frame, window, observed, "", *details)
    dt = final[0] - t_last
    if not 0.95 * timeout - 0.002 <= dt <= late:
        return failed(name, frame, window, f"after {dt:.3f} s")
    code = _exit_code(ctx, 3.0)
    if code != 1:
        return failed(name, "the controller process after the heartbeat loss", "exit code 1",
                      "still running" if code is None else f"exit code {code}", "", *ctx.exit_details())
    return passed(name, f"SHUTDOWN {dt:.3f} s after the last PlantStatus (timeout {timeout:g} s), exit code 1")


@check("signal_shutdown", "6", "SIGTERM ends the controller cleanly: a final ControllerStatus SHUTDOWN, exit code 0",
       kind=PROCESS, requires=("handshake",))
def signal_shutdown(ctx: Context) -> CheckResult:
    name = "signal_shutdown"
    if (skip := _cannot_restart(ctx, name)) is not None:
        return skip
    m = _fresh(ctx)
    t0 = m.clock()
    ctx.controller.terminate()
    final = _final_status(ctx, t0, 3.0)
    code = _exit_code(ctx, 3.0)
    if final is None:
        observed, details = _none_seen(ctx, t0)
        return failed(name, "ControllerStatus after SIGTERM", "SHUTDOWN within 3 s", observed, "", *details)
    if code != 0:
        return failed(name, "the controller process after SIGTERM", "exit code 0",
                      "still running" if code is None else f"exit code {code}", "", *ctx.exit_details())
    return passed(name, f"SHUTDOWN status {final[0] - t0:.3f} s after SIGTERM, exit code 0")
