"""MCAP run logs, the reading side (and recovery of a cut log): fields by name through each channel's schema.

:func:`read_table` gives a structured array of a fixed-layout channel, :func:`read_messages` decoded
dicts; both salvage files cut short (no footer) up to their last chunk. The writing side is
:mod:`cosim.log.writer`.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mcap.reader import NonSeekingReader, make_reader

from cosim.log.cdr import MessageType, parse_schema
from cosim.log.checks import MAGIC, LogFormatError, check_log, is_complete

__all__ = ["MAGIC", "LogFormatError", "LogMessage", "check_log", "is_complete", "iter_raw", "iter_table_batches",
           "log_statistics", "read_messages", "read_metadata", "read_table", "read_tables", "recover"]

@dataclass(frozen=True)
class LogMessage:
    topic: str
    schema: str
    log_time_s: float
    data: dict


def read_messages(path: str | Path, topics: list[str] | None = None) -> Iterator[LogMessage]:
    """Decoded messages in file order. Salvages files without a footer (killed runs), up to the last chunk."""
    cache: dict[int, MessageType] = {}

    def decode(schema, channel, message) -> LogMessage | None:
        if topics is not None and channel.topic not in topics:
            return None
        mt = cache.get(schema.id)
        if mt is None:
            mt = cache[schema.id] = parse_schema(schema.name, schema.data.decode())
        return LogMessage(channel.topic, schema.name, message.log_time / 1e9, mt.decode(message.data))

    with open(path, "rb") as fh:
        if is_complete(fh):
            for schema, channel, message in make_reader(fh).iter_messages(topics=topics, log_time_order=False):
                m = decode(schema, channel, message)
                if m is not None:
                    yield m
            return
    yield from (m for m in _salvage(path, decode) if m is not None)


def _salvage(path, decode):
    with open(path, "rb") as fh:
        try:
            for schema, channel, message in NonSeekingReader(fh).iter_messages(log_time_order=False):
                yield decode(schema, channel, message)
        except Exception:  # noqa: BLE001 - a truncated tail ends the salvage, by design
            return


def iter_raw(path: str | Path, topics: set[str] | None = None) -> Iterator[tuple[str, int, memoryview | bytes]]:
    """(topic, log_time_ns, payload) in file order, undecoded; salvages files cut short."""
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
    The record layouts are the MCAP specification's (Chunk: start/end time, uncompressed size and
    CRC, compression string, records; Message: channel id, sequence, log and publish time, data).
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
    unpack_len = struct.Struct("<Q").unpack_from
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        if ci.message_index_offsets and not (set(ci.message_index_offsets) & wanted):
            continue
        fh.seek(ci.chunk_start_offset)
        data = _chunk_data(fh.read(ci.chunk_length), dctx)
        mv = memoryview(data)
        i, end = 0, len(data)
        while i < end:
            op = data[i]
            (length,) = unpack_len(data, i + 1)
            if op == 0x05:
                cid, _seq, log_time, _pub = _MSG.unpack_from(data, i + 9)
                if cid in wanted:
                    yield names[cid], log_time, mv[i + 9 + _MSG.size : i + 9 + length]
            i += 9 + length


def log_statistics(path: str | Path) -> tuple[bool, dict[str, int], int | None, int | None]:
    """(complete, message count per topic, first and last log_time in ns): from the summary, else from the
    chunks' message indexes (:func:`cosim.log.recover.salvage_statistics`): no message is decoded."""
    counts: dict[str, int] = {}
    t0 = t1 = None
    with open(path, "rb") as fh:
        complete = is_complete(fh)
        if complete:
            summary = make_reader(fh).get_summary()
            if summary is not None and summary.statistics is not None:
                st = summary.statistics
                for cid, n in st.channel_message_counts.items():
                    counts[summary.channels[cid].topic] = n
                t0, t1 = st.message_start_time, st.message_end_time
    if not counts:  # cut short: from the message indexes of its complete chunks
        from cosim.log.recover import salvage_statistics

        counts, t0, t1 = salvage_statistics(path)
    return complete, counts, t0, t1


def read_table(path: str | Path, topic: str, mtype: MessageType | None = None) -> np.ndarray:
    """Every message of a fixed-layout channel as one structured array, fields by name (schema offsets).

    ``mtype``: the channel's message type (default: the run log's, :data:`cosim.log.schemas.CHANNELS`).
    """
    if mtype is None:
        from cosim.log.schemas import CHANNELS

        mtype = CHANNELS[topic]
    return read_tables(path, {topic: mtype})[topic]


def read_tables(path: str | Path, types: dict[str, MessageType]) -> dict[str, np.ndarray]:
    """Several fixed-layout channels in one pass over the file (see :func:`read_table`)."""
    parts: dict[str, list[np.ndarray]] = {topic: [] for topic in types}
    for batch in iter_table_batches(path, types):
        for topic, arr in batch.items():
            parts[topic].append(arr)
    return {topic: np.concatenate(parts[topic]) if parts[topic] else np.zeros(0, types[topic].numpy_dtype())
            for topic in types}


_BATCH_MESSAGES = 50_000  # messages per batch when a file is read message by message (salvage)


def iter_table_batches(path: str | Path, types: dict[str, MessageType]) -> Iterator[dict[str, np.ndarray]]:
    """Fixed-layout channels as structured arrays, a batch at a time (one chunk, or 50,000 salvaged messages):
    bounded memory for any length of log. Every batch has every channel (maybe no rows); rows come in file order."""
    dtypes = {topic: mt.numpy_dtype() for topic, mt in types.items()}
    with open(path, "rb") as fh:
        if is_complete(fh):
            summary = make_reader(fh).get_summary()
            if summary is not None and summary.chunk_indexes:
                yield from _indexed_batches(fh, summary, dtypes)
                return
    parts: dict[str, list[bytes]] = {topic: [] for topic in types}
    n = 0
    for topic, _t, data in iter_raw(path, set(types)):
        parts[topic].append(bytes(data[4:]))  # after the CDR encapsulation header
        n += 1
        if n >= _BATCH_MESSAGES:
            yield {t: np.frombuffer(b"".join(parts[t]), dtype=dtypes[t]) for t in types}
            parts, n = {topic: [] for topic in types}, 0
    yield {t: np.frombuffer(b"".join(parts[t]), dtype=dtypes[t]) for t in types}


def _indexed_batches(fh, summary, dtypes: dict[str, np.dtype]) -> Iterator[dict[str, np.ndarray]]:
    """Per chunk: decompress once, find each wanted channel's messages through its MessageIndex record and
    gather their fixed-size payloads with one numpy indexing (no Python object per message)."""
    import zstandard

    by_id = {cid: ch.topic for cid, ch in summary.channels.items() if ch.topic in dtypes}
    dctx = zstandard.ZstdDecompressor()
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        wanted = [cid for cid in ci.message_index_offsets if cid in by_id]
        if not wanted:
            continue
        fh.seek(ci.chunk_start_offset)
        data = _chunk_data(fh.read(ci.chunk_length), dctx)
        raw = np.frombuffer(data, np.uint8)
        out: dict[str, list[np.ndarray]] = {}
        for cid in wanted:
            topic = by_id[cid]
            fh.seek(ci.message_index_offsets[cid])
            _op, _len, _cid, nbytes = struct.unpack("<BQHI", fh.read(15))
            offsets = np.frombuffer(fh.read(nbytes), "<u8").reshape(-1, 2)[:, 1].astype(np.int64)
            offsets.sort()  # file order
            dt = dtypes[topic]
            record_len = raw[offsets[:, None] + np.arange(1, 9)].copy().view("<u8").ravel()
            if np.any(record_len != 22 + 4 + dt.itemsize):
                raise LogFormatError(f"channel {topic}: a message is not of its schema's fixed size")
            rows = raw[offsets[:, None] + (9 + 22 + 4) + np.arange(dt.itemsize)]
            out.setdefault(topic, []).append(rows.view(dt).ravel())
        yield {t: np.concatenate(out[t]) if t in out else np.zeros(0, dt) for t, dt in dtypes.items()}


def _chunk_data(rec: bytes, dctx) -> bytes:
    """The records of a Chunk record (``rec`` from its opcode on), decompressed (MCAP spec layout)."""
    body = memoryview(rec)[9:]
    uncompressed_size = struct.unpack_from("<Q", body, 16)[0]
    (clen,) = struct.unpack_from("<I", body, 28)
    compression = bytes(body[32 : 32 + clen]).decode()
    pos = 32 + clen
    (rlen,) = struct.unpack_from("<Q", body, pos)
    data = bytes(body[pos + 8 : pos + 8 + rlen])
    if compression == "zstd":
        return dctx.decompress(data, max_output_size=uncompressed_size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    if compression:
        raise LogFormatError(f"chunk compression {compression!r} is not supported")
    return data


def read_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """Metadata records: from the summary index of a complete file, else from the top-level records of a cut
    one (:func:`cosim.log.recover.salvage_metadata`: no chunk is read)."""
    out: dict[str, dict[str, str]] = {}
    with open(path, "rb") as fh:
        if is_complete(fh):  # the summary indexes the metadata: no need to read the chunks
            for md in make_reader(fh).iter_metadata():
                out[md.name] = dict(md.metadata)
            return out
    from cosim.log.recover import salvage_metadata

    return salvage_metadata(path)


def recover(src: str | Path, dst: str | Path) -> int:
    """Rewrite the log ``src`` (cut short or not) as a complete file ``dst``; returns the messages kept.

    See :func:`cosim.log.recover.recover_log` (which also reports the simulated time saved).
    """
    from cosim.log.recover import recover_log

    return recover_log(src, dst).messages
