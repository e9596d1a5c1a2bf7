"""The watchdog (contract section 6): one zero-force Failsafe command after T s without a measurement, the delay
line kept (lock-step) or emptied (real time), recovery with the next measurement; dropped frames feed nothing."""

from __future__ import annotations

from buscontract.endpoint import random_session
from buscontract.messages import Command, ControllerState
from cosim.conformance.checks.law import reach
from cosim.conformance.context import Context, NotRun
from cosim.conformance.reference import fmt_force, mismatch
from cosim.conformance.registry import check
from cosim.conformance.report import CheckResult, failed, passed, skipped
from cosim.conformance.trace import FOREIGN, Sent


def late_bound(timeout: float) -> float:
    """The latest a failsafe may come after the last measurement [s] (scheduling on a loaded host)."""
    return timeout + max(0.5, 0.5 * timeout)


def _points(ctx: Context, n: int) -> list[tuple[float, float]]:
    """``n`` distinct non-zero unsaturated displacements (so a held force or an emptied line shows)."""
    us = reach(ctx)
    return [(0.5 * us[0] * (0.4 + 0.6 * j / n) * (-1) ** j, -0.6 * us[1] * (0.4 + 0.6 * j / n) * (-1) ** j)
            for j in range(n)]


def _history(ctx: Context, n: int) -> list[tuple[Sent, Command | None]]:
    """``n`` non-zero measurements and their answers."""
    return ctx.master.drive(_points(ctx, n))


def _trip(ctx: Context, dropped: bool = False) -> dict:
    """Stop the measurements (``dropped``: keep sending frames the controller must drop), wait for the failsafe,
    stay silent a few status periods (a repeated failsafe shows), then recover with non-zero measurements."""
    m, spec = ctx.master, ctx.spec
    timeout = spec.watchdog
    n = max(m.reference.delays) + 3
    if spec.realtime:  # the stream ends with non-zero measurements: no zeros after them
        last = m.stream(_points(ctx, n))[-1]
    else:
        history = _history(ctx, n)
        last = history[-1][0]
        if history[-1][1] is None:
            observed, details = ctx.no_reply(last, spec.reply_timeout)
            raise NotRun(f"no reply to SampleIndex {last.index} before the pause: {observed}", details)
    t_last = last.t
    trips0 = ctx.master.trace.statuses()[-1][1].watchdog_trips if m.trace.statuses() else 0
    late = late_bound(timeout)
    other = random_session({m.session})
    failsafe = None
    next_drop = m.clock()
    while (left := t_last + late + 0.5 - m.clock()) > 0 and failsafe is None:
        if dropped and m.clock() >= next_drop:
            _send_dropped(ctx, other)
            next_drop = m.clock() + min(0.02, timeout / 5)
        m.poll(min(left, max(next_drop - m.clock(), 0.0)) if dropped else left)
        failsafe = next(((t, c) for t, c in m.trace.commands(t_last) if c.failsafe), None)
        if not ctx.alive():
            break
    out: dict = {"last": last, "t_last": t_last, "failsafe": failsafe, "trips0": trips0, "late": late,
                 "status": None, "recovery": [], "status2": None, "extra": []}
    if failsafe is None:
        out["others"] = [(t, c) for t, c in m.trace.commands(t_last) if c.sample_index != last.index]
        return out
    quiet = max(3.5 * spec.status_period, 0.35)
    t_quiet = m.clock()
    m.idle(quiet, feed=False)
    out["status"] = next((s for t, s in m.trace.statuses(failsafe[0])), None)
    out["extra"] = [(t, c) for t, c in m.trace.commands(failsafe[0]) if t > failsafe[0]]
    out["quiet"] = m.clock() - t_quiet
    out["recovery"] = _history(ctx, max(m.reference.delays) + 2)
    out["status2"] = m.next_status(3 * spec.status_period + 1.0)
    return out


def _send_dropped(ctx: Context, other: int) -> None:
    """Frames the controller must drop or ignore: a bad CRC, a repeated counter, another session's measurement."""
    m = ctx.master
    msg = m.encode_measurement((1e-4, -1e-4), 0x7E000001)
    msg.data[0] ^= 0x01
    m.inject(msg, "crc", "bad CRC (watchdog)", 0x7E000001)
    m.inject(m.encode_measurement((1e-4, -1e-4), 0x7E000002, counter="previous"), "counter",
             "repeated counter (watchdog)", 0x7E000002)
    m.inject(m.encode_measurement((1e-4, -1e-4), 0x7E000003, counter="peek", session=other), FOREIGN,
             "foreign measurement (watchdog)", 0x7E000003)


def _episode(ctx: Context, name: str = "trip", dropped: bool = False) -> dict:
    def run() -> dict:
        ctx.require_responsive()
        return _trip(ctx, dropped)
    return ctx.episode(name, run)


def _need_failsafe(ep: dict) -> None:
    if ep["failsafe"] is None:
        raise NotRun("no failsafe command came (see the watchdog check)")


@check("watchdog", "6", "T s after the last accepted measurement (within [T, T + max(0.5 s, T/2)]) a Failsafe "
       "command, WatchdogTrips + 1, CtrlState FAILSAFE")
def watchdog(ctx: Context) -> CheckResult:
    name = "watchdog"
    ep = _episode(ctx)
    timeout, late = ctx.spec.watchdog, ep["late"]
    frame = f"ActuatorCommand with Failsafe=1 after the last measurement (SampleIndex {ep['last'].index})"
    window = f"within [{timeout:.3g}, {late:.3g}] s"
    if ep["failsafe"] is None:
        others = ep.get("others") or []
        extra = f"; {len(others)} other commands (Failsafe=0)" if others else ""
        return failed(name, frame, window, f"none within {late + 0.5:.3g} s{extra}", "measurements stopped",
                      *(ctx.exit_details() if not ctx.alive() else []))
    dt = ep["failsafe"][0] - ep["t_last"]
    if not (0.95 * timeout - 0.002 <= dt <= late):
        return failed(name, frame, window, f"after {dt:.3f} s")
    status = ep["status"]
    if status is None or status.state is not ControllerState.FAILSAFE or status.watchdog_trips != ep["trips0"] + 1:
        obs = "none" if status is None else f"{status.state.name}, WatchdogTrips {status.watchdog_trips}"
        return failed(name, "ControllerStatus after the failsafe command", f"FAILSAFE, WatchdogTrips "
                      f"{ep['trips0'] + 1}", obs)
    return passed(name, f"Failsafe command {dt:.3f} s after the last measurement (timeout {timeout:g} s), status "
                        "FAILSAFE, WatchdogTrips + 1")


@check("failsafe_command", "6", "the failsafe command: forces 0, saturation flags 0, Failsafe = 1, SampleIndexEcho "
       "= the last accepted SampleIndex (whatever the forces before)", uses=("watchdog",))
def failsafe_command(ctx: Context) -> CheckResult:
    name = "failsafe_command"
    ep = _episode(ctx)
    _need_failsafe(ep)
    _, fc = ep["failsafe"]
    idx = ep["last"].index
    if fc.force != (0.0, 0.0) or any(fc.saturated) or fc.sample_index != idx:
        return failed(name, "ActuatorCommand with Failsafe=1", f"force (0, 0) N, flags clear, SampleIndexEcho {idx}",
                      f"force {fmt_force(fc.force)}, saturated {tuple(int(s) for s in fc.saturated)}, "
                      f"SampleIndexEcho {fc.sample_index}", "the commands before it had non-zero forces")
    return passed(name, f"zero force, flags clear, echoing SampleIndex {idx} (the last command's force was non-zero)")


@check("watchdog_once", "6", "one failsafe command per trip and nothing more while no measurement comes",
       uses=("watchdog",))
def watchdog_once(ctx: Context) -> CheckResult:
    name = "watchdog_once"
    ep = _episode(ctx)
    _need_failsafe(ep)
    extra = ep["extra"]
    if extra:
        t, c = extra[0]
        what = "Failsafe=1" if c.failsafe else f"Failsafe=0, SampleIndexEcho {c.sample_index}"
        return failed(name, f"ActuatorCommands in the {ep['quiet']:.2f} s after the failsafe one",
                      "none", f"{len(extra)} ({what}, {t - ep['failsafe'][0]:.3f} s after it)")
    return passed(name, f"one failsafe command, then nothing for {ep['quiet']:.2f} s")


@check("watchdog_delay_line", "6", "after a trip the delay line is kept in lock-step (the answers stay "
       "reproducible) and emptied in real time (stale forces never return)", uses=("watchdog",))
def watchdog_delay_line(ctx: Context) -> CheckResult:
    name = "watchdog_delay_line"
    ep = _episode(ctx)
    _need_failsafe(ep)
    n = max(ctx.master.reference.delays)
    if n == 0:
        return skipped(name, "delay 0: there is no delay line")
    what = "emptied (real time)" if ctx.spec.realtime else "kept (lock-step)"
    for sent, cmd in ep["recovery"][:n]:
        exp = ctx.master.reference.expected(sent.evaluation)
        if cmd is None or exp is None:
            continue
        bad = mismatch(cmd, exp, ctx.spec.force_tolerance)
        if bad:
            return failed(name, f"ActuatorCommand answering SampleIndex {sent.index} (recovery)", *bad,
                          f"the delay line must be {what}; the measurements before the trip were non-zero")
    return passed(name, f"the first {n} answers after the trip carry the delay line {what}")


@check("watchdog_recovery", "6", "the next accepted measurement after a trip is answered normally (Failsafe = 0) "
       "and CtrlState is RUNNING again", uses=("watchdog",))
def watchdog_recovery(ctx: Context) -> CheckResult:
    name = "watchdog_recovery"
    ep = _episode(ctx)
    _need_failsafe(ep)
    for sent, cmd in ep["recovery"]:
        if cmd is None:
            observed, details = ctx.no_reply(sent, ctx.spec.reply_timeout)
            return failed(name, f"ActuatorCommand answering SampleIndex {sent.index} (recovery)", "a reply", observed,
                          "", *details)
    status2 = ep["status2"]
    if status2 is None or status2.state is not ControllerState.RUNNING:
        return failed(name, "ControllerStatus.CtrlState after recovery", "RUNNING",
                      "none" if status2 is None else status2.state.name)
    return passed(name, f"{len(ep['recovery'])} measurements answered after the trip, status RUNNING")


@check("watchdog_ignores_dropped", "5", "dropped and foreign frames do not feed the watchdog (a dropped frame has no "
       "effect besides its counter)", uses=("watchdog",))
def watchdog_ignores_dropped(ctx: Context) -> CheckResult:
    name = "watchdog_ignores_dropped"
    _need_failsafe(_episode(ctx))
    ep = _episode(ctx, "trip_dropped", dropped=True)
    timeout, late = ctx.spec.watchdog, ep["late"]
    if ep["failsafe"] is None:
        return failed(name, f"ActuatorCommand with Failsafe=1 after the last valid measurement (SampleIndex "
                      f"{ep['last'].index})", f"within [{timeout:.3g}, {late:.3g}] s",
                      f"none within {late + 0.5:.3g} s",
                      "bad-CRC, repeated-counter and foreign measurements kept coming: they fed the watchdog")
    dt = ep["failsafe"][0] - ep["t_last"]
    if dt > late:
        return failed(name, "ActuatorCommand with Failsafe=1", f"within [{timeout:.3g}, {late:.3g}] s",
                      f"after {dt:.3f} s", "dropped frames delayed the trip")
    return passed(name, f"Failsafe command {dt:.3f} s after the last valid measurement while dropped and foreign "
                        "frames kept coming")
