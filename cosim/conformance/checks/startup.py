"""Start-up (contract section 6a): the handshake, pairing, silence before the first measurement, the first counter."""

from __future__ import annotations

from buscontract.endpoint import ContractMismatchError, ControllerExitedError, random_session
from buscontract.messages import ControllerMode, ControllerState, ControllerStatus, PlantState
from cosim.conformance.context import Context
from cosim.conformance.diagnose import sample_index_of, summarize_drops
from cosim.conformance.registry import check
from cosim.conformance.report import CheckResult, failed, passed, skipped
from cosim.conformance.trace import FOREIGN

_MODE = {"lockstep": ControllerMode.LOCKSTEP, "realtime": ControllerMode.REALTIME}


@check("handshake", "6a", "a ControllerStatus of the checker's session answers PlantStatus INIT (a free controller "
       "pairs on PairRequest = 1): E2E valid, not SHUTDOWN, the configured CtrlMode, CtrlContractVersion 2",
       requires=())
def handshake(ctx: Context) -> CheckResult:
    m, spec = ctx.master, ctx.spec
    name = "handshake"
    t0 = m.clock()
    free = spec.session is None
    pairing = ctx.episode("pairing", lambda: _decoys(ctx) if free else None)
    left = max(spec.startup_timeout - (m.clock() - t0), 0.5 if pairing and pairing["announced"] else 0.0)
    try:
        status = m.link.wait_for_controller(left, pair=free, alive=ctx.alive if ctx.controller else None)
    except ContractMismatchError as exc:
        why = str(exc).removeprefix("controller: ")
        return failed(name, "contract version", f"version {m.link.version} ('{m.codec.contract.database.version}')",
                      why, "a status frame of another bus contract version")
    except ControllerExitedError:
        took = pairing["took"] if pairing else None
        why = f" (it had bound to session 0x{took:04X}, which did not ask for it)" if took is not None else ""
        return failed(name, "ControllerStatus", f"a frame within {spec.startup_timeout:g} s",
                      f"none: the controller process ended before it answered{why}", "", *ctx.exit_details())
    except TimeoutError:
        return _no_handshake(ctx, free)
    arrival = next(r.t for r in reversed(m.trace.received) if r.payload is status)
    m.trace.handshake_at = arrival
    ctx.handshake_status = status
    m.reference.fresh = status.control_samples == 0
    m.set_state(PlantState.RUNNING)
    m.heartbeat_on = True
    expect_mode = _MODE[spec.mode]
    version = f"CtrlContractVersion {status.contract_version} ('{m.codec.contract.database.version}')"
    if status.state is ControllerState.SHUTDOWN:
        return failed(name, "ControllerStatus.CtrlState", "INIT, RUNNING or FAILSAFE", "SHUTDOWN")
    if status.mode is not expect_mode:
        return failed(name, "ControllerStatus.CtrlMode", expect_mode.name, status.mode.name,
                      f"checked as a {spec.mode} controller (--mode)")
    return passed(name, f"ControllerStatus of session 0x{m.session:04X} after {arrival - t0:.2f} s: "
                        f"{status.state.name}, {status.mode.name}, {status.control_samples} samples so far; {version}")


def _decoys(ctx: Context) -> dict:
    """A free controller: wait for its announcement (CtrlSession 0), then offer it two sessions it must not take
    (PlantStatus INIT without PairRequest, PairRequest in RUNNING) before the checker's own pairing request."""
    m, spec = ctx.master, ctx.spec
    m.heartbeat_on = False  # no INIT of the checker's session before the decoys
    wait = spec.startup_timeout if ctx.controller is not None else min(spec.startup_timeout,
                                                                       3 * spec.status_period + 0.5)
    deadline = m.clock() + wait
    announced = None
    while announced is None and (left := deadline - m.clock()) > 0:
        r = m.poll(min(left, 0.1))
        if r is not None and r.from_controller:
            announced = r
        if ctx.controller is not None and not ctx.alive():
            break
    out = {"announced": announced, "decoys": (), "took": None}
    if announced is None or not isinstance(announced.payload, ControllerStatus) or announced.payload.session != 0:
        return out
    d1 = random_session({m.session})
    d2 = random_session({m.session, d1})
    out["decoys"] = (d1, d2)
    t = m.clock()
    for _ in range(2):
        m.inject(m.plant_status_frame(PlantState.INIT, session=d1, pair_request=False), FOREIGN,
                 "PlantStatus INIT without PairRequest of another session")
        m.inject(m.plant_status_frame(PlantState.RUNNING, session=d2, pair_request=True), FOREIGN,
                 "PlantStatus RUNNING with PairRequest of another session")
        m.listen(0.1)
    m.listen(max(0.1, spec.status_period))
    took = [r.payload for r in m.trace.received if r.t >= t and isinstance(r.payload, ControllerStatus)
            and r.payload.session in (d1, d2)]
    out["took"] = took[0].session if took else None
    return out


def _no_handshake(ctx: Context, free: bool) -> CheckResult:
    """The handshake timed out: say what the controller did instead, as far as the bus tells."""
    m, spec = ctx.master, ctx.spec
    name = "handshake"
    frame, expect = "ControllerStatus", f"one of session 0x{m.session:04X} within {spec.startup_timeout:g} s"
    tr = m.trace
    ours = [r for r in tr.received if r.from_controller]
    if m.link.mismatch:
        return failed(name, "contract version", f"version {m.link.version}", m.link.mismatch,
                      "a status frame of another bus contract version")
    bad = [r for r in ours if r.reason not in (None, FOREIGN)]
    if bad:
        return failed(name, frame, expect, f"none valid: {len(bad)} controller frames dropped by the receive checks",
                      "", *summarize_drops(bad, m.codec, m.session))
    zero = [r for r in ours if r.reason == FOREIGN and isinstance(r.payload, ControllerStatus)
            and r.payload.session == 0]
    if free and zero:
        observed, details = _probe_session_zero(ctx)
        return failed(name, frame, expect, observed, "", *details)
    others = sorted({r.payload.session for r in tr.received if r.reason == FOREIGN and r.payload is not None
                     and r.payload.session not in (0, m.session)})
    if others and not ours:
        return failed(name, frame, expect, "only frames of session " + ", ".join(f"0x{s:04X}" for s in others),
                      f"a controller bound to another session: check it with --session {others[0]}")
    took = (ctx.episode("pairing", lambda: None) or {}).get("took")
    if took is not None:
        return failed(name, frame, expect, f"the controller bound to session 0x{took:04X}, which did not ask for it",
                      "see the pairing check", *ctx.exit_details())
    if ctx.controller is not None:
        return failed(name, frame, expect, "no frame at all", "", *ctx.exit_details())
    return failed(name, frame, expect, "no frame at all", "nothing answers on this bus")


def _probe_session_zero(ctx: Context) -> tuple[str, list[str]]:
    """A free controller kept CtrlSession 0 after the pairing request: does it act on this session's frames?"""
    m = ctx.master
    sent = m.send_measurement((0.0, 0.0))
    m.listen(0.5)
    codec = m.codec
    for r in m.trace.received:
        if r.t >= sent.t and r.msg.arbitration_id == codec.command.frame_id and \
                sample_index_of(bytes(r.msg.data), codec) == sent.index:
            return ("ControllerStatus and ActuatorCommand with session 0x0000: it binds to PlantStatus INIT with "
                    "PairRequest = 1 but keeps sending as unbound (session 0)",
                    [f"its ActuatorCommand answering SampleIndex {sent.index} carries CmdSession 0x0000, not "
                     f"0x{m.session:04X}"])
    return ("only ControllerStatus with CtrlSession 0x0000 (free): it does not bind to PlantStatus INIT with "
            f"PairRequest = 1 of session 0x{m.session:04X}", [])


@check("pairing", "6a", "a free controller announces itself with CtrlSession 0 and binds only to PlantStatus INIT "
       "with PairRequest = 1", requires=(), uses=("handshake",))
def pairing(ctx: Context) -> CheckResult:
    name = "pairing"
    ep = ctx.episode("pairing", lambda: None)
    if ep is None:
        return skipped(name, "a bound controller (--session): it does not pair")
    ann = ep["announced"]
    status = ann.payload if ann is not None and isinstance(ann.payload, ControllerStatus) else None
    if status is None:
        if ctx.controller is not None:
            return failed(name, "ControllerStatus before pairing", "one with CtrlSession 0 (free)",
                          "none" if ann is None else "another frame first")
        return skipped(name, "no announcement seen (a free controller started before the check announced already)")
    if status.session != 0:
        return failed(name, "the first ControllerStatus", "CtrlSession 0x0000 (free)",
                      f"CtrlSession 0x{status.session:04X}")
    if ep["took"] is not None:
        d1, _ = ep["decoys"]
        which = "PlantStatus INIT without PairRequest" if ep["took"] == d1 else "a PairRequest in PlantStatus RUNNING"
        return failed(name, "ControllerStatus", "CtrlSession 0x0000 until the checker's PairRequest",
                      f"CtrlSession 0x{ep['took']:04X}", f"it bound to {which}")
    return passed(name, "announced with CtrlSession 0; ignored INIT without PairRequest and PairRequest in "
                        "RUNNING of two other sessions; bound on INIT with PairRequest")


@check("silent_before_first_measurement", "6", "no ActuatorCommand before the first measurement (the watchdog is "
       "armed by the first one)")
def silent_before_first_measurement(ctx: Context) -> CheckResult:
    name = "silent_before_first_measurement"
    m, spec = ctx.master, ctx.spec
    ctx.require_alive()
    if not m.reference.fresh or m.trace.first_measurement_at is not None:
        return skipped(name, "the controller had measurements before this check")
    wait = spec.watchdog + min(0.5, max(0.2, spec.watchdog / 2))
    t0 = m.trace.handshake_at or m.clock()
    m.idle(max(0.0, t0 + wait - m.clock()), feed=False)
    early = m.trace.commands()  # no measurement was sent yet
    if early:
        t, c = early[0]
        return failed(name, "ActuatorCommand", "none before the first measurement",
                      f"one {t - t0:.3f} s after the handshake (SampleIndexEcho {c.sample_index}, Failsafe "
                      f"{int(c.failsafe)})", f"{len(early)} commands")
    return passed(name, f"no command in the {wait:.2f} s after the handshake (watchdog {spec.watchdog:g} s)")


@check("e2e_first_counter", "5.9", "the first frame of an id of a session is accepted whatever its counter, and no "
       "frames are counted lost for it")
def e2e_first_counter(ctx: Context) -> CheckResult:
    name = "e2e_first_counter"
    m = ctx.master
    ctx.require_alive()
    if not m.reference.fresh or m.trace.first_measurement_at is not None:
        return skipped(name, "the controller had measurements of this session before")
    before = ctx.handshake_status
    m.skip_counters(0xA7)  # the first measurement carries counter 0xA7
    sent, cmd = m.drive([(0.0, 0.0)])[0]
    if cmd is None:
        observed, details = ctx.no_reply(sent, ctx.spec.reply_timeout)
        return failed(name, f"ActuatorCommand answering SampleIndex {sent.index} (the first measurement, counter "
                      "0xA7)", "a reply", observed, "", *details)
    after = m.next_status(3 * ctx.spec.status_period + 1.0)
    if after is None or before is None:
        return failed(name, "ControllerStatus after the first measurement", "a frame", "none")
    lost = (after.lost_frames - before.lost_frames) % 2**32
    rejected = (after.rejected_counter - before.rejected_counter) % 2**32
    if lost or rejected:
        return failed(name, "ControllerStatus after the first measurement (counter 0xA7)",
                      "LostFrames +0, RejectedCounter +0", f"LostFrames +{lost}, RejectedCounter +{rejected}")
    return passed(name, "the first measurement, counter 0xA7, answered; LostFrames +0")
