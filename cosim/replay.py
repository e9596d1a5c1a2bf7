"""Replay of MCAP run logs: info, plots, controller regression, frames back onto a bus, compare, export.

Everything streams: messages are read in file order (log_time never decreases in write order) and
only the columns a mode needs are kept. Logs cut short (no footer) are read up to their last chunk.
"""

from __future__ import annotations

import csv
import struct
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mcap.reader import NonSeekingReader, make_reader

from cosim.messages import PLANT_BLOCK
from cosim.runlog import is_complete, read_messages, read_metadata

MEASUREMENT_ID, COMMAND_ID = 0x100, 0x110


class ReplayError(RuntimeError):
    """The log cannot serve this replay mode (missing channel, unreadable file)."""


def _raw_messages(path: Path, topics: set[str] | None = None):
    """(topic, log_time_ns, payload) in file order, without decoding; salvages truncated files."""
    with open(path, "rb") as fh:
        complete = is_complete(fh)
        if complete:
            yield from _chunk_messages(fh, topics)
            return
    with open(path, "rb") as fh:
        try:
            for _s, ch, m in NonSeekingReader(fh).iter_messages(log_time_order=False):
                if topics is None or ch.topic in topics:
                    yield ch.topic, m.log_time, m.data
        except Exception:  # noqa: BLE001 - a truncated tail ends the log
            return


_MSG = struct.Struct("<HIQQ")  # Message record: channel_id, sequence, log_time, publish_time


def _chunk_messages(fh, topics: set[str] | None):
    """Messages of a complete file, chunk by chunk through its index: zstd + struct, no per-message objects.

    Chunks whose index shows none of the wanted channels are skipped without decompressing them.
    """
    import zstandard

    summary = make_reader(fh).get_summary()
    if summary is None or not summary.chunk_indexes:
        fh.seek(0)
        for _s, ch, m in make_reader(fh).iter_messages(topics=sorted(topics) if topics else None,
                                                       log_time_order=False):
            yield ch.topic, m.log_time, m.data
        return
    names = {cid: ch.topic for cid, ch in summary.channels.items()}
    wanted = {cid for cid, t in names.items() if topics is None or t in topics}
    dctx = zstandard.ZstdDecompressor()
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        if ci.message_index_offsets and not (set(ci.message_index_offsets) & wanted):
            continue
        fh.seek(ci.chunk_start_offset)
        rec = fh.read(ci.chunk_length)
        body = memoryview(rec)[9:]  # opcode (1) + record length (8)
        uncompressed_size = struct.unpack_from("<Q", body, 16)[0]
        (clen,) = struct.unpack_from("<I", body, 28)
        compression = bytes(body[32 : 32 + clen]).decode()
        pos = 32 + clen
        (rlen,) = struct.unpack_from("<Q", body, pos)
        data = bytes(body[pos + 8 : pos + 8 + rlen])
        if compression == "zstd":
            data = dctx.decompress(data, max_output_size=uncompressed_size)
        elif compression == "lz4":
            import lz4.frame

            data = lz4.frame.decompress(data)
        elif compression:
            raise ReplayError(f"chunk compression {compression!r} is not supported")
        mv = memoryview(data)
        i, end = 0, len(data)
        unpack_len = struct.Struct("<Q").unpack_from
        while i < end:
            op = data[i]
            (length,) = unpack_len(data, i + 1)
            if op == 0x05:
                cid, _seq, log_time, _pub = _MSG.unpack_from(data, i + 9)
                if cid in wanted:
                    yield names[cid], log_time, mv[i + 9 + 22 : i + 9 + length]
            i += 9 + length


def log_info(path: str | Path) -> dict:
    """Channels, message counts, simulated duration, run parameters and the stored summary."""
    path = Path(path)
    if not path.exists():
        raise ReplayError(f"log {str(path)!r} does not exist")
    with open(path, "rb") as fh:
        complete = is_complete(fh)
        counts: dict[str, int] = {}
        t0 = t1 = None
        if complete:
            summary = make_reader(fh).get_summary()
            if summary is not None and summary.statistics is not None:
                st = summary.statistics
                for cid, n in st.channel_message_counts.items():
                    counts[summary.channels[cid].topic] = n
                t0, t1 = st.message_start_time, st.message_end_time
    if not counts:  # truncated: count by streaming
        for topic, t, _ in _raw_messages(path):
            counts[topic] = counts.get(topic, 0) + 1
            t0 = t if t0 is None else min(t0, t)
            t1 = t if t1 is None else max(t1, t)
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
        "versions": meta.get("versions", {}),
        "scenario": meta.get("scenario", {}),
        "reference": meta.get("reference", {}),
        "summary": stored,
    }


@dataclass
class PlantColumns:
    t: np.ndarray
    relative1: np.ndarray  # (2, n) bearing 1 journal-minus-foundation, m
    eps1: np.ndarray
    force: np.ndarray  # (2, n) commanded actuator force, N
    speed_rad_s: float


def plant_columns(path: str | Path) -> PlantColumns:
    """The /plant columns needed for summaries and plots, decoded straight from the float64 block."""
    return plant_and_timing(path)[0]


def plant_and_timing(path: str | Path) -> tuple[PlantColumns, np.ndarray]:
    """One pass over the file: the /plant columns and the /timing cycle wall times."""
    blocks: list[np.ndarray] = []
    buf: list[bytes] = []
    cycle: list[bytes] = []
    for topic, _t, data in _raw_messages(Path(path), {"/plant", "/timing"}):
        if topic == "/plant":
            buf.append(data[4:])
            if len(buf) == 8192:
                blocks.append(_columns(buf))
                buf = []
        else:
            cycle.append(data[28:36])  # Timing.cycle_wall_s: the fourth float64 after the 4-byte header
    if buf:
        blocks.append(_columns(buf))
    if not blocks:
        raise ReplayError(f"{path}: no /plant messages")
    a = np.concatenate(blocks, axis=0)
    cols = PlantColumns(a[:, 0], (a[:, 1:3] - a[:, 3:5]).T, a[:, 5], a[:, 6:8].T, float(a[0, 8]))
    return cols, np.frombuffer(b"".join(cycle), dtype="<f8")


def _columns(buf: list[bytes]) -> np.ndarray:
    """Keep t, journal1 y/z, foundation1 y/z, eps1, command forces, speed (a few of the 28 floats)."""
    arr = np.frombuffer(b"".join(buf), dtype="<f8").reshape(len(buf), PLANT_BLOCK)
    return np.column_stack([arr[:, 0], arr[:, 2], arr[:, 3], arr[:, 6], arr[:, 7], arr[:, 18], arr[:, 26],
                            arr[:, 27], arr[:, 1]])


def timing_column(path: str | Path) -> np.ndarray:
    """Cycle wall times (s) from /timing."""
    return plant_and_timing(path)[1]


def reference_orbit(path: str | Path) -> dict | None:
    for m in read_messages(path, ["/reference"]):
        return m.data
    return None


def measured_summary(path: str | Path) -> dict:
    """Steady amplitude, frequency and force statistics recomputed from the log itself."""
    from plant.transient import measure_cycle

    cols, cyc = plant_and_timing(path)
    meta = read_metadata(path)
    c = float(meta.get("scenario", {}).get("bearing.radial_clearance", "9e-05"))
    ref = reference_orbit(path)
    # equilibrium offset: the mean of the last periods is a good estimate on a cycle; use the reference if any
    if ref is not None and len(ref["orbit_y"]):
        r_e = np.array([np.mean(ref["orbit_y"]), np.mean(ref["orbit_z"])])
    else:
        r_e = cols.relative1[:, -len(cols.t) // 5 :].mean(axis=1)
    out = {"samples": int(len(cols.t)), "simulated_s": float(cols.t[-1] - cols.t[0] + (cols.t[1] - cols.t[0]))}
    try:
        m = measure_cycle(cols.t, cols.relative1, r_e, c)
        out.update(amplitude_rms_bearing1=m.amplitude_rms_bearing1, frequency_hz=m.frequency_hz,
                   growth_rate_per_s=m.growth_rate_per_s)
    except ValueError:
        out.update(amplitude_rms_bearing1=None, frequency_hz=None, growth_rate_per_s=None)
    f = cols.force
    out["control_force_peak_n"] = float(np.max(np.abs(f)))
    out["control_force_rms_n"] = float(np.sqrt(np.mean(f * f)))
    if len(cyc):
        out["cycle_median_us"] = float(np.median(cyc) * 1e6)
        out["cycle_p99_us"] = float(np.percentile(cyc, 99) * 1e6)
    return out


def compare_logs(a: str | Path, b: str | Path) -> dict:
    """Differences between two runs: amplitude, frequency, force and timing (b minus a)."""
    sa, sb = measured_summary(a), measured_summary(b)
    diff = {}
    for k in ("amplitude_rms_bearing1", "frequency_hz", "growth_rate_per_s", "control_force_peak_n",
              "control_force_rms_n", "cycle_median_us", "cycle_p99_us"):
        va, vb = sa.get(k), sb.get(k)
        diff[k] = None if va is None or vb is None else vb - va
    return {"a": {"log_path": str(a), **sa}, "b": {"log_path": str(b), **sb}, "difference_b_minus_a": diff}


def replay_controller(path: str | Path) -> dict:
    """Re-drive today's controller code with the recorded measurements; compare its commands bit for bit.

    The law parameters come from the log's metadata. Each replayed command is encoded with the E2E
    counter of the recorded frame it answers, so the comparison covers the law, the delay line, the
    saturation flags and the encoding. Reports the first divergence.
    """
    from buscontract.codec import Codec
    from controller.core import ControllerCore, CoreConfig, Mode
    from controller.law import LawParams

    meta = read_metadata(path).get("run", {})
    try:
        law = LawParams(float(meta["gamma"]), float(meta["force_limit_n"]), int(meta["delay_samples"]))
        rate = float(meta["sample_rate_hz"])
    except KeyError as exc:
        raise ReplayError(f"{path}: metadata lacks {exc} (not a rotor-cosim run log?)") from None
    if meta.get("mode", "lockstep") != "lockstep":
        raise ReplayError(f"{path}: only lock-step runs replay deterministically (this one is {meta.get('mode')})")
    codec = Codec()
    core = ControllerCore(CoreConfig(law, Mode.LOCKSTEP, rate))
    meas_spec, cmd_spec = codec.spec_for_id(MEASUREMENT_ID), codec.spec_for_id(COMMAND_ID)
    pending: list[tuple[int, object]] = []  # (session, replayed command) awaiting its recorded twin
    compared = matched = 0
    first = None
    for m in read_messages(path, ["/can"]):
        d = m.data
        if not d["is_rx"] and d["id"] == MEASUREMENT_ID:
            meas = codec.decode(meas_spec, d["data"])
            cmd = core.on_measurement(meas, m.log_time_s)
            if cmd is not None:
                pending.append((meas.session, cmd))  # the controller answers in its master's session
        elif d["is_rx"] and d["id"] == COMMAND_ID and pending:
            recorded = bytes(d["data"])
            session, cmd = pending.pop(0)
            counter = recorded[2]
            replayed = bytes(codec.encode_command(cmd, counter, session))
            compared += 1
            if replayed == recorded:
                matched += 1
            elif first is None:
                rec_cmd = codec.decode(cmd_spec, recorded)
                first = {"index": compared - 1, "time_s": m.log_time_s, "recorded": _cmd_dict(rec_cmd),
                         "replayed": _cmd_dict(cmd)}
    if compared == 0:
        raise ReplayError(f"{path}: no measurement/command frames to replay")
    return {"log_path": str(path), "commands_compared": compared, "commands_matched": matched,
            "identical": matched == compared, "first_divergence": first,
            "law": {"gamma": law.gamma, "force_limit_n": law.force_limit, "delay_samples": law.delay_samples}}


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
    plant_names = ["t", "speed_rad_s"] + [f"{g}{i}" for g, n in (
        ("journal_displacement_", 4), ("foundation_displacement_", 4), ("journal_velocity_", 4),
        ("foundation_velocity_", 4), ("eccentricity_ratio_", 2), ("bearing_force_", 4), ("fmu_control_force_", 2),
        ("command_force_", 2)) for i in range(n)]
    rows = (np.frombuffer(d[4:], "<f8") for _tp, _t, d in _raw_messages(Path(path), {"/plant"}))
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

        arr = np.array(list(rows))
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
