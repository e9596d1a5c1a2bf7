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
from cosim.log.mcap_writer import ChunkedWriter

MAGIC = b"\x89MCAP0\r\n"


class LogFormatError(ValueError):
    """The file is not an MCAP run log (empty, another format, or no channel of that name)."""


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


def is_complete(fh) -> bool:
    """True when the file ends with the MCAP magic (the writer finished)."""
    pos = fh.tell()
    try:
        fh.seek(0, 2)
        size = fh.tell()
        if size < 16:
            return False
        fh.seek(size - 8)
        return fh.read(8) == MAGIC
    finally:
        fh.seek(pos)


def check_log(path: str | Path) -> None:
    """Raise :class:`LogFormatError` unless ``path`` is a non-empty file starting with the MCAP magic."""
    path = Path(path)
    if not path.is_file():
        raise LogFormatError(f"log {str(path)!r} does not exist or is not a file")
    with open(path, "rb") as fh:
        head = fh.read(len(MAGIC))
    if not head:
        raise LogFormatError(f"log {str(path)!r} is empty")
    if head != MAGIC:
        raise LogFormatError(f"{str(path)!r} is not an MCAP file (it does not start with the MCAP magic)")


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
            raise LogFormatError(f"chunk compression {compression!r} is not supported")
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
    """(complete, message count per topic, first and last log_time in ns): from the summary, else by streaming."""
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
    if not counts:  # truncated: count by streaming
        for topic, t, _ in iter_raw(path):
            counts[topic] = counts.get(topic, 0) + 1
            t0 = t if t0 is None else min(t0, t)
            t1 = t if t1 is None else max(t1, t)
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
    dtypes = {topic: mt.numpy_dtype() for topic, mt in types.items()}
    parts: dict[str, list] = {topic: [] for topic in types}
    for topic, _t, data in iter_raw(path, set(types)):
        parts[topic].append(data[4:])  # after the CDR encapsulation header
    return {topic: np.frombuffer(b"".join(parts[topic]), dtype=dtypes[topic]) for topic in types}


def read_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """Metadata records: from the summary index of a complete file, else by streaming (salvaged files)."""
    from mcap.records import Metadata
    from mcap.stream_reader import StreamReader

    out: dict[str, dict[str, str]] = {}
    with open(path, "rb") as fh:
        if is_complete(fh):  # the summary indexes the metadata: no need to read the chunks
            for md in make_reader(fh).iter_metadata():
                out[md.name] = dict(md.metadata)
            return out
        try:
            for rec in StreamReader(fh, skip_magic=False).records:
                if isinstance(rec, Metadata):
                    out[rec.name] = dict(rec.metadata)
        except Exception:  # noqa: BLE001 - truncated tail
            pass
    return out


def recover(src: str | Path, dst: str | Path) -> int:
    """Rewrite a log cut short (no footer) into a complete MCAP file; returns the messages kept."""
    check_log(src)
    from mcap.records import Attachment, Channel, Metadata, Schema
    from mcap.stream_reader import StreamReader

    schemas, channels, metadata, attachments = {}, {}, {}, []
    count = 0
    with open(dst, "wb") as out_fh:
        w = ChunkedWriter(out_fh)
        w.start(profile="ros2", library="rotor-cosim log-recover")
        id_map: dict[int, int] = {}
        schema_map: dict[int, int] = {}
        with open(src, "rb") as fh:
            try:
                for rec in StreamReader(fh, skip_magic=False).records:
                    if isinstance(rec, Metadata):
                        metadata[rec.name] = dict(rec.metadata)
                        w.add_metadata(rec.name, dict(rec.metadata))
                    elif isinstance(rec, Attachment):
                        attachments.append(rec.name)
                        w.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)
                    elif isinstance(rec, Schema) and rec.id not in schema_map:
                        schemas[rec.id] = rec
                        schema_map[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
                    elif isinstance(rec, Channel) and rec.id not in id_map:
                        channels[rec.id] = rec
                        id_map[rec.id] = w.register_channel(rec.topic, rec.message_encoding,
                                                            schema_map.get(rec.schema_id, 0), dict(rec.metadata))
            except Exception:  # noqa: BLE001 - truncated tail
                pass
        with open(src, "rb") as fh:
            try:
                for _schema, channel, message in NonSeekingReader(fh).iter_messages(log_time_order=False):
                    w.add_message(id_map[channel.id], message.log_time, message.data, message.publish_time,
                                  message.sequence)
                    count += 1
            except Exception:  # noqa: BLE001 - truncated tail
                pass
        w.add_metadata("recovery", {"source": str(src), "messages": str(count)})
        w.finish()
    return count
