"""Every ControllerStatus field against what the checker saw (contract sections 5 and 6).

The checker knows each frame it put on the bus and what the contract says the controller must make of it, so
it knows the counters the controller must report, up to a constant (what the controller counted before the
check). A status is sent somewhere between two frames of the checker: after the last measurement whose answer
came before it, before the first frame sent after it arrived, and (when its LastSampleIndex names one of those
measurements) after that measurement and before the next. A field passes when one constant explains every
status for some such cut; the first status no constant explains is the failure. The controller's own frames
(FramesSent, WatchdogTrips, SaturationDuty) arrive in its sending order, so those are exact.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

from buscontract.messages import ControllerMode, ControllerState, ControllerStatus, PlantState
from cosim.conformance.context import Context, NotRun
from cosim.conformance.registry import TRACE, check
from cosim.conformance.report import CheckResult, failed, passed, skipped
from cosim.conformance.trace import ACCEPTED, FOREIGN, IGNORED, Trace

U32 = 2**32
_USES = ("law",)  # the traffic judged when only these checks are selected
_RX_FIELDS = ("received", "rejected_dlc", "rejected_id", "rejected_crc", "rejected_counter", "rejected_format",
              "lost_frames", "frames_ignored", "control_samples")
_SIGNAL = {"received": "FramesReceived", "rejected_dlc": "RejectedDlc", "rejected_id": "RejectedId",
           "rejected_crc": "RejectedCrc", "rejected_counter": "RejectedCounter", "rejected_format": "RejectedFormat",
           "lost_frames": "LostFrames", "frames_ignored": "FramesIgnored", "control_samples": "ControlSamples"}
_STATUS_FIELD = {"received": "frames_received"}
_EFFECT_FIELD = {"dlc": "rejected_dlc", "unknown_id": "rejected_id", "crc": "rejected_crc",
                 "counter": "rejected_counter", "format": "rejected_format", FOREIGN: "frames_ignored",
                 IGNORED: "frames_ignored"}


@dataclass
class Window:
    """One status and the cuts it may reflect: the first ``lo`` .. ``hi`` events of the checker's timeline."""

    t: float
    status: ControllerStatus
    lo: int
    hi: int


@dataclass
class Model:
    """Cumulative counts over the timeline of frames the controller received, and the status windows."""

    cum: dict[str, list[int]]
    last_index: list[int | None]
    windows: list[Window]


def _timeline(tr: Trace) -> list[tuple[float, str, int | None, int | None, int | None]]:
    """(time, effect, frame id, counter, SampleIndex of an accepted measurement) of every frame the controller
    received: the checker's and, as foreign ones, other nodes'."""
    out = [(s.t, s.effect, None if s.msg.is_extended_id else s.msg.arbitration_id,
            s.msg.data[2] if len(s.msg.data) > 2 else None, s.index if s.is_measurement else None) for s in tr.sent]
    out += [(r.t, FOREIGN, None, None, None) for r in tr.received if not r.from_controller]
    out.sort(key=lambda e: e[0])
    return out


def build_model(tr: Trace) -> Model:
    """The cumulative counts and, for each status after the first answered measurement, its window."""
    events = _timeline(tr)
    cum = {f: [0] for f in _RX_FIELDS}
    last_index: list[int | None] = [None]
    prev_counter: dict[int, int] = {}
    for _t, effect, fid, counter, index in events:
        inc = dict.fromkeys(_RX_FIELDS, 0)
        inc["received"] = 1
        if effect == ACCEPTED:
            if fid is not None and counter is not None:
                if fid in prev_counter:
                    inc["lost_frames"] = (counter - prev_counter[fid] - 1) % 256
                prev_counter[fid] = counter
            if index is not None:
                inc["control_samples"] = 1
        elif effect in _EFFECT_FIELD:
            inc[_EFFECT_FIELD[effect]] = 1
        for f in _RX_FIELDS:
            cum[f].append(cum[f][-1] + inc[f])
        last_index.append(index if index is not None else last_index[-1])
    times = [e[0] for e in events]
    sent_pos = {id(s): i for i, s in enumerate(tr.sent)}
    answered_at: list[tuple[float, int]] = []  # (answer arrival, timeline position of the measurement)
    answers = tr.answers()
    for s in tr.sent:
        got = answers.get(sent_pos[id(s)]) if s.is_measurement else None
        if got:
            answered_at.append((got[0][0], bisect.bisect_right(times, s.t)))
    answered_at.sort()
    windows: list[Window] = []
    first = answered_at[0][0] if answered_at else None
    best = 0
    j = 0
    for t, status in tr.statuses():
        while j < len(answered_at) and answered_at[j][0] < t:
            best = max(best, answered_at[j][1])
            j += 1
        if first is None or t <= first:
            continue
        lo, hi = best, bisect.bisect_left(times, t)
        named = [p for p in range(lo, hi + 1) if last_index[p] == status.last_sample_index]
        if named:  # LastSampleIndex says which measurement was processed last: the cut follows it
            lo, hi = named[0], named[-1]
        windows.append(Window(t, status, lo, hi))
    return Model(cum, last_index, windows)


def _model(ctx: Context) -> Model:
    m = ctx.main
    if not m.trace.statuses():
        raise NotRun("no ControllerStatus was accepted")
    model = ctx.episode("status_model", lambda: build_model(m.trace))
    if len(model.windows) < 1:
        raise NotRun("no ControllerStatus came after the first answered measurement")
    return model


def _where(ctx: Context, w: Window) -> str:
    t0 = ctx.main.trace.handshake_at or 0.0
    return f"ControllerStatus at {w.t - t0:.3f} s (LastSampleIndex {w.status.last_sample_index})"


def _consistent(ctx: Context, field: str, exact: bool) -> tuple[Window, str, str] | None:
    """The first window whose ``field`` no constant explains: (window, expected, observed); else None.

    ``exact`` False: the status may count more (other nodes' traffic on a shared bus)."""
    model = _model(ctx)
    attr = _STATUS_FIELD.get(field, field)
    cum = model.cum[field]
    possible: set[int] | None = None
    first_obs = None
    for w in model.windows:
        obs = getattr(w.status, attr)
        if first_obs is None:
            first_obs, first_w = obs, w
        if not exact:
            low = cum[w.lo] - cum[first_w.hi]
            if (obs - first_obs) % U32 < low:
                return w, f"{_SIGNAL[field]} at least +{low} since the first status after the first answer", \
                    f"+{(obs - first_obs) % U32}"
            continue
        cands = {(obs - cum[p]) % U32 for p in range(w.lo, w.hi + 1)}
        new = cands if possible is None else possible & cands
        if not new:
            c = min(possible)  # type: ignore[arg-type]
            lo, hi = (c + cum[w.lo]) % U32, (c + cum[w.hi]) % U32
            exp = f"{_SIGNAL[field]} = {lo}" if lo == hi else f"{_SIGNAL[field]} in [{lo}, {hi}]"
            d_lo, d_hi = (lo - first_obs) % U32, (hi - first_obs) % U32
            delta = f"+{d_lo}" if d_lo == d_hi else f"+{d_lo}..{d_hi}"
            return w, f"{exp} ({delta} since the first status after the first answer)", \
                f"{obs} (+{(obs - first_obs) % U32})"
        possible = new
    return None


def _field_check(ctx: Context, name: str, fields: tuple[str, ...], what: str, exact: bool = True) -> CheckResult:
    model = _model(ctx)
    for f in fields:
        bad = _consistent(ctx, f, exact)
        if bad is not None:
            w, exp, obs = bad
            return failed(name, _where(ctx, w), exp, obs, what)
    suffix = "" if exact else " (at least: other traffic on this bus)"
    return passed(name, f"{len(model.windows)} status frames agree with the frames the checker sent{suffix}")


@check("status_frames_received", "5/6", "FramesReceived counts every frame received", kind=TRACE, requires=(),
       uses=_USES)
def status_frames_received(ctx: Context) -> CheckResult:
    return _field_check(ctx, "status_frames_received", ("received",), "every frame the controller received",
                        exact=ctx.main.trace.private)


@check("status_rejected", "5", "RejectedFormat, RejectedId, RejectedDlc, RejectedCrc, RejectedCounter count the "
       "frames dropped at each step", kind=TRACE, requires=(), uses=_USES)
def status_rejected(ctx: Context) -> CheckResult:
    return _field_check(ctx, "status_rejected", ("rejected_format", "rejected_id", "rejected_dlc", "rejected_crc",
                                                 "rejected_counter"), "the frames dropped, by reason")


@check("status_lost_frames", "5.9", "LostFrames adds each counter gap of the frames used", kind=TRACE, requires=(),
       uses=_USES)
def status_lost_frames(ctx: Context) -> CheckResult:
    return _field_check(ctx, "status_lost_frames", ("lost_frames",), "the counter gaps")


@check("status_frames_ignored", "5.7/5.8", "FramesIgnored counts frames of other sessions and of its own kind",
       kind=TRACE, requires=(), uses=_USES)
def status_frames_ignored(ctx: Context) -> CheckResult:
    return _field_check(ctx, "status_frames_ignored", ("frames_ignored",), "other sessions' and own-kind frames",
                        exact=ctx.main.trace.private)


@check("status_control_samples", "6", "ControlSamples counts law evaluations (accepted measurements)", kind=TRACE,
       requires=(), uses=_USES)
def status_control_samples(ctx: Context) -> CheckResult:
    return _field_check(ctx, "status_control_samples", ("control_samples",), "the accepted measurements")


@check("status_last_sample_index", "6", "LastSampleIndex is that of the latest accepted measurement", kind=TRACE,
       requires=(), uses=_USES)
def status_last_sample_index(ctx: Context) -> CheckResult:
    name = "status_last_sample_index"
    model = _model(ctx)
    for w in model.windows:
        allowed = {model.last_index[p] for p in range(w.lo, w.hi + 1)} - {None}
        if allowed and w.status.last_sample_index not in allowed:
            shown = " or ".join(str(i) for i in sorted(allowed))  # type: ignore[type-var]
            return failed(name, _where(ctx, w), f"LastSampleIndex {shown} (the latest accepted measurement)",
                          str(w.status.last_sample_index))
    return passed(name, f"{len(model.windows)} status frames name the latest accepted measurement")


def _own_frames_before(ctx: Context, t: float) -> list:
    return [r for r in ctx.main.trace.from_controller() if r.t <= t]


def _exact_over_statuses(ctx: Context, name: str, signal: str, value, count) -> CheckResult:  # type: ignore[no-untyped-def]
    """A field that is a constant plus a count of the controller's own frames up to each status."""
    statuses = ctx.main.trace.statuses()
    if not statuses:
        raise NotRun("no ControllerStatus was accepted")
    c0 = None
    t0 = ctx.main.trace.handshake_at or statuses[0][0]
    for t, s in statuses:
        n = count(t)
        c = (value(s) - n) % U32
        if c0 is None:
            c0 = c
        elif c != c0:
            return failed(name, f"ControllerStatus at {t - t0:.3f} s", f"{signal} = {(c0 + n) % U32}",
                          str(value(s)), "counted from the controller's own frames before it")
    return passed(name, f"{len(statuses)} status frames agree with the controller's frames")


@check("status_frames_sent", "6", "FramesSent counts commands and status frames, the status itself included",
       kind=TRACE, requires=(), uses=_USES)
def status_frames_sent(ctx: Context) -> CheckResult:
    return _exact_over_statuses(ctx, "status_frames_sent", "FramesSent", lambda s: s.frames_sent,
                                lambda t: len(_own_frames_before(ctx, t)))


def _raw_commands(ctx: Context, t: float) -> list[dict]:
    codec = ctx.main.codec
    layout = codec._layouts[codec.command.name]  # noqa: SLF001 (flags of every command sent, valid or not)
    return [layout.unpack(bytes(r.msg.data)) for r in _own_frames_before(ctx, t)
            if r.msg.arbitration_id == codec.command.frame_id and len(r.msg.data) == codec.command.length]


@check("status_watchdog_trips", "6", "WatchdogTrips counts the trips (one failsafe command each)", kind=TRACE,
       requires=(), uses=_USES)
def status_watchdog_trips(ctx: Context) -> CheckResult:
    return _exact_over_statuses(ctx, "status_watchdog_trips", "WatchdogTrips", lambda s: s.watchdog_trips,
                                lambda t: sum(int(c["Failsafe"]) for c in _raw_commands(ctx, t)))


@check("status_saturation_duty", "6", "SaturationDuty_i = commands with actuator i saturated / commands sent (0 "
       "before any)", kind=TRACE, requires=(), uses=_USES)
def status_saturation_duty(ctx: Context) -> CheckResult:
    name = "status_saturation_duty"
    m = ctx.main
    if not m.reference.fresh:
        return skipped(name, "the controller had sent commands before this check")
    statuses = m.trace.statuses()
    if not statuses:
        raise NotRun("no ControllerStatus was accepted")
    t0 = m.trace.handshake_at or statuses[0][0]
    for t, s in statuses:
        cmds = _raw_commands(ctx, t)
        for i in (0, 1):
            sat = sum(int(c[f"SaturatedActuator{i + 1}"]) for c in cmds)
            duty = sat / len(cmds) if cmds else 0.0
            if round(duty / 1e-4) != round(s.saturation_duty[i] / 1e-4):
                return failed(name, f"ControllerStatus at {t - t0:.3f} s", f"SaturationDuty{i + 1} = {duty:.4f} "
                              f"({sat} of {len(cmds)} commands saturated)", f"{s.saturation_duty[i]:.4f}")
    return passed(name, f"{len(statuses)} status frames agree with the saturation flags of the commands sent")


@check("status_deadline_misses", "6", "DeadlineMisses never decreases; it stays as it is in lock-step, and grows in "
       "real time by at most the answers the checker got more than a sample period after their measurement",
       kind=TRACE, requires=(), uses=_USES)
def status_deadline_misses(ctx: Context) -> CheckResult:
    name = "status_deadline_misses"
    tr = ctx.main.trace
    statuses = tr.statuses()
    if not statuses:
        raise NotRun("no ControllerStatus was accepted")
    t0 = tr.handshake_at or statuses[0][0]
    first = statuses[0][1].deadline_misses
    prev = first
    period = 1.0 / ctx.spec.sample_rate
    answers = tr.answers()
    pos = {id(s): i for i, s in enumerate(tr.sent)}
    slow = sorted(got[0][0] for s in tr.sent if s.is_measurement and (got := answers[pos[id(s)]])
                  and got[0][0] - s.t > period)  # arrival times of answers later than a period, as the checker saw
    for t, s in statuses:
        v = s.deadline_misses
        where = f"ControllerStatus at {t - t0:.3f} s"
        if (v - prev) % U32 > U32 // 2:
            return failed(name, where, f"DeadlineMisses >= {prev}", str(v))
        if not ctx.spec.realtime and v != first:
            return failed(name, where, f"DeadlineMisses {first} (lock-step)", str(v))
        bound = bisect.bisect_left(slow, t)
        if ctx.spec.realtime and (v - first) % U32 > bound:
            return failed(name, where, f"DeadlineMisses at most {first + bound} (+{bound}: the answers that took "
                          f"longer than a sample period, {period * 1e3:.3g} ms, to reach the checker)", str(v))
        prev = v
    return passed(name, f"{len(statuses)} status frames: DeadlineMisses {first} .. {prev}")


def _expected_states(ctx: Context, t: float) -> set[ControllerState]:
    """The states the contract allows for a status arriving at ``t``."""
    m = ctx.main
    tr = m.trace
    failsafes = [ft for ft, c in tr.commands() if c.failsafe and ft < t]
    meas = [s for s in tr.sent if s.is_measurement and s.t < t]
    answers = tr.answers()
    pos = {id(s): i for i, s in enumerate(tr.sent)}

    def answered(s) -> bool:  # type: ignore[no-untyped-def]
        got = answers.get(pos[id(s)])
        return bool(got) and got[0][0] < t

    stop_sent = any(s.label == "PlantStatus" and s.msg.data[3] == PlantState.STOP for s in tr.sent if s.t < t)
    extra = {ControllerState.SHUTDOWN} if stop_sent else set()
    if failsafes:
        after = [s for s in meas if s.t > failsafes[-1]]
        if not after:
            return {ControllerState.FAILSAFE} | extra
        return ({ControllerState.RUNNING} if any(answered(s) for s in after) else
                {ControllerState.FAILSAFE, ControllerState.RUNNING}) | extra
    if not meas:
        return ({ControllerState.INIT} if m.reference.fresh else set(ControllerState) - {ControllerState.SHUTDOWN})
    if any(answered(s) for s in meas):
        return {ControllerState.RUNNING} | extra
    return {ControllerState.INIT, ControllerState.RUNNING} | extra


@check("status_state", "6", "CtrlState: INIT before the first measurement, RUNNING while they come, FAILSAFE after a "
       "trip, SHUTDOWN only in the last frame", kind=TRACE, requires=(), uses=_USES)
def status_state(ctx: Context) -> CheckResult:
    name = "status_state"
    statuses = ctx.main.trace.statuses()
    if not statuses:
        raise NotRun("no ControllerStatus was accepted")
    t0 = ctx.main.trace.handshake_at or statuses[0][0]
    for k, (t, s) in enumerate(statuses):
        last = k == len(statuses) - 1
        allowed = _expected_states(ctx, t)
        if s.state is ControllerState.SHUTDOWN and not last:
            return failed(name, f"ControllerStatus at {t - t0:.3f} s", "SHUTDOWN only in the last status",
                          "SHUTDOWN, then more status frames")
        if s.state not in allowed:
            return failed(name, f"ControllerStatus at {t - t0:.3f} s", "CtrlState " + " or ".join(
                sorted(a.name for a in allowed)), s.state.name)
    return passed(name, f"{len(statuses)} status frames with the state the traffic implies")


@check("status_identity", "6a", "every ControllerStatus says its session, the configured CtrlMode and "
       "CtrlContractVersion 2", kind=TRACE, requires=(), uses=_USES)
def status_identity(ctx: Context) -> CheckResult:
    name = "status_identity"
    m = ctx.main
    statuses = m.trace.statuses()
    if not statuses:
        raise NotRun("no ControllerStatus was accepted")
    mode = ControllerMode.REALTIME if ctx.spec.realtime else ControllerMode.LOCKSTEP
    t0 = m.trace.handshake_at or statuses[0][0]
    for t, s in statuses:
        where = f"ControllerStatus at {t - t0:.3f} s"
        if s.mode is not mode:
            return failed(name, where, f"CtrlMode {mode.name}", s.mode.name)
        if s.contract_version != m.link.version:
            return failed(name, where, f"CtrlContractVersion {m.link.version}", str(s.contract_version))
    return passed(name, f"{len(statuses)} status frames: session 0x{m.session:04X}, {mode.name}, contract "
                        f"version {m.link.version}")
