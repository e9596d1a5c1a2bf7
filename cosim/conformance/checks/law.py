"""The law and its delay line (contract section 6): sat(gamma u^3) per slot, N evaluations later."""

from __future__ import annotations

import math

from buscontract.messages import Command
from cosim.conformance.context import Context
from cosim.conformance.link import U_MAX
from cosim.conformance.reference import RAW_FORCE, fmt_u, mismatch, raw_force
from cosim.conformance.registry import check
from cosim.conformance.report import CheckResult, failed, passed, skipped
from cosim.conformance.trace import Sent


def u_sat(ctx: Context) -> tuple[float, float]:
    """Per slot, the displacement at which the force saturates [m] (inf for gamma 0)."""
    return tuple((f / abs(g)) ** (1 / 3) if g else math.inf  # type: ignore[return-value]
                 for g, f in zip(ctx.spec.gammas, ctx.spec.force_limits, strict=True))


def reach(ctx: Context) -> tuple[float, float]:
    """Per slot, the largest unsaturated displacement the frame carries [m]."""
    return tuple(min(u, U_MAX) for u in u_sat(ctx))  # type: ignore[return-value]


def slot_mismatch(cmd: Command, exp: Command, slot: int, tol: float) -> tuple[str, str] | None:
    """(expected, observed) when slot ``slot``'s force magnitude differs, else None."""
    o, e = abs(cmd.force[slot]), abs(exp.force[slot])
    if abs(raw_force(o) - raw_force(e)) > round(tol / RAW_FORCE):
        return f"|ForceActuator{slot + 1}| = {e:.6f} N", f"{o:.6f} N"
    return None


def first_missing(ctx: Context, replies: list[tuple[Sent, Command | None]], name: str) -> CheckResult | None:
    """A failed result for the first measurement left unanswered, else None."""
    for sent, cmd in replies:
        if cmd is None:
            observed, details = ctx.no_reply(sent, ctx.spec.reply_timeout)
            return failed(name, f"ActuatorCommand answering SampleIndex {sent.index}", "a reply", observed, "",
                          *details)
    return None


@check("sampling_delay", "6", "the command answering evaluation k carries the law of evaluation k - N (per slot; "
       "zero force before)")
def sampling_delay(ctx: Context) -> CheckResult:
    name = "sampling_delay"
    ctx.require_responsive()
    m, spec = ctx.master, ctx.spec
    want = spec.delays
    observable = [s for s in (0, 1) if spec.gammas[s] != 0]
    if not observable:
        m.drive([(0.0, 0.0)] * (max(want) + 2))
        return skipped(name, "gamma = 0: every force is zero, the delay is not observable")
    length = max(want) + 6
    amp = [0.9 * r for r in reach(ctx)]
    points = [(amp[0] * (0.2 + 0.8 * (j + 1) / length) * (-1) ** j, -0.5 * amp[1] * (0.2 + 0.8 * (j + 1) / length)
               * (-1) ** j) for j in range(length)]
    replies = m.drive(points, stop_on_miss=False)  # all of them: a pattern of missing replies shows
    miss = first_missing(ctx, replies, name)
    if miss is not None:
        return miss

    def matches(d: int, slot: int) -> tuple[str, str, Sent] | None:
        for sent, cmd in replies:
            exp = m.reference.expected(sent.evaluation, (d, d))
            if exp is None:
                continue
            bad = slot_mismatch(cmd, exp, slot, spec.force_tolerance)  # type: ignore[arg-type]
            if bad:
                return (*bad, sent)
        return None

    found = {s: [d for d in range(0, length - 2) if matches(d, s) is None] for s in observable}
    if all(found[s] and found[s][0] == want[s] for s in observable):
        per = f"{want[0]} samples" if want[0] == want[1] else f"{want[0]} and {want[1]} samples (slots 1, 2)"
        return passed(name, f"{per}: the command answering sample k carries the law of sample k - N"
                      + (", zero before" if m.reference.fresh and max(want) else ""))
    if all(found[s] for s in observable):
        seen = tuple(found[s][0] if s in found else want[s] for s in (0, 1))
        m.reference.delays = seen  # later checks judge the law with the delay the controller has
        return failed(name, "ActuatorCommand sequence", f"delay {want[0]}, {want[1]} samples (slots 1, 2)",
                      f"delay {seen[0]}, {seen[1]} samples", "later checks use the observed delay")
    s = next(s for s in observable if not found[s])
    exp_text, obs_text, sent = matches(want[s], s)  # type: ignore[misc]
    return failed(name, f"ActuatorCommand answering SampleIndex {sent.index}", exp_text, obs_text,
                  f"no delay in 0..{length - 3} explains slot {s + 1}'s commands")


def _law_points(ctx: Context) -> tuple[list[tuple[float, float]], bool]:
    us = reach(ctx)
    unit = [(0.1, -0.1), (-0.5, 0.5), (0.9, 0.3), (-0.9, -0.7), (0.33, -0.95)]
    unsat = [(0.0, 0.0), (1e-9, -1e-9), *((a * us[0], b * us[1]) for a, b in unit)]
    sats = u_sat(ctx)
    sat: list[tuple[float, float]] = []
    if any(s < U_MAX / 1.1 for s in sats):
        s1, s2 = (min(s, U_MAX) for s in sats)
        sat = [(min(1.1 * s1, U_MAX), -min(1.1 * s2, U_MAX)), (-min(2 * s1, U_MAX), 0.5 * s2),
               (0.2 * s1, min(3 * s2, U_MAX)), (-U_MAX, -U_MAX), (U_MAX, 0.0)]
    return unsat + sat, bool(sat)


def _law_episode(ctx: Context) -> dict:
    m = ctx.master
    points, reachable = _law_points(ctx)
    replies = m.drive(points + [(0.0, 0.0)] * max(m.reference.delays))
    fails: dict[str, list[tuple]] = {"law": [], "saturation": []}  # (frame, expected, observed, details...)
    counted = {"law": 0, "saturation": 0}
    d1, d2 = m.reference.delays
    for j, (sent, cmd) in enumerate(replies):
        exp = m.reference.expected(sent.evaluation)
        if j < max(d1, d2) or exp is None:  # the law of measurements before this episode
            continue
        which = "saturation" if any(exp.saturated) else "law"
        counted[which] += 1
        u = (m.reference.history[sent.evaluation - d1][0], m.reference.history[sent.evaluation - d2][1])
        earlier = f"{d1} samples earlier" if d1 == d2 else f"{d1} and {d2} samples earlier"
        frame = f"ActuatorCommand answering SampleIndex {sent.index} ({fmt_u(u)}, {earlier})"
        if cmd is None:
            observed, details = ctx.no_reply(sent, ctx.spec.reply_timeout)
            fails[which].append((frame, "a reply", observed, *details))
            continue
        bad = mismatch(cmd, exp, ctx.spec.force_tolerance)
        if bad:
            fails[which].append((frame, *bad))
    return {"fails": fails, "counted": counted, "reachable": reachable}


def _judge(ctx: Context, name: str) -> CheckResult:
    def run() -> dict:
        ctx.require_responsive()
        return _law_episode(ctx)
    ep = ctx.episode("law", run)
    n = ep["counted"][name]
    if name == "saturation" and not ep["reachable"]:
        return skipped(name, f"F_max is not reachable within |u_yf| <= {U_MAX * 1e3:g} mm")
    if ep["fails"][name]:
        frame, exp_t, obs_t, *details = ep["fails"][name][0]
        return failed(name, frame, exp_t, obs_t, f"{len(ep['fails'][name])} of {n} commands differ or are missing",
                      *details)
    what = "clipped to +-F_max with the flag set" if name == "saturation" else "sat(gamma u^3) with sign, flags clear"
    tol = ctx.spec.force_tolerance
    return passed(name, f"{n} commands {what}, " + ("bit for bit" if tol == 0 else f"within {tol:g} N"))


@check("law", "6", "f_i = sat(gamma_i u_i^3, +-F_max,i) computed ((gamma u) u) u in double precision, sign included, "
       "saturation flags clear", requires=("handshake",))
def law(ctx: Context) -> CheckResult:
    return _judge(ctx, "law")


@check("saturation", "6", "forces clipped to +-F_max with SaturatedActuator_i = 1 exactly when clipped")
def saturation(ctx: Context) -> CheckResult:
    return _judge(ctx, "saturation")


@check("sample_index_gaps", "6", "every measurement is answered with its own SampleIndex, also across skipped "
       "indices and the wrap at 2^32; the delay line counts evaluations, not indices")
def sample_index_gaps(ctx: Context) -> CheckResult:
    name = "sample_index_gaps"
    ctx.require_responsive()
    m = ctx.master
    base = m.next_index
    indices = [base, base + 1, base + 6, base + 7, base + 18, base + 19, 0xFFFFFFFE, 0xFFFFFFFF, 0, 1]
    us = reach(ctx)
    points = [(0.3 * us[0] * (1 + j % 3) / 3 * (-1) ** j, 0.6 * us[1] * (1 + j % 4) / 4 * (-1) ** (j + 1))
              for j in range(len(indices))]
    replies = m.drive(points, indices)
    m.next_index = base + 20
    miss = first_missing(ctx, replies, name)
    if miss is not None:
        return miss
    for sent, cmd in replies:
        exp = m.reference.expected(sent.evaluation)
        if exp is None:
            continue
        bad = mismatch(cmd, exp, ctx.spec.force_tolerance)  # type: ignore[arg-type]
        if bad:
            return failed(name, f"ActuatorCommand answering SampleIndex {sent.index} (after a gap in the indices)",
                          bad[0], bad[1], "the delay line counts law evaluations, not sample indices")
    return passed(name, f"{len(indices)} measurements with gaps of 5 and 11 and the wrap 0xFFFFFFFF -> 0: each "
                        "answered with its index, forces from the evaluations N earlier")
