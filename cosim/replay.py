"""Replay of MCAP run logs: info, plots, controller regression, frames back onto a bus, compare, export.

Everything streams through :mod:`cosim.log.reader` (the one MCAP reader): messages in file order,
fields by name through each channel's schema. Logs cut short (no footer) are read up to their
last chunk. The summary figures are :func:`cosim.run.summary.motion_summary`'s, as in the run itself.
"""

from __future__ import annotations

import csv
import time
from dataclasses import dataclass
from dataclasses import replace as dc_replace
from pathlib import Path

import numpy as np

from cosim.errors import UserError
from cosim.log.reader import (
    LogFormatError,
    check_log,
    iter_table_batches,
    log_statistics,
    read_messages,
    read_metadata,
    read_tables,
)
from cosim.log.schemas import TIMING


class ReplayError(UserError, RuntimeError):
    """The log cannot serve this replay mode (missing channel, unreadable file)."""


def open_log_checked(path: str | Path) -> Path:
    """The path, once it is known to be a non-empty MCAP file (ReplayError otherwise)."""
    try:
        check_log(path)
    except LogFormatError as exc:
        raise ReplayError(str(exc)) from None
    return Path(path)


def log_info(path: str | Path) -> dict:
    """Channels, message counts, simulated duration, run parameters and the stored summary."""
    path = open_log_checked(path)
    complete, counts, t0, t1 = log_statistics(path)
    meta = read_metadata(path)
    side = path.with_suffix(".json")
    import json

    stored = json.loads(side.read_text()) if side.exists() else None
    return {
        "log_path": str(path),
        "complete": complete,
        "channels": counts,
        "messages": sum(counts.values()),
        "simulated_s": 0.0 if t0 is None else (t1 - t0) / 1e9,
        "run": meta.get("run", {}),
        "law": None if (law := log_law(meta.get("run", {}))) is None else law.to_dict(),
        "versions": meta.get("versions", {}),
        "scenario": meta.get("scenario", {}),
        "reference": meta.get("reference", {}),
        "summary": stored,
    }


def recover_log(path: str | Path, out: str | Path) -> dict:
    """Every complete chunk of ``path`` into the complete file ``out`` (never the input itself): what was saved."""
    from cosim.errors import RunFailed
    from cosim.log.recover import recover_log as recover

    try:
        return recover(open_log_checked(path), out).as_dict()
    except LogFormatError as exc:
        raise ReplayError(str(exc)) from None
    except OSError as exc:
        raise RunFailed(f"--recover {str(out)!r}: cannot write it: {exc.strerror or exc}") from None


def require_channel(path: str | Path, topic: str) -> None:
    """ReplayError unless the log holds at least one ``topic`` message."""
    _complete, counts, _t0, _t1 = log_statistics(path)
    if not counts.get(topic):
        raise ReplayError(f"{path}: no {topic} messages")


@dataclass
class PlantColumns:
    t: np.ndarray
    relative: np.ndarray  # (n_bearings, 2, n) journal-minus-foundation of each bearing, m
    eps: np.ndarray  # (n_bearings, n)
    force: np.ndarray  # (n_actuators, n) commanded actuator force, N
    speed_rad_s: float

    @property
    def relative1(self) -> np.ndarray:
        """(2, n) bearing 1's journal-minus-foundation, m."""
        return self.relative[0]

    @property
    def eps1(self) -> np.ndarray:
        return self.eps[0]

    @property
    def n_bearings(self) -> int:
        return self.relative.shape[0]


def log_plant_type(path: str | Path):
    """The /plant message type of a log: its layout from the run metadata (logs without it: two bearings)."""
    from cosim.log.schemas import plant_type

    run = read_metadata(path).get("run", {})
    try:
        return plant_type(int(run.get("n_bearings", 2)), int(run.get("n_actuators", 2)))
    except ValueError:
        raise ReplayError(f"{path}: metadata n_bearings/n_actuators are not integers") from None


def clearances(meta: dict, n_bearings: int) -> np.ndarray:
    """Each bearing's radial clearance (m) as the run recorded it (older logs: the paper format's one)."""
    text = meta.get("run", {}).get("radial_clearance_m")
    if text:
        return np.array([float(v) for v in text.split()])
    return np.full(n_bearings, float(meta.get("scenario", {}).get("bearing.radial_clearance", "9e-05")))


def plant_columns(path: str | Path) -> PlantColumns:
    """The /plant columns needed for summaries and plots."""
    return plant_and_timing(path)[0]


def plant_and_timing(path: str | Path) -> tuple[PlantColumns, np.ndarray]:
    """One pass over the file: the /plant columns (by field name) and the /timing cycle wall times."""
    tables = read_tables(open_log_checked(path), {"/plant": log_plant_type(path), "/timing": TIMING})
    p = tables["/plant"]
    if not len(p):
        raise ReplayError(f"{path}: no /plant messages")
    rel = p["journal_displacement"] - p["foundation_displacement"]  # (n, 2 n_b)
    n = len(p)
    cols = PlantColumns(p["t"], np.ascontiguousarray(rel.reshape(n, -1, 2).transpose(1, 2, 0)),
                        np.ascontiguousarray(p["eccentricity_ratio"].reshape(n, -1).T),
                        np.ascontiguousarray(p["command_force"].reshape(n, -1).T), float(p["speed_rad_s"][0]))
    return cols, np.ascontiguousarray(tables["/timing"]["cycle_wall_s"])


def timing_column(path: str | Path) -> np.ndarray:
    """Cycle wall times (s) from /timing."""
    return plant_and_timing(path)[1]


def reference_orbit(path: str | Path) -> dict | None:
    for m in read_messages(path, ["/reference"]):
        return m.data
    return None


def equilibrium_offset(path: str | Path, meta: dict, cols: PlantColumns, ref: dict | None) -> tuple[np.ndarray, str]:
    """Bearing 1's equilibrium relative displacement as the run recorded it (older logs: an estimate)."""
    run = meta.get("run", {})
    if "equilibrium_relative_y_m" in run:
        return np.array([float(run["equilibrium_relative_y_m"]), float(run["equilibrium_relative_z_m"])]), "recorded"
    if ref is not None and len(ref["orbit_y"]):
        return np.array([np.mean(ref["orbit_y"]), np.mean(ref["orbit_z"])]), "reference orbit mean (older log)"
    return cols.relative1[:, -len(cols.t) // 5 :].mean(axis=1), "mean of the last fifth (older log)"


def _ended_in_contact(path: str | Path) -> bool:
    return any(m.data["kind"] == "contact" for m in read_messages(path, ["/events"]))


def log_digest(path: str | Path, r_e: np.ndarray, clearances_m: np.ndarray, *, window: int | None = None):
    """The run's digest (cosim.run.digest.RunDigest) rebuilt from its log in one streamed pass, a chunk at a time
    (:func:`cosim.log.reader.iter_table_batches`): a log of any length costs the memory of a short one.

    ``window``: the last samples kept at full resolution (default the run's own, 2^17)."""
    from cosim.run.digest import WINDOW_SAMPLES, RunDigest

    digest = None
    for batch in iter_table_batches(open_log_checked(path), {"/plant": log_plant_type(path), "/timing": TIMING}):
        p, tm = batch["/plant"], batch["/timing"]
        if len(p):
            rel = (p["journal_displacement"] - p["foundation_displacement"]).reshape(len(p), -1, 2).transpose(1, 2, 0)
            force = p["command_force"].reshape(len(p), -1).T
            if digest is None:
                digest = RunDigest(len(clearances_m), r_e, clearances_m, slots=force.shape[0],
                                   window=window or WINDOW_SAMPLES)
                digest.speed_rad_s = float(p["speed_rad_s"][0])
            digest.add_block(np.ascontiguousarray(p["t"]), np.ascontiguousarray(rel), np.ascontiguousarray(force))
        if len(tm) and digest is not None:
            digest.add_walls(tm["cycle_wall_s"], tm["fmu_step_wall_s"], tm["bus_wall_s"])
    if digest is None:
        raise ReplayError(f"{path}: no /plant messages")
    return digest.finish()


def _offsets(path: str | Path, meta: dict, ref: dict | None) -> tuple[np.ndarray, np.ndarray, str]:
    """Each bearing's equilibrium relative displacement (as the run recorded it), the clearances, the source."""
    run = meta.get("run", {})
    n_b = int(run.get("n_bearings", 2))
    cs = clearances(meta, n_b)
    r_e = np.zeros((n_b, 2))
    if run.get("equilibrium_relative_m"):
        r_e = np.array([float(v) for v in run["equilibrium_relative_m"].split()]).reshape(-1, 2)
    if "equilibrium_relative_y_m" in run:
        r_e[0] = [float(run["equilibrium_relative_y_m"]), float(run["equilibrium_relative_z_m"])]
        return r_e, cs, "recorded"
    r_e[0], source = equilibrium_offset(path, meta, plant_columns(path), ref)  # an older log: estimated
    return r_e, cs, source


def measured_summary(path: str | Path) -> dict:
    """Amplitude, frequency, growth, outcome and force recomputed from the log by the run's own definitions,
    from the run's digest rebuilt by streaming the log (bounded memory, whatever the log's length)."""
    return _summary_of(path, *_digest_of(path))


def _digest_of(path: str | Path, window: int | None = None):
    meta = read_metadata(path)
    ref = reference_orbit(path)
    r_e, _cs, source = _offsets(path, meta, ref)
    return log_digest(path, r_e, _cs, window=window), meta, ref, source


def _summary_of(path, digest, meta: dict, ref: dict | None, source: str) -> dict:
    from cosim.run.reference import evidence_from_metadata
    from cosim.run.summary import digest_bearings, digest_summary

    # the run's own evidence (its reference's cycles and whether they are all); an older log: its /reference
    reference = evidence_from_metadata(meta.get("reference", {}))
    if reference is None and ref is not None and ref["amplitude_rms_bearing1"] > 0:
        reference = {k: ref[k] for k in ("amplitude_rms_bearing1", "frequency_hz", "stable")}
    out = {"samples": digest.n, "simulated_s": digest.duration_s, "equilibrium_offset": source,
           # the run's own reference (its /reference message), and what it includes
           "reference_model": meta.get("reference", {}).get("reference_model", "continuous cubic force (older log)")}
    out.update(digest_summary(digest, contact=_ended_in_contact(path), reference=reference))
    if meta.get("run", {}).get("equilibrium_relative_m"):
        out["bearings"] = digest_bearings(digest)
    if digest.wall[0].n and digest.wall[0].max > 0:
        out["cycle_median_us"] = digest.wall_quantile_us(0, 0.5)
        out["cycle_p99_us"] = digest.wall_quantile_us(0, 0.99)
    return out


@dataclass(frozen=True)
class LogFigureData:
    """What replay's figures show of one log, read once in bounded memory (reports.replay_plots.plot_log draws it)."""

    name: str  # the log's file name (figure titles, output file stems)
    case: dict  # reports.case.case_label's arguments: bearing_length_m, speed_rad_s, omega_w_rad_s, gamma
    plant: object  # cosim.run.digest.FigureData: envelope bins, the last samples (orbits, spectrum)
    samples: int
    sample_rate_hz: float
    speed_rad_s: float
    cycle_counts: np.ndarray  # cycle wall times per bin of cycle_edges (s)
    cycle_edges: np.ndarray
    cycle_max_s: float
    cycle_median_s: float | None
    metadata: dict
    clearances: np.ndarray
    reference: dict | None
    whirl_frequency_hz: float | None
    whirl_frequency_source: str


def stored_whirl_frequency(path: str | Path) -> float | None:
    """The whirl frequency of the run summary beside the log (the .json), if any."""
    import json

    side = Path(path).with_suffix(".json")
    if side.exists():
        try:
            f = json.loads(side.read_text()).get("frequency_hz")
        except (OSError, ValueError):
            f = None
        if f is not None:
            return float(f)
    return None


def whirl_frequency(path: str | Path) -> tuple[float | None, str]:
    """The run summary's whirl frequency (the .json beside the log), else the one measured from the log itself."""
    f = stored_whirl_frequency(path)
    if f is not None:
        return f, "run summary"
    return measured_summary(path).get("frequency_hz"), "measured from the log"


def figure_data(path: str | Path, *, window: int | None = None) -> LogFigureData:
    """Everything replay's figures need from the log at ``path`` (and its summary beside it), in one streamed
    pass of bounded memory whatever the log's length (the run's digest, rebuilt: cosim.run.digest)."""
    path = open_log_checked(path)
    digest, meta, ref, _source = _digest_of(path, window)
    f = stored_whirl_frequency(path)
    source = "run summary"
    if f is None:
        m = digest.cycle(0)
        f, source = (m.frequency_hz if m else None), "measured from the log"
    run, sc = meta.get("run", {}), meta.get("scenario", {})
    law = log_law(run)

    def num(d: dict, key: str) -> float | None:
        try:
            return float(d[key])
        except (KeyError, TypeError, ValueError):
            return None

    case = {"bearing_length_m": num(sc, "bearing.length"), "speed_rad_s": num(run, "speed_rad_s"),
            "omega_w_rad_s": num(run, "instability_speed_rad_s"), "gamma": None if law is None else law.gammas[0]}
    counts, edges, cmax = digest.wall_histogram(0)
    median = digest.wall_quantile_us(0, 0.5) * 1e-6 if counts.sum() else None
    rate = 1.0 / digest.dt if digest.dt else 0.0
    return LogFigureData(path.name, case, digest.figure_data(), digest.n, rate, digest.speed_rad_s or 0.0,
                         counts, edges, cmax, median, meta, digest.c.copy(), ref, f, source)


def compare_logs(a: str | Path, b: str | Path) -> dict:
    """Differences between two runs: amplitude, frequency, force and timing (b minus a)."""
    sa, sb = measured_summary(a), measured_summary(open_log_checked(b))
    diff = {}
    for k in ("amplitude_rms_bearing1", "frequency_hz", "growth_rate_per_s", "control_force_peak_n",
              "control_force_rms_n", "cycle_median_us", "cycle_p99_us"):
        va, vb = sa.get(k), sb.get(k)
        diff[k] = None if va is None or vb is None else vb - va
    return {"a": {"log_path": str(a), **sa}, "b": {"log_path": str(b), **sb}, "difference_b_minus_a": diff}


class LogPlant:
    """The recorded run as the loop's plant: sample k holds the foundation displacements that measurement k
    carried on the wire (decoded from the log's /can frames), so the re-driven controller sees exactly the
    measurements of the original run. The commanded force does not move it: the record is the plant."""

    def __init__(self, measured: list[tuple[float, float]], n_bearings: int, actuator_bearings: tuple[int, ...]):
        from cosim.run.loop import SlotMap
        from cosim.run.plant_fmu import PlantSample
        from fmu_export.variables import ValueReferences

        self.n_bearings, self.actuator_bearings = n_bearings, actuator_bearings
        layout = ValueReferences(n_bearings, len(actuator_bearings))
        self._slices = layout.sample_slices()
        self._width = len(layout.sample_outputs)
        self._foundation_y = SlotMap(n_bearings, actuator_bearings).foundation_y
        self._sample = PlantSample
        self.measured = measured
        self._k = 0

    def _at(self, k: int):
        raw = np.zeros(self._width)
        u = self.measured[min(k, len(self.measured) - 1)]
        f0 = self._slices["foundation"].start
        for slot, i in enumerate(self._foundation_y):
            raw[f0 + i] = u[slot]
        return self._sample(raw, self._slices)

    def read(self):
        return self._at(self._k)

    def step(self, t: float, dt: float, force):
        self._k += 1
        return self._at(self._k)

    def contact(self) -> bool:
        return False


def replay_controller(path: str | Path) -> dict:
    """Re-drive today's controller code with the recorded measurements; compare its commands bit for bit.

    The one loop (:func:`cosim.run.loop.run_lockstep`) drives the in-process exchange (codec + controller
    core, as a sweep's) with the log as the plant (:class:`LogPlant`) and the law of the log's metadata.
    Each replayed command is encoded with the E2E counter of the recorded frame it answers, so the
    comparison covers the law, the delay line, the saturation flags and the encoding. Reports the first
    divergence.
    """
    from cosim.run.exchange import InProcessExchange
    from cosim.run.loop import LoopOptions, run_lockstep

    path = open_log_checked(path)
    meta = read_metadata(path).get("run", {})
    law = log_law(meta)
    if law is None:
        raise ReplayError(f"{path}: its metadata has no control law (not a rotor-cosim run log?)")
    if meta.get("mode", "lockstep") != "lockstep":
        raise ReplayError(f"{path}: only lock-step runs replay deterministically (this one is {meta.get('mode')})")
    codec = InProcessExchange(law).codec
    meas_spec, cmd_spec = codec.measurement, codec.command
    measured: list[tuple[float, float]] = []
    sessions: list[int] = []
    recorded: dict[int, tuple[bytes, float]] = {}  # sample index -> (command frame, log time)
    for m in read_messages(path, ["/can"]):
        d = m.data
        if not d["is_rx"] and d["id"] == meas_spec.frame_id:
            meas = codec.decode(meas_spec, d["data"])
            if meas.sample_index == len(measured):
                measured.append(tuple(meas.u_yf))
                sessions.append(meas.session)
        elif d["is_rx"] and d["id"] == cmd_spec.frame_id:
            cmd = codec.decode(cmd_spec, d["data"])
            if not cmd.failsafe and cmd.sample_index not in recorded:
                recorded[cmd.sample_index] = (bytes(d["data"]), m.log_time_s)
    if not measured or not recorded:
        raise ReplayError(f"{path}: no measurement/command frames to replay")
    exchange = _ReplayExchange(law)
    bearings = tuple(int(b) - 1 for b in meta.get("actuator_bearings", "1 2").split())
    plant = LogPlant(measured, int(meta.get("n_bearings", 2)), bearings)
    opts = LoopOptions(sample_rate_hz=law.sample_rate_hz, handle_signals=False)
    run_lockstep(plant, exchange, None, speed_rad_s=float(meta.get("speed_rad_s", 0.0)),
                 duration_s=len(measured) / law.sample_rate_hz, opts=opts)
    compared = matched = 0
    first = None
    for k in sorted(recorded):
        cmd = exchange.commands.get(k)
        if cmd is None:
            continue
        frame, t = recorded[k]
        counter = cmd_spec.message.decode(frame, decode_choices=False)[cmd_spec.counter_signal]
        replayed = exchange.frame_of(dc_replace(cmd, session=sessions[k]), int(counter))
        compared += 1
        if replayed == frame:
            matched += 1
        elif first is None:
            first = {"index": compared - 1, "sample_index": k, "time_s": t,
                     "recorded": _cmd_dict(codec.decode(cmd_spec, frame)), "replayed": _cmd_dict(cmd)}
    return {"log_path": str(path), "commands_compared": compared, "commands_matched": matched,
            "identical": matched == compared, "first_divergence": first, "law": law.to_dict()}


class _ReplayExchange:
    """The in-process exchange, keeping each command it computed (by sample index) for the comparison."""

    def __init__(self, law) -> None:
        from cosim.run.exchange import InProcessExchange

        self._inner = InProcessExchange(law)
        self.commands: dict[int, object] = {}
        self.last_status = None
        self._answer = None

    def send(self, meas, t: float) -> None:
        cmd = self._inner.command_for(meas, t)
        if cmd is not None:
            self.commands[meas.sample_index] = cmd
        self._answer = cmd

    def receive(self, meas):
        return self._answer

    def frame_of(self, cmd, counter: int) -> bytes:
        return self._inner.frame_of(cmd, counter)

    def alive(self) -> bool:
        return True


def log_law(run_meta: dict[str, str]):
    """The control law of a log's run (its "law" record; older logs: the separate gamma, force limit and delay
    fields), or None when the log has none."""
    import json

    from controller.law import ControlLaw, LawError, SlotLaw

    try:
        if "law" in run_meta:
            return ControlLaw.from_dict(json.loads(run_meta["law"]))
        s1 = SlotLaw(float(run_meta["gamma"]), float(run_meta["force_limit_n"]), int(run_meta["delay_samples"]))

        def slot2(key: str, field: str, kind):
            v = run_meta.get(key, "None")
            return {} if v == "None" else {field: kind(v)}

        s2 = dc_replace(s1, **slot2("gamma2", "gamma", float), **slot2("force_limit2_n", "force_limit_n", float),
                        **slot2("delay_samples2", "delay_samples", int))
        return ControlLaw((s1, s2), float(run_meta["sample_rate_hz"]))
    except (KeyError, ValueError, LawError):
        return None


def _cmd_dict(c) -> dict:
    return {"sample_index": c.sample_index, "force": list(c.force), "saturated": list(c.saturated),
            "failsafe": c.failsafe}


def frames_to_bus(path: str | Path, bus, *, rate: float = 1.0, sleep=time.sleep, clock=time.perf_counter) -> int:
    """Put the recorded frames back onto ``bus`` with their original (simulated-time) spacing / rate."""
    import can

    if not rate > 0:
        raise ReplayError(f"--rate {rate!r} must be positive")
    sent = 0
    start = None
    for m in read_messages(path, ["/can"]):
        d = m.data
        if start is None:
            start = (clock(), m.log_time_s)
        due = start[0] + (m.log_time_s - start[1]) / rate
        wait = due - clock()
        if wait > 0:
            sleep(wait)
        bus.send(can.Message(arbitration_id=d["id"], is_extended_id=d["is_extended_id"], is_fd=d["is_fd"],
                             bitrate_switch=d["is_fd"], data=d["data"], timestamp=m.log_time_s))
        sent += 1
    return sent


def export_log(path: str | Path, fmt: str, out_dir: str | Path) -> list[str]:
    """/plant (all fields) and /can as CSV, or Parquet when pyarrow is installed."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = Path(path).stem
    written = []
    if fmt not in ("csv", "parquet"):
        raise ReplayError(f"--export {fmt!r}: choose csv or parquet")
    if fmt == "parquet":
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise ReplayError("--export parquet needs pyarrow (pip install pyarrow); csv works without it") from None
    plant = log_plant_type(path)
    plant_names = []
    for typ, name in plant.fields:  # one column per scalar, arrays as name_0, name_1, ...
        n = int(typ.split("[")[1][:-1]) if "[" in typ else 0
        plant_names += [f"{name}_{i}" for i in range(n)] if n else [name]
    table = read_tables(open_log_checked(path), {"/plant": plant})["/plant"]
    from numpy.lib.recfunctions import structured_to_unstructured

    rows = structured_to_unstructured(table)  # the fields in schema order, arrays flattened
    target = out_dir / f"{stem}-plant.{fmt}"
    if fmt == "csv":
        with open(target, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(plant_names)
            for r in rows:
                w.writerow([repr(float(x)) for x in r])
    else:
        import pyarrow as pa
        import pyarrow.parquet as pq

        arr = rows
        pq.write_table(pa.table({n: arr[:, i] for i, n in enumerate(plant_names)}), target)
    written.append(str(target))
    target = out_dir / f"{stem}-can.csv"
    with open(target, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t", "id", "is_extended_id", "is_fd", "is_rx", "dlc", "data_hex"])
        for m in read_messages(path, ["/can"]):
            d = m.data
            w.writerow([repr(m.log_time_s), d["id"], int(d["is_extended_id"]), int(d["is_fd"]), int(d["is_rx"]),
                        d["dlc"], bytes(d["data"]).hex()])
    written.append(str(target))
    return written
