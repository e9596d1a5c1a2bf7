"""Where a chunked MCAP file's bytes go: compression, file writes, the summary, write failures.

:class:`ChunkSink` writes the records outside the chunks (header, metadata, attachments), each closed
chunk (compressed, then its message indexes) and at the end the summary and footer, keeping the
offsets, indexes and statistics of what it has written. :class:`ThreadedSink` does the same in a
background thread fed by a short queue (only closed chunks count against its depth), so the writer's
caller (the co-simulation loop) pays only the hand-over; zstandard, lz4, zlib.crc32 and file writes release the GIL.

A failed write (an ``OSError``: disk full, a file-size limit, a log file that vanished) is kept in
:attr:`ChunkSink.error`; every later job is dropped, and :meth:`ChunkSink.finish` then cuts the file
back to its last complete chunk and tries to write the summary there (if that fails too, the file
stays cut at that chunk, which readers salvage).
"""

from __future__ import annotations

import contextlib
import struct
import sys
import threading
import zlib
from collections import OrderedDict, deque
from collections.abc import Callable
from typing import IO

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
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

from cosim.log.checks import MAGIC

COMPRESSIONS = ("zstd", "lz4", "")  # "" writes chunks uncompressed
_MESSAGE_INDEX_HEAD = struct.Struct("<BQHI")  # opcode, record length, channel, byte length of the entries
_CHUNK_HEAD = struct.Struct("<BQQQQI")  # opcode, record length, start, end, uncompressed size, uncompressed CRC


def _compressor(compression: str, level: int) -> Callable[[bytes], bytes]:
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdCompressor(level=level).compress
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.compress
    if compression == "":
        return bytes
    raise ValueError(f"compression {compression!r}: choose one of zstd, lz4 or '' (none)")


def message_index(channel_id: int, flat) -> bytes:
    """A MessageIndex record from an ``array('Q')`` [log_time, offset, log_time, offset, ...] (opcode 0x07)."""
    if sys.byteorder != "little":
        flat = type(flat)(flat.typecode, flat)
        flat.byteswap()
    n = len(flat) * 8
    return _MESSAGE_INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 2 + 4 + n, channel_id, n) + flat.tobytes()


def chunk_head(start: int, end: int, uncompressed_size: int, crc: int, compression: str, data_size: int) -> bytes:
    """A Chunk record up to its compressed records (opcode 0x06): times, sizes, CRC, compression name."""
    name = compression.encode()
    return _CHUNK_HEAD.pack(Opcode.CHUNK, 8 + 8 + 8 + 4 + 4 + len(name) + 8 + data_size, start, end,
                            uncompressed_size, crc) + struct.pack("<I", len(name)) + name + struct.pack("<Q", data_size)


class ChunkSink:
    """Writes records to ``stream`` at once (see the module docstring); ``check`` runs before every chunk write."""

    def __init__(self, stream: IO[bytes], compression: str = "zstd", level: int = 3,
                 check: Callable[[], None] | None = None) -> None:
        self._out = stream
        self._compress = _compressor(compression, level)
        self._compression = compression
        self._check = check
        self.position = 0  # bytes written whole (the end of the last complete record group)
        self.error: BaseException | None = None
        self.chunk_indexes: list[ChunkIndex] = []
        self.attachment_indexes: list[AttachmentIndex] = []
        self.metadata_indexes: list[MetadataIndex] = []
        self.counts: dict[int, int] = {}  # channel id -> messages written, in first-message order
        self.message_count = 0
        self.start = self.end = 0  # log_time span of the messages written

    # ------------------------------------------------------------------ jobs (in order, maybe in a thread)
    def _write(self, *parts) -> None:
        """Write ``parts`` whole, then advance :attr:`position`; a short write is retried, an error kept."""
        out = self._out
        for part in parts:
            view = memoryview(part).cast("B")
            while len(view):
                n = out.write(view)
                if n is None or n <= 0:
                    raise OSError(f"the file took {n!r} of {len(view)} bytes")
                view = view[n:]
        self.position += sum(len(p) for p in parts)

    def run(self, job: str, *args) -> None:
        """Do one job unless an earlier one failed; an exception is kept in :attr:`error` (never raised)."""
        if self.error is not None:
            return
        try:
            getattr(self, "_" + job)(*args)
        except BaseException as exc:  # noqa: BLE001 - kept and raised to the writer's caller as one error
            self.error = exc

    def _header(self, profile: str, library: str) -> None:
        rb = RecordBuilder()
        Header(profile, library).write(rb)
        self._write(MAGIC, rb.end())

    def _metadata(self, name: str, data: dict[str, str]) -> None:
        rb = RecordBuilder()
        Metadata(name=name, metadata=data).write(rb)
        rec = rb.end()
        offset = self.position
        self._write(rec)
        self.metadata_indexes.append(MetadataIndex(offset=offset, length=len(rec), name=name))

    def _attachment(self, create_time: int, log_time: int, name: str, media_type: str, data: bytes) -> None:
        rb = RecordBuilder()
        Attachment(create_time=create_time, log_time=log_time, name=name, media_type=media_type,
                   data=data).write(rb)
        rec = rb.end()
        offset = self.position
        self._write(rec)
        self.attachment_indexes.append(AttachmentIndex(
            offset=offset, length=len(rec), create_time=create_time, log_time=log_time, data_size=len(data),
            name=name, media_type=media_type))

    def _chunk(self, data: bytearray, index: dict, start: int, end: int) -> None:
        """The Chunk record (compressed ``data``), then one MessageIndex per channel, in one go."""
        if self._check is not None:
            self._check()
        compressed = self._compress(data)
        head = chunk_head(start, end, len(data), zlib.crc32(data), self._compression, len(compressed))
        self._raw_chunk((head, compressed), {cid: message_index(cid, flat) for cid, flat in index.items()},
                        start, end, self._compression, len(compressed), len(data))

    def _raw_chunk(self, record: tuple, indexes: dict[int, bytes], start: int, end: int, compression: str,
                   compressed_size: int, uncompressed_size: int) -> None:
        """A whole Chunk record (``record``: its parts) and its MessageIndex records; counts from the indexes."""
        chunk_offset = self.position
        chunk_length = sum(len(p) for p in record)
        offsets = {}
        position = chunk_offset + chunk_length
        for cid, rec in indexes.items():
            offsets[cid] = position
            position += len(rec)
        self._write(*record, *indexes.values())
        self.chunk_indexes.append(ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=chunk_offset,
            chunk_length=chunk_length, message_index_offsets=offsets,
            message_index_length=position - chunk_offset - chunk_length, compression=compression,
            compressed_size=compressed_size, uncompressed_size=uncompressed_size))
        n = 0
        counts = self.counts
        for cid, rec in indexes.items():
            k = (len(rec) - _MESSAGE_INDEX_HEAD.size) // 16
            counts[cid] = counts.get(cid, 0) + k
            n += k
        if n:
            self.start, self.end = (start, end) if self.message_count == 0 else (min(self.start, start),
                                                                                  max(self.end, end))
        self.message_count += n

    def _flush(self) -> None:
        self._out.flush()

    def _summary(self, schemas: OrderedDict[int, Schema], channels: OrderedDict[int, Channel]) -> None:
        """DataEnd, the summary (schemas, channels, statistics, indexes, offsets), the footer and the magic."""
        rb = RecordBuilder()
        DataEnd(0).write(rb)
        data_end = rb.end()
        summary_start = self.position + len(data_end)
        sb = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode: Opcode, records) -> None:
            begin = sb.count
            for r in records:
                r.write(sb)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + begin,
                                         group_length=sb.count - begin))

        group(Opcode.SCHEMA, schemas.values())
        group(Opcode.CHANNEL, channels.values())
        group(Opcode.STATISTICS, [Statistics(
            message_count=self.message_count, schema_count=len(schemas), channel_count=len(channels),
            attachment_count=len(self.attachment_indexes), metadata_count=len(self.metadata_indexes),
            chunk_count=len(self.chunk_indexes), message_start_time=self.start, message_end_time=self.end,
            channel_message_counts=dict(self.counts))])
        group(Opcode.CHUNK_INDEX, self.chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, self.attachment_indexes)
        group(Opcode.METADATA_INDEX, self.metadata_indexes)
        summary_offset_start = summary_start + sb.count
        for o in offsets:
            o.write(sb)
        summary = sb.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, summary_offset_start), crc)
        Footer(summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=crc).write(rb)
        self._write(data_end, summary, rb.end(), MAGIC)
        self._out.flush()

    # ------------------------------------------------------------------ the caller's side
    def submit(self, job: str, *args) -> None:
        self.run(job, *args)

    def finish(self, schemas: OrderedDict[int, Schema], channels: OrderedDict[int, Channel]) -> None:
        """Write the summary; after a failure, first cut the file back to its last complete chunk."""
        self.drain()
        if self.error is None:
            self.run("summary", schemas, channels)
            if self.error is None:
                return
        self._salvage(schemas, channels)

    def settle(self) -> None:
        """Return when every job submitted so far is done (here: at once); later jobs may still come."""

    def drain(self) -> None:
        """Wait until every submitted job is done (nothing to wait for here)."""

    def _salvage(self, schemas, channels) -> None:
        """Cut the file back to :attr:`position` and try the summary once more; cut again if it fails too."""
        good = self.position
        try:
            self._out.truncate(good)
            self._out.seek(good)
            self._summary(schemas, channels)
        except (OSError, ValueError):  # ValueError: the stream is closed
            with contextlib.suppress(OSError, ValueError):
                self._out.truncate(good)
            self.position = good


class ThreadedSink(ChunkSink):
    """A :class:`ChunkSink` whose jobs run in one background thread, in submission order.

    ``depth``: closed chunks that may wait in the queue; a caller that gets this far ahead waits for room.
    Only chunks count: the small jobs (a flush, metadata) never make the caller wait, so the loop never
    waits for the compression of a chunk it handed over earlier unless ``depth`` chunks are still waiting.
    """

    def __init__(self, stream: IO[bytes], compression: str = "zstd", level: int = 3,
                 check: Callable[[], None] | None = None, depth: int = 1) -> None:
        super().__init__(stream, compression, level, check)
        self._depth = max(1, depth)
        self._jobs: deque = deque()
        self._waiting_chunks = 0
        self._busy = False
        self._ready = threading.Condition(threading.Lock())
        self._thread = threading.Thread(target=self._work, name="mcap-sink", daemon=True)
        self._thread.start()

    def _work(self) -> None:
        ready = self._ready
        while True:
            with ready:
                self._busy = False
                ready.notify_all()
                while not self._jobs:
                    ready.wait()
                job = self._jobs.popleft()
                self._busy = True
                if job is not None and job[0] == "chunk":
                    self._waiting_chunks -= 1
                    ready.notify_all()
            if job is None:
                return
            self.run(*job)

    def submit(self, job: str, *args) -> None:
        if not self._thread.is_alive():
            return
        with self._ready:
            if job == "chunk":
                while self._waiting_chunks >= self._depth and self._thread.is_alive():
                    self._ready.wait(0.1)
                self._waiting_chunks += 1
            self._jobs.append((job, *args))
            self._ready.notify_all()

    def settle(self) -> None:
        with self._ready:
            while (self._jobs or self._busy) and self._thread.is_alive():
                self._ready.wait(0.1)

    def drain(self) -> None:
        if self._thread.is_alive():
            with self._ready:
                self._jobs.append(None)
                self._ready.notify_all()
            self._thread.join()
