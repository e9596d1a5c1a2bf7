"""What a receiver does with every frame (contract section 5): each broken frame dropped at its step, not acted
on, and counted exactly; another session's frames and frames of its own kind ignored; counter gaps counted."""

from __future__ import annotations

from collections.abc import Callable

import can

from buscontract.endpoint import random_session
from buscontract.messages import ControllerState, PlantState
from cosim.conformance.context import Context
from cosim.conformance.link import U_MAX, own_kind_frames
from cosim.conformance.reference import fmt_force, mismatch
from cosim.conformance.registry import check
from cosim.conformance.report import CheckResult, failed, passed
from cosim.conformance.trace import ACCEPTED, FOREIGN, IGNORED

BAD_INDEX = 0x7F000000  # sample indices of injected frames, far from the checker's own
_SIGNAL = {"rejected_crc": "RejectedCrc", "rejected_counter": "RejectedCounter", "rejected_dlc": "RejectedDlc",
           "rejected_id": "RejectedId", "rejected_format": "RejectedFormat", "lost_frames": "LostFrames",
           "frames_ignored": "FramesIgnored"}
_COUNTED = ("rejected_crc", "rejected_counter", "rejected_dlc", "rejected_id", "rejected_format", "lost_frames")


BIG = (U_MAX, -U_MAX)  # a displacement whose force is distinctive (saturated) if the controller wrongly used it


def _status_before(ctx: Context):  # type: ignore[no-untyped-def]
    """A ControllerStatus that counts every frame sent so far: the previous injection's, if only good frames
    followed it, else the next one (measurements keep flowing meanwhile)."""
    m = ctx.master
    mark = ctx.status_mark
    if mark is not None and all(s.effect == ACCEPTED for s in m.trace.sent[mark[1]:]):
        return mark[0]
    return m.next_status(3 * ctx.spec.status_period + 1.0)


def injection(ctx: Context, name: str, what: str, send_bad: Callable[[int], None], counted: dict[str, int],
              accepted: bool = False, on_counter: str = "") -> CheckResult:
    """Send one broken (or odd but valid, ``accepted``) frame and judge what the controller made of it.

    ``counted``: the status counters it must move (others must stay), e.g. {"rejected_crc": 1, "lost_frames": 1};
    ``on_counter``: what a RejectedCounter rise means when a good frame after it goes unanswered.
    """
    ctx.require_responsive()
    m, spec = ctx.master, ctx.spec
    before = _status_before(ctx)
    if before is None:
        return failed(name, "ControllerStatus before the injection", "a frame to read the counters from", "none")
    bad_index = BAD_INDEX + len(ctx.results)
    t0 = m.clock()
    n_sent = len(m.trace.sent)
    send_bad(bad_index)
    bad_u = next((s.u for s in m.trace.sent[n_sent:] if s.u is not None), None)
    replies = m.drive([(0.0, 0.0)] * (max(m.reference.delays) + 1))
    after = m.next_status(3 * spec.status_period + 1.0)
    ctx.status_mark = (after, len(m.trace.sent))
    acted = [c for _, c in m.trace.commands(t0) if c.sample_index == bad_index]
    frame = f"ActuatorCommand answering SampleIndex {bad_index} ({what})"
    if accepted and not acted:
        observed, details = ctx.no_reply(next(s for s in m.trace.sent[n_sent:] if s.index == bad_index),
                                         spec.reply_timeout)
        return failed(name, frame, "a command (the frame is valid)", observed, "", *details)
    if not accepted and acted:
        return failed(name, frame, "no command", f"force {fmt_force(acted[0].force)}", "the frame was acted on")
    shutdown = [s for _, s in m.trace.statuses(t0) if s.state is ControllerState.SHUTDOWN]
    if shutdown or not ctx.alive():
        return failed(name, f"the controller after {what}", "it goes on", "a SHUTDOWN status" if shutdown else
                      "its process ended", "the frame was acted on", *ctx.exit_details())
    for sent, cmd in replies:
        exp = m.reference.expected(sent.evaluation)
        if cmd is None:
            observed, details = ctx.no_reply(sent, spec.reply_timeout)
            moved = _moved(before, after)
            if moved:
                observed += f"; ControllerStatus since the injection: {moved}"
            hint = on_counter if on_counter and "RejectedCounter" in moved else ""
            return failed(name, f"ActuatorCommand answering SampleIndex {sent.index} (the good frame after {what})",
                          "a reply", observed, hint, *details)
        bad = None if exp is None else mismatch(cmd, exp, spec.force_tolerance, magnitude_only=True)
        if bad:
            took = bad_u is not None and not accepted and \
                mismatch(cmd, m.reference.quantized(bad_u), spec.force_tolerance, magnitude_only=True) is None
            return failed(name, f"ActuatorCommand answering SampleIndex {sent.index}", *bad,
                          "the delay line took the bad frame" if took else f"after {what}")
    if after is None:
        return failed(name, "ControllerStatus after the injection", "a frame", "none")
    fields = [*_COUNTED, *(f for f in counted if f not in _COUNTED)]
    deltas = {f: (getattr(after, f) - getattr(before, f)) % 2**32 for f in fields}
    want = {f: counted.get(f, 0) for f in fields}
    for f in fields:
        exact = f != "frames_ignored" or m.trace.private
        if deltas[f] != want[f] and (exact or deltas[f] < want[f]):
            return failed(name, f"ControllerStatus.{_SIGNAL[f]}", f"+{want[f]}", f"+{deltas[f]}", f"after {what}")
    shown = ", ".join(f"{_SIGNAL[f]} +{v}" for f, v in want.items() if v) or "nothing"
    verb = "used" if accepted else "dropped, not acted on"
    return passed(name, f"{what}: {verb}; counted {shown}")


def _moved(before, after) -> str:  # type: ignore[no-untyped-def]
    """The counters that moved between two statuses, e.g. ``RejectedCounter +1``."""
    if before is None or after is None:
        return ""
    moved = [(f, (getattr(after, f) - getattr(before, f)) % 2**32) for f in _COUNTED]
    return ", ".join(f"{_SIGNAL[f]} +{d}" for f, d in moved if d)


def _send(ctx: Context, make: Callable[[int], can.Message], effect: str, label: str) -> Callable[[int], None]:
    return lambda idx: ctx.master.inject(make(idx), effect, label, idx)  # type: ignore[func-returns-value]


def _flip_crc(msg: can.Message) -> can.Message:
    msg.data[0] ^= 0x01
    return msg


@check("e2e_remote_frame", "5.1", "a remote (or error) frame is dropped as format (RejectedFormat)")
def e2e_remote_frame(ctx: Context) -> CheckResult:
    fid = ctx.master.codec.measurement.frame_id

    def make(idx: int) -> can.Message:
        return can.Message(arbitration_id=fid, is_extended_id=False, is_remote_frame=True, is_fd=False, dlc=0,
                           check=False)
    return injection(ctx, "e2e_remote_frame", f"a remote frame on id 0x{fid:X}",
                     _send(ctx, make, "format", "remote frame"), {"rejected_format": 1})


@check("e2e_unknown_id", "5.2", "a standard id not in the contract is dropped (RejectedId)")
def e2e_unknown_id(ctx: Context) -> CheckResult:
    m = ctx.master
    fid = m.codec.measurement.frame_id + 5

    def make(idx: int) -> can.Message:
        msg = m.encode_measurement(BIG, idx, counter="peek")
        return can.Message(arbitration_id=fid, is_extended_id=False, is_fd=True, bitrate_switch=True,
                           data=msg.data, check=False)
    return injection(ctx, "e2e_unknown_id", f"a measurement on id 0x{fid:X} (not in the DBC)",
                     _send(ctx, make, "unknown_id", "unknown id"), {"rejected_id": 1})


@check("e2e_extended_id", "5.2", "an extended (29-bit) id is dropped (RejectedId), even one equal to a contract id")
def e2e_extended_id(ctx: Context) -> CheckResult:
    m = ctx.master
    fid = m.codec.measurement.frame_id

    def make(idx: int) -> can.Message:
        msg = m.encode_measurement(BIG, idx, counter="peek")
        return can.Message(arbitration_id=fid, is_extended_id=True, is_fd=True, bitrate_switch=True,
                           data=msg.data, check=False)
    return injection(ctx, "e2e_extended_id", f"a measurement on the extended id 0x{fid:08X}",
                     _send(ctx, make, "unknown_id", "extended id"), {"rejected_id": 1})


@check("e2e_wrong_length", "5.3", "a frame of another length than the DBC's is dropped (RejectedDlc)")
def e2e_wrong_length(ctx: Context) -> CheckResult:
    m = ctx.master
    meas = m.codec.measurement

    def make(idx: int) -> can.Message:
        msg = m.encode_measurement(BIG, idx)
        data = m.protect(bytearray(msg.data[:12]), meas.name)
        return can.Message(arbitration_id=meas.frame_id, is_extended_id=False, is_fd=True, bitrate_switch=True,
                           data=data, check=False)
    return injection(ctx, "e2e_wrong_length", f"a 12-byte {meas.name} (DBC: {meas.length})",
                     _send(ctx, make, "dlc", "12 bytes"), {"rejected_dlc": 1, "lost_frames": 1})


@check("e2e_classic_frame", "5.3/5.4", "a classic CAN frame (no FD flag) on a contract id is dropped; a bus carries "
       "at most 8 bytes in one, so the length check (step 3, RejectedDlc) drops it before the FD check (step 4)")
def e2e_classic_frame(ctx: Context) -> CheckResult:
    m = ctx.master

    def make(idx: int) -> can.Message:
        msg = m.encode_measurement(BIG, idx)
        return can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False, is_fd=False,
                           data=msg.data[:8], check=False)
    return injection(ctx, "e2e_classic_frame", "a classic CAN frame of 8 bytes on the measurement's id",
                     _send(ctx, make, "dlc", "classic frame"), {"rejected_dlc": 1, "lost_frames": 1})


@check("e2e_bad_crc", "5.5", "a frame whose E2E CRC is wrong is dropped (RejectedCrc)")
def e2e_bad_crc(ctx: Context) -> CheckResult:
    m = ctx.master
    return injection(ctx, "e2e_bad_crc", "a measurement with a bad CRC",
                     _send(ctx, lambda idx: _flip_crc(m.encode_measurement(BIG, idx)), "crc", "bad CRC"),
                     {"rejected_crc": 1, "lost_frames": 1})


@check("e2e_wrong_data_id", "5.5", "a frame protected with another frame's data id is dropped (RejectedCrc)")
def e2e_wrong_data_id(ctx: Context) -> CheckResult:
    m = ctx.master

    def make(idx: int) -> can.Message:
        msg = m.encode_measurement(BIG, idx)
        msg.data = m.protect(bytearray(msg.data), m.codec.plant_status.name)
        return msg
    return injection(ctx, "e2e_wrong_data_id", "a measurement protected with PlantStatus' data id",
                     _send(ctx, make, "crc", "PlantStatus' data id"), {"rejected_crc": 1, "lost_frames": 1})


@check("e2e_undefined_enum", "5.6", "a PlantStatus with an undefined PlantState (7) is dropped as format, not "
       "taken for another state")
def e2e_undefined_enum(ctx: Context) -> CheckResult:
    m = ctx.master

    def send(idx: int) -> None:
        msg = m.plant_status_frame(PlantState.RUNNING)
        msg.data[3] = 7  # PlantState, bits 24-31: 7 & 3 would read as STOP
        msg.data = m.protect(bytearray(msg.data), m.codec.plant_status.name)
        m.inject(msg, "format", "PlantState 7")
        m.set_state(m.state)  # the next heartbeat at once: it shows the counter gap
    return injection(ctx, "e2e_undefined_enum", "a PlantStatus with PlantState 7", send,
                     {"rejected_format": 1, "lost_frames": 1})


@check("foreign_session", "5.7", "frames of another session (a measurement, PlantStatus STOP, PlantStatus of "
       "another contract version) are ignored before the counter check and counted in FramesIgnored")
def foreign_session(ctx: Context) -> CheckResult:
    m = ctx.master
    other = random_session({m.session})

    def send(idx: int) -> None:
        # the next counter of this session: a receiver that checks the counter before the session rejects the
        # checker's next measurement as a repeat
        m.inject(m.encode_measurement(BIG, idx, counter="peek", session=other), FOREIGN, "foreign measurement",
                 idx)
        m.inject(m.plant_status_frame(PlantState.STOP, session=other, counter=m.next_status_counter()), FOREIGN,
                 "foreign STOP")
        m.inject(m.plant_status_frame(PlantState.RUNNING, session=other, version=m.link.version + 1,
                                      counter=m.next_status_counter()), FOREIGN, "foreign version")
    return injection(ctx, "foreign_session", f"a measurement, a PlantStatus STOP and a PlantStatus of contract "
                     f"version {m.link.version + 1} of session 0x{other:04X}", send, {"frames_ignored": 3},
                     on_counter="the foreign frames carried this session's next counters: the controller checked "
                                "the counter before the session")


@check("own_kind_ignored", "5.8", "an ActuatorCommand or ControllerStatus of its session from another node is "
       "ignored (FramesIgnored), not rejected")
def own_kind_ignored(ctx: Context) -> CheckResult:
    m = ctx.master

    def send(idx: int) -> None:
        for msg in own_kind_frames(m):
            m.inject(msg, IGNORED, "own kind")
    return injection(ctx, "own_kind_ignored", "an ActuatorCommand and a ControllerStatus of this session (a "
                     "second controller)", send, {"frames_ignored": 2})


@check("e2e_repeated_counter", "5.9", "a frame repeating the previous accepted counter is dropped "
       "(RejectedCounter)")
def e2e_repeated_counter(ctx: Context) -> CheckResult:
    m = ctx.master

    def send(idx: int) -> None:
        m.drive([(0.0, 0.0)])
        m.inject(m.encode_measurement(BIG, idx, counter="previous"), "counter", "repeated counter", idx)
    return injection(ctx, "e2e_repeated_counter", "a measurement repeating the previous counter", send,
                     {"rejected_counter": 1})


@check("e2e_skipped_counter", "5.9", "a frame after a counter gap is used, the gap added to LostFrames")
def e2e_skipped_counter(ctx: Context) -> CheckResult:
    m = ctx.master

    def send(idx: int) -> None:
        m.skip_counters(2)  # two counter values never sent
        resume = m.next_index
        m.send_measurement((0.0, 0.0), index=idx)
        m.next_index = resume
    return injection(ctx, "e2e_skipped_counter", "a measurement after a counter gap of 2", send,
                     {"lost_frames": 2}, accepted=True)
