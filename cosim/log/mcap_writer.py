"""A chunked MCAP writer whose per-message cost is one ``struct.pack`` and two appends.

It writes the same records, in the same places, as ``mcap.writer.Writer`` (chunked, zstd, message
and chunk indexes, statistics, summary offsets, summary CRC), and uses that package's record
classes for every record except the hot one, the Message record, which it packs itself into the
open chunk. One difference in placement: a metadata record or attachment added after messages
closes the open chunk first (``mcap``'s Writer writes it ahead of the still-open chunk); both are
valid MCAP. Reading stays with the ``mcap`` package. Measured on the lock-step master: about 1 µs
per message against about 15 µs through ``Writer.add_message`` (benchmarks/RESULTS.md).
"""

from __future__ import annotations

import struct
import sys
import zlib
from array import array
from collections import OrderedDict
from typing import IO

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b"\x89MCAP0\r\n"
_MESSAGE_INDEX_HEAD = struct.Struct("<BQHI")  # opcode, record length, channel, byte length of the records
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log time, publish time
_MESSAGE_FIXED = 2 + 4 + 8 + 8


def _message_index(channel_id: int, flat: list[int]) -> bytes:
    """A MessageIndex record from [log_time, offset, log_time, offset, ...] (MCAP spec, opcode 0x07)."""
    body = array("Q", flat)
    if sys.byteorder != "little":
        body.byteswap()
    n = len(body) * 8
    return _MESSAGE_INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 2 + 4 + n, channel_id, n) + body.tobytes()


class ChunkedWriter:
    """MCAP writer (the ``mcap.writer.Writer`` calls a run log uses), zstd chunks of ``chunk_size`` bytes."""

    def __init__(self, stream: IO[bytes], chunk_size: int = 4 << 20, compression_level: int = 3) -> None:
        self._out = stream
        self._chunk_size = chunk_size
        self._zstd = zstandard.ZstdCompressor(level=compression_level)
        self._records = RecordBuilder()  # records outside chunks, written at once
        self._chunk = bytearray()
        self._index: dict[int, list[int]] = {}  # channel id -> [log_time, offset, log_time, offset, ...]
        self._chunk_start = self._chunk_end = 0
        self._chunk_messages = 0
        self._schemas: OrderedDict[int, Schema] = OrderedDict()
        self._channels: OrderedDict[int, Channel] = OrderedDict()
        self._counts: dict[int, int] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._message_count = 0
        self._start = self._end = 0
        self._chunk_count = 0

    # ------------------------------------------------------------------ records outside the chunks
    def start(self, profile: str = "", library: str = "rotor-cosim") -> None:
        self._out.write(MAGIC)
        Header(profile, library).write(self._records)
        self._write_records()

    def _write_records(self) -> None:
        self._out.write(self._records.end())

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self.flush_chunk()
        offset = self._out.tell()
        Metadata(name=name, metadata=data).write(self._records)
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=self._records.count, name=name))
        self._write_records()

    def add_attachment(self, create_time: int, log_time: int, name: str, media_type: str, data: bytes) -> None:
        self.flush_chunk()
        offset = self._out.tell()
        Attachment(create_time=create_time, log_time=log_time, name=name, media_type=media_type,
                   data=data).write(self._records)
        self._attachment_indexes.append(AttachmentIndex(
            offset=offset, length=self._records.count, create_time=create_time, log_time=log_time,
            data_size=len(data), name=name, media_type=media_type))
        self._write_records()

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = len(self._schemas) + 1
        self._schemas[sid] = schema = Schema(id=sid, data=data, encoding=encoding, name=name)
        self._in_chunk(schema)
        return sid

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        cid = len(self._channels) + 1
        self._channels[cid] = channel = Channel(id=cid, topic=topic, message_encoding=message_encoding,
                                                schema_id=schema_id, metadata=dict(metadata or {}))
        self._in_chunk(channel)
        return cid

    def _in_chunk(self, record) -> None:
        rb = RecordBuilder()
        record.write(rb)
        self._chunk += rb.end()

    # ------------------------------------------------------------------ the hot path
    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        """Append one Message record to the open chunk (closed once it exceeds ``chunk_size``)."""
        chunk = self._chunk
        if self._chunk_messages == 0:
            self._chunk_start = self._chunk_end = log_time
        elif log_time < self._chunk_start:
            self._chunk_start = log_time
        elif log_time > self._chunk_end:
            self._chunk_end = log_time
        index = self._index.get(channel_id)
        if index is None:
            index = self._index[channel_id] = []
        index.append(log_time)
        index.append(len(chunk))
        chunk += _MESSAGE_HEAD.pack(Opcode.MESSAGE, _MESSAGE_FIXED + len(data), channel_id, sequence, log_time,
                                    publish_time)
        chunk += data
        self._chunk_messages += 1
        counts = self._counts  # in the order of each channel's first message, as mcap's Writer
        counts[channel_id] = counts.get(channel_id, 0) + 1
        if len(chunk) > self._chunk_size:
            self.flush_chunk()

    # ------------------------------------------------------------------ chunks and the summary
    def flush_chunk(self) -> None:
        """Close the open chunk (if it holds a message): the chunk record, then its message indexes."""
        if self._chunk_messages == 0:
            return
        data = bytes(self._chunk)
        compressed = self._zstd.compress(data)
        start, end = self._chunk_start, self._chunk_end
        if self._message_count == 0:
            self._start, self._end = start, end
        else:
            self._start, self._end = min(self._start, start), max(self._end, end)
        self._message_count += self._chunk_messages
        self._chunk_count += 1
        chunk_offset = self._out.tell()
        Chunk(message_start_time=start, message_end_time=end, uncompressed_size=len(data),
              uncompressed_crc=zlib.crc32(data), compression="zstd", data=compressed).write(self._records)
        chunk_length = self._records.count
        self._write_records()
        index_start = self._out.tell()
        offsets, index_records = {}, []
        position = index_start
        for cid, flat in self._index.items():
            offsets[cid] = position
            index_records.append(_message_index(cid, flat))
            position += len(index_records[-1])
        self._out.write(b"".join(index_records))
        index_length = position - index_start
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=chunk_offset,
            chunk_length=chunk_length, message_index_offsets=offsets, message_index_length=index_length,
            compression="zstd", compressed_size=len(compressed), uncompressed_size=len(data)))
        self._chunk = bytearray()
        self._index = {}
        self._chunk_messages = 0

    def flush(self) -> None:
        """Close the open chunk and flush the stream: everything so far is readable after a crash."""
        self.flush_chunk()
        self._out.flush()

    def finish(self) -> None:
        """The last chunk, DataEnd, the summary (schemas, channels, statistics, indexes, offsets), the footer."""
        self.flush_chunk()
        DataEnd(0).write(self._records)
        self._write_records()
        summary_start = self._out.tell()
        sb = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode: Opcode, records) -> None:
            begin = sb.count
            for r in records:
                r.write(sb)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + begin,
                                         group_length=sb.count - begin))

        group(Opcode.SCHEMA, self._schemas.values())
        group(Opcode.CHANNEL, self._channels.values())
        group(Opcode.STATISTICS, [Statistics(
            message_count=self._message_count, schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=len(self._attachment_indexes),
            metadata_count=len(self._metadata_indexes), chunk_count=self._chunk_count,
            message_start_time=self._start, message_end_time=self._end,
            channel_message_counts=dict(self._counts))])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, self._attachment_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + sb.count
        for o in offsets:
            o.write(sb)
        summary = sb.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, summary_offset_start), crc)
        self._out.write(summary)
        Footer(summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=crc)\
            .write(self._records)
        self._write_records()
        self._out.write(MAGIC)
        self._out.flush()
