"""The one lock-step loop of runs and sweeps, with the controller exchange behind a small interface.

One controller sample is one communication step:
1. The plant's horizontal foundation displacements go out as a Measurement (``Exchange.send``).
2. The previous sample is logged while the controller computes (``SampleLog.flush``).
3. The command comes back. In lock-step the master waits for exactly this answer (``Exchange.receive``)
   and applies it at once; in real time it takes what has arrived (``Exchange.poll``) and applies the
   command answering sample k - L, L being the latency budget (docs/timing.md).
4. The forces go into the FMU's inputs, and the FMU advances by 1/sample_rate.

Two exchanges implement it: :class:`BusExchange` (the controller process over CAN) and
:class:`InProcessExchange` (the codec and ``controller.core`` in this process, bit for bit the
same numbers). Faults (controller death or hang, contact, a sensor leaving its DBC range,
Ctrl-C) end the run with an event; the caller finalizes the log.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from buscontract.messages import Command, Measurement
from buscontract.realtime import gc_paused
from controller.law import ControlLaw
from cosim.conformance.law_monitor import LawMonitor, LawMonitorReport
from cosim.log.cdr import encode_f64_block
from cosim.log.schemas import plant_type
from cosim.log.writer import LogWriteError
from cosim.run.digest import RunDigest
from cosim.run.exchange import Exchange
from cosim.run.latency import LatencyBudget
from cosim.run.plant_fmu import PlantError, PlantSample
from cosim.run.tapbus import FaultPlan


@dataclass(frozen=True)
class LoopOptions:
    """How the master talks to the controller."""

    sample_rate_hz: float = 5000.0
    mode: str = "lockstep"  # or "realtime"
    command_timeout_s: float = 0.25  # lock-step: a command later than this is a missed sample
    max_missed: int = 20  # consecutive missed commands before the controller counts as dead or hung
    on_controller_failure: str = "stop"  # or "open-loop": go on with zero actuator force
    faults: FaultPlan = field(default_factory=FaultPlan)
    handle_signals: bool = True  # Ctrl-C / SIGTERM end the loop between samples (main thread only)
    latency_budget_samples: int = 1  # real time: the command answering sample k takes effect at k + L
    keep_samples: bool = False  # also keep every sample in memory (RunRecord.samples; tests, short studies)
    law: ControlLaw | None = None  # the law the controller was told: every command is checked against it
    pause_gc: bool = False  # keep the cyclic garbage collector out of the loop (buscontract.realtime.gc_paused)


@dataclass
class Samples:
    """Every sample of a run, kept only when asked for (``LoopOptions.keep_samples``: tests, short studies);
    the summary and the figures need only the run's digest (:class:`cosim.run.digest.RunDigest`).

    ``u_yf``, ``force`` and ``saturated`` are per bus slot (the DBC's two actuator slots: slot s is the
    scenario's actuator s, a slot without an actuator stays 0); ``relative`` covers every bearing.
    """

    t: np.ndarray
    relative: np.ndarray  # (n_bearings, 2, n) journal-minus-foundation of each bearing, m
    u_yf: np.ndarray  # (2, n) horizontal displacement of each slot's foundation, m
    force: np.ndarray  # (2, n) applied actuator force per slot, N
    saturated: np.ndarray  # (2, n) bool
    failsafe: np.ndarray  # (n,) bool
    eccentricity: np.ndarray  # (n_bearings, n)
    n: int = 0

    @classmethod
    def allocate(cls, n: int, n_bearings: int = 2) -> Samples:
        z2 = np.zeros((2, n))
        return cls(np.zeros(n), np.zeros((n_bearings, 2, n)), z2.copy(), z2.copy(), np.zeros((2, n), bool),
                   np.zeros(n, bool), np.zeros((n_bearings, n)))

    def trimmed(self) -> Samples:
        n = self.n
        return Samples(self.t[:n], self.relative[:, :, :n], self.u_yf[:, :n], self.force[:, :n],
                       self.saturated[:, :n], self.failsafe[:n], self.eccentricity[:, :n], n)


@dataclass
class RunRecord:
    """What the loop measured: the run's digest (bounded memory, whatever the duration), every sample when
    kept, how the run ended, its misses and timing."""

    digest: RunDigest
    samples: Samples | None = None
    n: int = 0
    end_reason: str = "completed"
    end_detail: str = ""
    missed_commands: int = 0
    deadline_misses: int = 0
    wall_s: float = 0.0
    latency: LatencyBudget = field(default_factory=LatencyBudget)
    master_overruns: int = 0  # real time: cycles the master itself started more than half a sample late
    worst_lateness_s: float = 0.0
    law_check: LawMonitorReport | None = None  # every command against the law (None: not checked)

    def _kept(self) -> Samples:
        if self.samples is None:
            raise AttributeError("this run kept no samples (LoopOptions.keep_samples): read its log, or its digest")
        return self.samples

    @property
    def t(self) -> np.ndarray:
        return self._kept().t[: self.n]

    @property
    def relative(self) -> np.ndarray:
        return self._kept().relative[:, :, : self.n]

    @property
    def relative1(self) -> np.ndarray:
        """(2, n) bearing 1's journal-minus-foundation, m."""
        return self.relative[0]

    @property
    def force(self) -> np.ndarray:
        return self._kept().force[:, : self.n]

    @property
    def u_yf(self) -> np.ndarray:
        return self._kept().u_yf[:, : self.n]

    @property
    def n_bearings(self) -> int:
        return self.digest.nb

    def trimmed(self) -> RunRecord:
        """The record with its samples (when kept) cut to the samples taken."""
        if self.samples is not None:
            self.samples.n = self.n
            self.samples = self.samples.trimmed()
        return self


#: the bus contract's actuator slots (UyfBearing1/2, ForceActuator1/2 in buscontract/rotor.dbc)
BUS_SLOTS = 2


@dataclass(frozen=True)
class SlotMap:
    """Which actuator (and so which foundation) each bus slot carries.

    Slot s (0-based) is the scenario's actuator s; its measured signal is the horizontal displacement
    ``u_yf`` of the foundation that actuator sits on. A slot without an actuator sends 0 and its
    command is ignored.
    """

    n_bearings: int
    actuator_bearings: tuple[int, ...]  # 0-based bearing under each actuator, in scenario order

    def __post_init__(self) -> None:
        if len(self.actuator_bearings) > BUS_SLOTS:
            raise ValueError(f"actuators: {len(self.actuator_bearings)} actuators, the bus contract carries at most "
                             f"{BUS_SLOTS} (its actuator slots)")
        # the slots' indexes into PlantSample.foundation, padded with -1 for an empty slot (read twice a cycle)
        object.__setattr__(self, "_slot_index", tuple(self.foundation_y) + (-1,) * (BUS_SLOTS - self.n_actuators))

    @property
    def n_actuators(self) -> int:
        return len(self.actuator_bearings)

    @property
    def foundation_y(self) -> tuple[int, ...]:
        """Index of each actuator's u_yf in ``PlantSample.foundation`` (y, z per bearing)."""
        return tuple(2 * b for b in self.actuator_bearings)

    def measured(self, foundation: np.ndarray) -> tuple[float, float]:
        """The two slots' u_yf (m): each actuator's foundation, 0.0 for a slot without an actuator."""
        a, b = self._slot_index
        return (float(foundation[a]) if a >= 0 else 0.0, float(foundation[b]) if b >= 0 else 0.0)

    @classmethod
    def of_plant(cls, plant) -> SlotMap:
        """The plant's layout (a plant without one, e.g. a test double, is the paper's: 2 bearings, 2 actuators)."""
        return cls(getattr(plant, "n_bearings", 2), tuple(getattr(plant, "actuator_bearings", (0, 1))))










class _Interrupted(Exception):
    pass


class _StopOnSignals:
    """Ctrl-C and SIGTERM set a flag the loop checks between samples, so the log is finished cleanly."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.signum: int | None = None
        self._previous: dict = {}

    def __enter__(self) -> _StopOnSignals:
        if self.enabled:
            for s in (signal.SIGINT, signal.SIGTERM):
                with contextlib.suppress(ValueError):  # not the main thread: the caller handles signals
                    self._previous[s] = signal.signal(s, self._handler)
        return self

    def _handler(self, signum, _frame) -> None:
        self.signum = signum

    def check(self) -> None:
        if self.signum is not None:
            raise _Interrupted(signal.Signals(self.signum).name)

    def __exit__(self, *exc) -> None:
        for s, h in self._previous.items():
            signal.signal(s, h)


@dataclass
class _Actuation:
    """The command in force (zero-order hold between commands)."""

    force: tuple[float, float] = (0.0, 0.0)
    saturated: tuple[bool, bool] = (False, False)
    failsafe: bool = False

    def take(self, cmd: Command) -> None:
        self.force, self.saturated, self.failsafe = cmd.force, cmd.saturated, cmd.failsafe


class SampleLog:
    """One sample's rows: /plant filled by field name, /controller, /timing, and the in-memory record.

    A sample is held as pending and written during the next exchange (or at the end), off the
    critical path. ``log`` None keeps only the in-memory record (sweeps).
    """

    def __init__(self, log, frames, rec: RunRecord, speed_rad_s: float, t_start: float,
                 slots: SlotMap | None = None) -> None:
        self.log, self.frames, self.rec = log, frames, rec
        self.speed = speed_rad_s
        self.t_start = t_start
        self.slots = slots or SlotMap(2, (0, 1))
        self.fields = plant_type(self.slots.n_bearings, self.slots.n_actuators).float_slices()
        self.row = np.zeros(max(s.stop for s in self.fields.values()))
        self._na = self.slots.n_actuators
        # the sample's own layout sits in /plant in the same order (fmu_export.sample_layout): one copy per row
        first, last = self.fields["journal_displacement"], self.fields["fmu_control_force"]
        self._sample_block = slice(first.start, last.stop if self._na else last.start)
        self.pending: tuple | None = None
        self.newest_event = 0.0
        self.newest_t = 0.0

    def hold(self, t1: float, sample: PlantSample, u_yf: tuple[float, float], act: _Actuation, status,
             clocks: tuple, late: float, misses: int) -> None:
        """Keep sample ``t1`` (and the slots' ``u_yf`` it gives, computed once by the loop) until :meth:`flush`."""
        self.pending = (t1, sample, u_yf, act.force, act.saturated, act.failsafe, status, clocks, late, misses)
        self.newest_t = t1

    def flush(self) -> None:
        l0 = time.perf_counter()
        if self.frames is not None:
            self.frames.flush()
        if self.pending is None:
            return
        t1, sample, u_yf, f, sat, fs, st, (c0, b0, f0, f1), late, misses = self.pending
        self.pending = None
        log = self.log
        if log is not None:
            row, S = self.row, self.fields
            row[S["t"]] = t1
            row[S["speed_rad_s"]] = self.speed
            row[self._sample_block] = sample.raw
            if self._na:  # without actuators both force fields keep one entry, 0
                row[S["command_force"]] = f[: self._na]
            log.write_raw("/plant", t1, encode_f64_block(row))
            rejected = 0 if st is None else (st.rejected_dlc + st.rejected_id + st.rejected_crc
                                             + st.rejected_counter + st.rejected_format)
            log.write("/controller", t1, t1, f, bool(sat[0]), bool(sat[1]), bool(fs),
                      rejected % (1 << 32), 0 if st is None else st.lost_frames % (1 << 32))
        log_s = time.perf_counter() - l0  # not the /timing write itself
        self._record(t1, sample, u_yf, f, sat, fs, c0, b0, f0, f1, log_s)
        if log is not None:
            wall = f1 - self.t_start
            log.write("/timing", t1, t1, f1 - f0, f0 - b0, f1 - c0, t1 / wall if wall > 0 else 0.0, late, misses)

    def _record(self, t1, sample, u_yf, f, sat, fs, c0, b0, f0, f1, log_s) -> None:
        rec = self.rec
        relative = (sample.journal - sample.foundation).reshape(-1, 2)
        if self._na < BUS_SLOTS:  # a slot without an actuator: its command is ignored
            f = tuple(f[:self._na]) + (0.0,) * (BUS_SLOTS - self._na)
            sat = tuple(sat[:self._na]) + (False,) * (BUS_SLOTS - self._na)
        rec.digest.add(t1, relative, f, sat, fs, f1 - c0, f1 - f0, f0 - b0, log_s)
        s = rec.samples
        if s is not None:
            i = rec.n
            s.t[i] = t1
            s.relative[:, :, i] = relative
            s.u_yf[:, i] = u_yf
            s.force[:, i] = f
            s.saturated[:, i] = sat
            s.failsafe[i] = fs
            s.eccentricity[:, i] = sample.eccentricity
        rec.n += 1

    def event(self, t: float, kind: str, detail: str) -> None:
        """An /events message at ``t``, after everything queued before it (log_time never decreases)."""
        if self.frames is not None:
            self.frames.flush()
        if self.log is not None:
            self.log.write("/events", t, t, kind, detail)
        self.newest_event = max(self.newest_event, t)

    def last_time(self) -> float:
        """The simulated time of the newest logged message (after flushing the pending sample)."""
        self.flush()
        return max(self.frames.t if self.frames is not None else 0.0, self.newest_t, self.newest_event)


class _Pacer:
    """Real time: wait for each sample's deadline t_start + k/f_s (sleep, then spin its last ``spin_s``), and
    count the master's own overruns: a cycle that starts more than half a sample late re-anchors the schedule
    at that moment (the wall clock slips; the samples keep their cadence rather than coming in a burst)."""

    def __init__(self, realtime: bool, dt: float, t_start: float, spin_s: float = 60e-6) -> None:
        self.realtime = realtime
        self.dt = dt
        self.t_start = t_start
        self.spin_s = min(spin_s, dt / 2)
        self.overruns = 0
        self.worst_lateness_s = 0.0

    def wait(self, k: int) -> tuple[float, float]:
        """(cycle start, its lateness [s]) for sample ``k``."""
        now = time.perf_counter()
        if not self.realtime:
            return now, 0.0
        deadline = self.t_start + k * self.dt
        if now < deadline - self.spin_s:
            time.sleep(deadline - self.spin_s - now)
        while (now := time.perf_counter()) < deadline:
            pass
        late = now - deadline
        if late > 0.5 * self.dt:
            self.overruns += 1
            self.t_start += late  # the following deadlines count from here
        if late > self.worst_lateness_s:
            self.worst_lateness_s = late
        return now, late


@contextlib.contextmanager
def _switch_interval(seconds: float | None):
    """Real time: the interpreter hands the GIL back to the loop after ``seconds`` rather than 5 ms when the log's
    writer thread holds it (the loop waits for it; a 5 ms wait is 25 samples at 5 kHz)."""
    if seconds is None:
        yield
        return
    old = sys.getswitchinterval()
    sys.setswitchinterval(seconds)
    try:
        yield
    finally:
        sys.setswitchinterval(old)


def run_lockstep(plant, exchange: Exchange, log, *, speed_rad_s: float, duration_s: float, opts: LoopOptions,
                 frames=None, progress=None, digest: RunDigest | None = None) -> RunRecord:
    """Step plant and controller for ``duration_s``; returns the in-memory record, writing the log as it goes.

    Lock-step (``opts.mode``): the command answering sample k is awaited and takes effect at once. Real time:
    each sample starts at its wall-clock deadline; the command answering k takes effect at sample
    k + ``opts.latency_budget_samples`` and a later one is a deadline miss (:mod:`cosim.run.latency`).
    ``log``: a RunLog (or None: record only); ``frames``: the FrameLog that stamps CAN frames with
    the simulated time; ``progress(k, n)``: called about twice a second of wall time; ``digest``: where the
    samples go (:class:`cosim.run.digest.RunDigest` with the run's equilibrium offsets and clearances).
    """
    from buscontract.codec import SignalRangeError

    dt = 1.0 / opts.sample_rate_hz
    n_steps = int(round(duration_s * opts.sample_rate_hz))
    realtime = opts.mode == "realtime"
    L = opts.latency_budget_samples
    latency = LatencyBudget(L if realtime else None)
    # consecutive samples without a command before the controller counts as dead or hung: in real time the
    # command timeout's worth of samples, so a scheduler hiccup of a few samples is a miss, not a failure
    max_missed = max(opts.max_missed, int(opts.command_timeout_s * opts.sample_rate_hz)) if realtime \
        else opts.max_missed
    slots = SlotMap.of_plant(plant)
    if digest is None:  # no summary wanted (replay's re-drive): equilibrium 0, clearance 1
        digest = RunDigest(slots.n_bearings, np.zeros((slots.n_bearings, 2)), np.ones(slots.n_bearings))
    rec = RunRecord(digest, Samples.allocate(n_steps, slots.n_bearings) if opts.keep_samples else None,
                    latency=latency)
    sample = plant.read()
    u_yf = slots.measured(sample.foundation)  # measured once per sample: sent at k, recorded with sample k
    na = slots.n_actuators
    act = _Actuation()
    consecutive_missed = 0
    open_loop = False
    monitor = None if opts.law is None or not na else LawMonitor(
        opts.law, slots=min(na, BUS_SLOTS), empties_on_failsafe=realtime, quantize=True)
    gc_guard = gc_paused() if opts.pause_gc else contextlib.nullcontext()
    with _StopOnSignals(opts.handle_signals) as stop, gc_guard, _switch_interval(1e-4 if realtime else None):
        # the clock starts once the collector is out of the way (its last collection takes milliseconds)
        t_start = time.perf_counter() + (2 * dt if realtime else 0.0)
        pacer = _Pacer(realtime, dt, t_start)
        slog = SampleLog(log, frames, rec, speed_rad_s, t_start, slots)
        next_progress = t_start + 0.5
        try:
            for k in range(n_steps):
                stop.check()
                t = k * dt
                if frames is not None:
                    frames.t = t
                c0, late = pacer.wait(k)
                if late > 0.5 * dt:
                    slog.event(t, "master_overrun", f"sample {k} started {late * 1e6:.0f} us after its deadline; "
                               "the schedule restarts from here")
                b0 = time.perf_counter()
                if not open_loop:
                    meas = Measurement(k % (1 << 32), u_yf, speed_rad_s)
                    try:
                        exchange.send(meas, t)
                        slog.flush()  # log the previous sample while the controller computes this one
                        if monitor is not None:
                            monitor.measured(k, u_yf[0], u_yf[1])
                        if realtime:
                            for answer in exchange.poll():
                                if monitor is not None:
                                    monitor.commanded(answer)
                                if answer.failsafe:  # the controller's watchdog: not a sample's answer
                                    continue
                                if latency.arrive(answer, k) > L:
                                    slog.event(t, "late_command", f"the command answering sample "
                                               f"{answer.sample_index} arrived at sample {k}, "
                                               f"{k - answer.sample_index - L} sample(s) after its deadline; "
                                               "not applied")
                            cmd = latency.due(k)
                            if cmd is None and k >= L:
                                rec.missed_commands += 1
                                consecutive_missed += 1
                                slog.event(t, "deadline_miss", f"sample {k}: no command answering sample {k - L} "
                                           f"(latency budget {L}); holding the last force")
                        else:
                            cmd = exchange.receive(meas)
                            latency.arrive(cmd, k)
                            if monitor is not None:
                                monitor.commanded(cmd)
                        if cmd is not None:
                            act.take(cmd)
                            consecutive_missed = 0
                    except SignalRangeError as exc:
                        slog.event(t, "sensor_out_of_range", str(exc))
                        rec.end_reason, rec.end_detail = "sensor_out_of_range", str(exc)
                        break
                    except TimeoutError:
                        rec.missed_commands += 1
                        consecutive_missed += 1
                        slog.event(t, "missed_command", f"sample {k}: no command within {opts.command_timeout_s} s; "
                                   "holding the last force")
                    dead = not exchange.alive()
                    if consecutive_missed >= max_missed or dead:
                        why = ("controller process exited" if dead
                               else f"controller silent for {consecutive_missed} samples")
                        slog.event(t, "controller_failure", why)
                        if opts.on_controller_failure == "open-loop":
                            open_loop = True
                            act = _Actuation(failsafe=True)
                            slog.event(t, "open_loop", "continuing with zero actuator force")
                        else:
                            rec.end_reason, rec.end_detail = "controller_failure", why
                            break
                else:
                    slog.flush()
                f0 = time.perf_counter()
                try:
                    sample = plant.step(t, dt, act.force[:na])
                except PlantError as exc:
                    kind = "contact" if plant.contact() or "wall" in str(exc) or "contact" in str(exc) \
                        else "plant_error"
                    slog.event(t + dt, kind, str(exc))
                    rec.end_reason, rec.end_detail = kind, str(exc)
                    break
                f1 = time.perf_counter()
                u_yf = slots.measured(sample.foundation)
                slog.hold(t + dt, sample, u_yf, act, exchange.last_status, (c0, b0, f0, f1), late, latency.misses)
                if progress is not None and (k & 255) == 0 and f1 > next_progress:
                    progress(k, n_steps)
                    next_progress = f1 + 0.5
        except _Interrupted as exc:
            rec.end_reason, rec.end_detail = "interrupted", str(exc)
            slog.event(slog.last_time(), "interrupted", str(exc))
        except LogWriteError as exc:  # raised once; later log writes do nothing, the file stays readable
            rec.end_reason, rec.end_detail = "log_write_failed", str(exc)
        finally:
            slog.flush()
    rec.wall_s = time.perf_counter() - t_start
    rec.digest.finish()
    rec.deadline_misses = latency.misses
    rec.master_overruns = pacer.overruns
    rec.law_check = None if monitor is None else monitor.report()
    rec.worst_lateness_s = pacer.worst_lateness_s
    if not realtime:
        rec.deadline_misses = rec.digest.slower_than(dt)  # cycles slower than real time (no deadline in lock-step)
    end = slog.last_time()
    if frames is not None:
        frames.t = end  # frames drained after the loop carry the time of the last sample
    slog.event(end, "run_finished", f"{rec.end_reason}: {rec.end_detail}")
    return rec
