"""What the controller sent, judged on the recorded traffic: one answer per measurement, in time, and every frame
well formed (E2E CRC and counter, ids, CAN FD with BRS, lengths, sessions, unused bits 0)."""

from __future__ import annotations

import statistics

from buscontract.messages import Command
from buscontract.spec import CONTROLLER_NODE
from cosim.conformance.context import Context, NotRun
from cosim.conformance.diagnose import explain, summarize_drops
from cosim.conformance.registry import TRACE, check
from cosim.conformance.report import CheckResult, failed, passed
from cosim.conformance.trace import FOREIGN

_USES = ("law",)  # the traffic judged when only these checks are selected


def _measured(ctx: Context) -> list:
    sent = [s for s in ctx.main.trace.sent if s.is_measurement]
    if not sent:
        raise NotRun("no measurement was sent (the handshake failed)")
    return sent


@check("one_answer_per_measurement", "6", "every accepted measurement is answered by exactly one ActuatorCommand "
       "echoing its SampleIndex; no command echoes anything else (besides the watchdog's failsafe)", kind=TRACE,
       requires=(), uses=_USES)
def one_answer_per_measurement(ctx: Context) -> CheckResult:
    name = "one_answer_per_measurement"
    m = ctx.main
    tr = m.trace
    sent = _measured(ctx)
    answers = tr.answers()
    pos = {id(s): i for i, s in enumerate(tr.sent)}
    counts = [len(answers[pos[id(s)]]) for s in sent]
    missing = [s for s, n in zip(sent, counts, strict=True) if n == 0]
    twice = [(s, n) for s, n in zip(sent, counts, strict=True) if n > 1]
    injected = {s.index for s in tr.sent if not s.is_measurement and s.index is not None}
    stray = [(t, c) for t, c in tr.unanswerable_commands() if c.sample_index not in injected]
    total = len(sent)
    if missing:
        s = missing[0]
        drops = [r for r in tr.dropped(s.t) if r.msg.arbitration_id == m.codec.command.frame_id]
        details = summarize_drops(drops, m.codec, m.session) if drops else []
        pattern = " (every other one)" if total >= 4 and abs(len(missing) - total / 2) <= 2 and all(
            (b.evaluation - a.evaluation) == 2 for a, b in zip(missing, missing[1:], strict=False)) else ""
        return failed(name, f"ActuatorCommand answering SampleIndex {s.index}", "exactly one",
                      "none" + (" valid (its replies were dropped)" if drops else ""),
                      f"{len(missing)} of {total} measurements unanswered{pattern}", *details)
    if twice:
        s, n = twice[0]
        return failed(name, f"ActuatorCommands answering SampleIndex {s.index}", "exactly one", f"{n}",
                      f"{len(twice)} of {total} measurements answered more than once")
    if stray:
        t, c = stray[0]
        return failed(name, "ActuatorCommand with Failsafe=0", "one answering a measurement",
                      f"SampleIndexEcho {c.sample_index}, which no accepted measurement had",
                      f"{len(stray)} such commands")
    return passed(name, f"{total} measurements, each answered exactly once; no other commands besides failsafe ones")


def _percentile(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(q * len(s)))]


@check("reply_deadline", "6/7", "lock-step: every answer within the master's command timeout (0.25 s); real time: "
       "within the latency budget of L samples", kind=TRACE, requires=(), uses=_USES)
def reply_deadline(ctx: Context) -> CheckResult:
    name = "reply_deadline"
    spec = ctx.spec
    tr = ctx.main.trace
    sent = _measured(ctx)
    answers = tr.answers()
    pos = {id(s): i for i, s in enumerate(tr.sent)}
    lat = [(s, answers[pos[id(s)]][0][0] - s.t) for s in sent if answers[pos[id(s)]]]
    if not lat:
        raise NotRun("no measurement was answered (see one_answer_per_measurement)")
    values = [d for _, d in lat]
    med, p99, worst = statistics.median(values), _percentile(values, 0.99), max(values)
    if not spec.realtime:
        deadline = spec.command_timeout
        late = [(s, d) for s, d in lat if d > deadline]
        stats = f"median {med * 1e3:.2f} ms, p99 {p99 * 1e3:.2f} ms, max {worst * 1e3:.1f} ms"
        if late:
            s, d = late[0]
            return failed(name, f"ActuatorCommand answering SampleIndex {s.index}",
                          f"within {deadline:g} s (the lock-step master's command timeout)", f"after {d:.3f} s",
                          f"{len(late)} of {len(lat)} replies late; {stats}")
        return passed(name, f"{len(lat)} replies within {deadline:g} s: {stats}")
    rate, budget = spec.sample_rate, spec.latency_budget
    samples = [d * rate for d in values]
    late = [(s, d * rate) for s, d in lat if d * rate > budget]
    stats = (f"latency median {statistics.median(samples):.2f}, p99 {_percentile(samples, 0.99):.2f}, max "
             f"{max(samples):.1f} samples")
    pacing = f"; the checker itself sent {ctx.main.pacing_late} measurements late" if ctx.main.pacing_late else ""
    if len(late) > spec.max_late_fraction * len(lat):
        s, d = late[0]
        return failed(name, f"ActuatorCommand answering SampleIndex {s.index}",
                      f"before sample k + {budget} starts ({budget / rate * 1e3:.3g} ms at {rate:g} Hz)",
                      f"{d:.2f} samples later", f"{len(late)} of {len(lat)} answers late (allowed "
                      f"{spec.max_late_fraction:.1%}); {stats}{pacing}")
    return passed(name, f"{len(lat)} answers, {len(late)} later than {budget} samples: {stats}{pacing}")


@check("e2e_tx", "4", "every frame the controller sends has a valid E2E CRC and a counter +1 per frame of its id",
       kind=TRACE, requires=(), uses=_USES)
def e2e_tx(ctx: Context) -> CheckResult:
    name = "e2e_tx"
    m = ctx.main
    frames = list(m.trace.from_controller())
    if not frames:
        raise NotRun("the controller sent nothing")
    bad = [r for r in frames if r.reason in ("crc", "counter")]
    gaps = [r for r in frames if r.lost > 0]
    if bad or gaps:
        parts = []
        n_crc = sum(r.reason == "crc" for r in bad)
        if n_crc:
            parts.append(f"{n_crc} with a wrong CRC")
        if len(bad) - n_crc:
            parts.append(f"{len(bad) - n_crc} repeating the previous counter")
        if gaps:
            parts.append(f"{len(gaps)} after a counter gap ({sum(r.lost for r in gaps)} values skipped)")
        details = summarize_drops(bad, m.codec, m.session)
        if gaps:
            spec = m.codec.spec_for_id(gaps[0].msg.arbitration_id)
            details.append(f"{spec.name if spec else 'a frame'} with counter 0x{gaps[0].msg.data[2]:02X} came "
                           f"{gaps[0].lost} counter value(s) after the previous one")
        return failed(name, f"the controller's frames ({len(frames)})", "a valid E2E CRC and counter +1 per frame",
                      ", ".join(parts), "", *details)
    return passed(name, f"{len(frames)} frames, all with a valid E2E CRC and counter sequence")


@check("tx_frames", "1/2", "the controller sends only ActuatorCommand and ControllerStatus: 11-bit ids, CAN FD with "
       "bit-rate switch, the DBC's lengths, its own session", kind=TRACE, requires=(), uses=_USES)
def tx_frames(ctx: Context) -> CheckResult:
    name = "tx_frames"
    m = ctx.main
    frames = list(m.trace.from_controller())
    if not frames:
        raise NotRun("the controller sent nothing")
    problems: list[str] = []
    for r in frames:
        msg = r.msg
        if r.reason in ("dlc", "unknown_id", "format") or (r.reason == FOREIGN and isinstance(r.payload, Command)):
            problems.append(explain(msg, r.reason, m.codec, m.session))  # type: ignore[arg-type]
        elif not msg.bitrate_switch:
            problems.append(f"0x{msg.arbitration_id:X} without the bit-rate switch (BRS)")
    if problems:
        what = problems[0]
        return failed(name, f"the controller's frames ({len(frames)})", "ActuatorCommand (20 bytes) and "
                      f"ControllerStatus (64 bytes) of session 0x{m.session:04X}, CAN FD with BRS",
                      what, f"{len(problems)} such frames")
    return passed(name, f"{len(frames)} frames: only ActuatorCommand and ControllerStatus, 11-bit ids, CAN FD with "
                        "BRS, the DBC's lengths, this session")


def unused_mask(spec) -> int:  # type: ignore[no-untyped-def]
    """The bits of a frame no signal covers."""
    used = 0
    for s in spec.signals:
        used |= ((1 << s.length) - 1) << s.start
    return ((1 << (8 * spec.length)) - 1) & ~used


def _bit_ranges(bits: int) -> str:
    out, b = [], 0
    while bits >> b:
        if (bits >> b) & 1:
            e = b
            while (bits >> (e + 1)) & 1:
                e += 1
            out.append(f"{b}" if b == e else f"{b}-{e}")
            b = e + 1
        else:
            b += 1
    return ", ".join(out)


@check("tx_unused_bits", "3", "bits no signal covers are 0 in every frame", kind=TRACE, requires=(), uses=_USES)
def tx_unused_bits(ctx: Context) -> CheckResult:
    name = "tx_unused_bits"
    m = ctx.main
    frames = [r for r in m.trace.from_controller() if not r.msg.is_extended_id]
    if not frames:
        raise NotRun("the controller sent nothing")
    masks = {f.frame_id: (f, unused_mask(f)) for f in m.codec.contract.sent_by(CONTROLLER_NODE)}
    checked = 0
    for r in frames:
        spec_mask = masks.get(r.msg.arbitration_id)
        if spec_mask is None or len(r.msg.data) != spec_mask[0].length:
            continue
        checked += 1
        set_bits = int.from_bytes(bytes(r.msg.data), "little") & spec_mask[1]
        if set_bits:
            return failed(name, f"{spec_mask[0].name} bits {_bit_ranges(spec_mask[1])} (unused)", "0",
                          f"bits {_bit_ranges(set_bits)} set")
    return passed(name, f"{checked} frames with their unused bits 0")
