"""A chunked MCAP writer whose per-message cost is one ``struct.pack`` and a few appends.

It writes the same records, in the same places, as ``mcap.writer.Writer`` (chunked, zstd or lz4 or
none, message and chunk indexes, statistics, summary offsets, summary CRC), and uses that package's
record classes for every record except the hot ones: the Message record, which it packs itself into
the open chunk, and the Chunk and MessageIndex records (:mod:`cosim.log.mcap_sink`). One difference in
placement: a metadata record or attachment added after messages closes the open chunk first (``mcap``'s
Writer writes it ahead of the still-open chunk); both are valid MCAP. Reading stays with the ``mcap``
package.

A chunk closes when it exceeds ``chunk_size`` bytes (uncompressed) or, with ``chunk_duration_ns``,
when its messages span that much log time, or on :meth:`ChunkedWriter.flush`. Closed chunks go to a
sink (:class:`~cosim.log.mcap_sink.ChunkSink`), which compresses and writes them; with
``background=True`` that happens in a thread, so the caller pays only the appends.
"""

from __future__ import annotations

import struct
from array import array
from collections import OrderedDict
from typing import IO

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Channel, Schema

from cosim.log.mcap_sink import MAGIC, ChunkSink, ThreadedSink

__all__ = ["MAGIC", "ChunkedWriter"]

_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log time, publish time
_MESSAGE_FIXED = 2 + 4 + 8 + 8
_NO_LIMIT = 1 << 63


class ChunkedWriter:
    """MCAP writer (the ``mcap.writer.Writer`` calls a run log uses); see the module docstring.

    ``compression``: "zstd" (default), "lz4" or "" (none); ``check``: called before each chunk is
    written (it may raise OSError, e.g. when the file has vanished).
    """

    def __init__(self, stream: IO[bytes], chunk_size: int = 4 << 20, compression_level: int = 3, *,
                 compression: str = "zstd", chunk_duration_ns: int | None = None, background: bool = False,
                 check=None) -> None:
        sink_type = ThreadedSink if background else ChunkSink
        self.sink: ChunkSink = sink_type(stream, compression, compression_level, check)
        self._chunk_size = chunk_size
        self._chunk_duration = _NO_LIMIT if chunk_duration_ns is None else int(chunk_duration_ns)
        self._chunk = bytearray()
        self._index: dict[int, array] = {}  # channel id -> array('Q') [log_time, offset, log_time, offset, ...]
        self._chunk_start = self._chunk_end = 0
        self._chunk_messages = 0
        self.chunks_closed = 0  # chunks handed to the sink so far
        self._schemas: OrderedDict[int, Schema] = OrderedDict()
        self._channels: OrderedDict[int, Channel] = OrderedDict()
        self._finished = False

    # ------------------------------------------------------------------ records outside the chunks
    def start(self, profile: str = "", library: str = "rotor-cosim") -> None:
        self.sink.submit("header", profile, library)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self.flush_chunk()
        self.sink.submit("metadata", name, dict(data))

    def add_attachment(self, create_time: int, log_time: int, name: str, media_type: str, data: bytes) -> None:
        self.flush_chunk()
        self.sink.submit("attachment", create_time, log_time, name, media_type, bytes(data))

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
        """Append one Message record to the open chunk (closed by size or log-time span, see the class)."""
        chunk = self._chunk
        if self._chunk_messages == 0:
            self._chunk_start = self._chunk_end = log_time
        elif log_time < self._chunk_start:
            self._chunk_start = log_time
        elif log_time > self._chunk_end:
            self._chunk_end = log_time
        index = self._index.get(channel_id)
        if index is None:
            index = self._index[channel_id] = array("Q")
        index.append(log_time)
        index.append(len(chunk))
        chunk += _MESSAGE_HEAD.pack(Opcode.MESSAGE, _MESSAGE_FIXED + len(data), channel_id, sequence, log_time,
                                    publish_time)
        chunk += data
        self._chunk_messages += 1
        if len(chunk) > self._chunk_size or self._chunk_end - self._chunk_start >= self._chunk_duration:
            self.flush_chunk()

    # ------------------------------------------------------------------ chunks and the summary
    def flush_chunk(self) -> None:
        """Close the open chunk (if it holds a message) and hand it to the sink."""
        if self._chunk_messages == 0:
            return
        self.sink.submit("chunk", self._chunk, self._index, self._chunk_start, self._chunk_end)
        self.chunks_closed += 1
        self._chunk = bytearray()
        self._index = {}
        self._chunk_messages = 0

    def flush(self) -> None:
        """Close the open chunk and flush the stream: everything so far is readable after a crash
        (with ``background``, once the thread has written it)."""
        self.flush_chunk()
        self.sink.submit("flush")

    def finish(self) -> None:
        """The last chunk, DataEnd, the summary (schemas, channels, statistics, indexes, offsets), the footer.

        After a failed write the file is cut back to its last complete chunk first (see
        :mod:`cosim.log.mcap_sink`), then that write's exception is raised (it stays in ``sink.error``).
        """
        if self._finished:
            return
        self._finished = True
        self.flush_chunk()
        self.sink.finish(self._schemas, self._channels)
        if self.sink.error is not None:
            raise self.sink.error
