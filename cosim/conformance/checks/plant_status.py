"""The PlantStatus states a controller must take in its stride, and the ControllerStatus period (section 6)."""

from __future__ import annotations

import statistics

from buscontract.messages import ControllerState, PlantState
from cosim.conformance.checks.law import reach
from cosim.conformance.context import Context
from cosim.conformance.reference import mismatch
from cosim.conformance.registry import check
from cosim.conformance.report import CheckResult, failed, passed


@check("plant_states_informational", "6", "PlantStatus INIT, RUNNING and PAUSED are informational: the controller "
       "goes on answering")
def plant_states_informational(ctx: Context) -> CheckResult:
    name = "plant_states_informational"
    ctx.require_responsive()
    m, spec = ctx.master, ctx.spec
    us = reach(ctx)
    t0 = m.clock()
    checked = 0
    for state in (PlantState.PAUSED, PlantState.INIT, PlantState.RUNNING):
        m.set_state(state)
        points = [(0.4 * us[0] * (-1) ** j, 0.2 * us[1] * (-1) ** j) for j in range(6)]
        for _ in range(2):  # two heartbeat periods in this state
            replies = m.drive(points)
            for sent, cmd in replies:
                exp = m.reference.expected(sent.evaluation)
                if cmd is None:
                    observed, details = ctx.no_reply(sent, spec.reply_timeout)
                    return failed(name, f"ActuatorCommand answering SampleIndex {sent.index} (PlantStatus "
                                  f"{state.name})", "a reply", observed, "", *details)
                bad = None if exp is None else mismatch(cmd, exp, spec.force_tolerance)
                if bad:
                    return failed(name, f"ActuatorCommand answering SampleIndex {sent.index} (PlantStatus "
                                  f"{state.name})", *bad)
                checked += 1
            m.idle(m.heartbeat_period)
    shut = [s for _, s in m.trace.statuses(t0) if s.state is ControllerState.SHUTDOWN]
    if shut:
        return failed(name, "ControllerStatus.CtrlState", "not SHUTDOWN", "SHUTDOWN", "after PAUSED or INIT")
    return passed(name, f"{checked} commands right while the heartbeat said PAUSED, INIT, then RUNNING")


@check("status_rate", "6", "ControllerStatus every status period: median interval within 20 %, none longer than "
       "3 periods + 0.25 s")
def status_rate(ctx: Context) -> CheckResult:
    name = "status_rate"
    ctx.require_responsive()
    m, period = ctx.master, ctx.spec.status_period
    window = max(1.0, 8 * period)
    t0 = m.clock()
    m.idle(window)
    times = [t for t, _ in m.trace.statuses(t0)]
    gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
    expect = f"every {period * 1e3:.0f} ms +- 20 %"
    if len(gaps) < 2:
        return failed(name, "ControllerStatus", expect, f"{len(times)} frames", f"in {window:.1f} s")
    med, longest = statistics.median(gaps), max(gaps)
    if abs(med - period) > 0.2 * period:
        return failed(name, "ControllerStatus interval", expect, f"median {med * 1e3:.1f} ms",
                      f"{len(times)} frames in {window:.1f} s")
    if longest > 3 * period + 0.25:
        return failed(name, "ControllerStatus interval", f"at most {(3 * period + 0.25) * 1e3:.0f} ms",
                      f"{longest * 1e3:.0f} ms", f"median {med * 1e3:.1f} ms")
    return passed(name, f"{len(times)} frames in {window:.1f} s: median interval {med * 1e3:.1f} ms, longest "
                        f"{longest * 1e3:.1f} ms")
