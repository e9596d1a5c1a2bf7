"""Recovery of a run log cut short (killed run, full disk): every complete chunk, into a new complete file.

The source is walked record by record from its start (:func:`scan`), without trusting a summary.
Each chunk whose record is whole and whose records decompress and match their CRC is copied as it
is (no recompression), with its message indexes: the source's when they are whole and name only
channels already seen, else rebuilt from the chunk's records (the chunk is parsed then, which also
finds the schemas and channels it defines). Metadata and attachments are copied; a ``recovery``
metadata record is added; the summary is rebuilt. The output is written to a temporary file in the
destination's folder and renamed over the destination at the end, and a destination that is the
source itself (same path, a hard link or a symlink to it) is refused, so the source is never lost.
"""

from __future__ import annotations

import io
import os
import struct
import tempfile
import zlib
from array import array
from collections import OrderedDict
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Metadata, Schema

from cosim.log.checks import LogFormatError, check_log
from cosim.log.mcap_sink import MAGIC, ChunkSink, chunk_head, message_index

_HEAD = struct.Struct("<BQ")
_CHUNK_FIXED = struct.Struct("<QQQI")  # start, end, uncompressed size, uncompressed CRC
_MSG = struct.Struct("<HIQ")  # channel id, sequence, log time
_KNOWN = {int(op) for op in Opcode}


@dataclass(frozen=True)
class RecoveryReport:
    """What :func:`recover_log` saved: messages, their simulated span (s), chunks copied and dropped, and
    the source's bytes after its last whole record (the cut-off tail)."""

    messages: int
    simulated_s: float
    chunks: int
    chunks_dropped: int
    bytes_cut: int
    out: str

    def as_dict(self) -> dict:
        return {"messages": self.messages, "simulated_s": self.simulated_s, "chunks": self.chunks,
                "chunks_dropped": self.chunks_dropped, "bytes_cut": self.bytes_cut, "out": self.out,
                "files": [self.out]}


def same_file(a: str | Path, b: str | Path) -> bool:
    """True when ``b`` exists and is the file ``a`` (same device and inode: also through links)."""
    try:
        sa, sb = os.stat(a), os.stat(b)
    except OSError:
        return False
    return (sa.st_dev, sa.st_ino) == (sb.st_dev, sb.st_ino)


def scan(fh, size: int) -> Iterator[tuple[int, int, int]]:
    """(opcode, offset, body length) of each whole top-level record after the magic, in file order.

    Stops at the first record that is cut (runs past ``size``) or not an MCAP record, and at the
    footer. The stream is left after the record's 9-byte head.
    """
    pos = len(MAGIC)
    while pos + _HEAD.size <= size:
        fh.seek(pos)
        head = fh.read(_HEAD.size)
        if len(head) < _HEAD.size:
            return
        op, length = _HEAD.unpack(head)
        if op not in _KNOWN or pos + _HEAD.size + length > size:
            return
        yield op, pos, length
        if op == Opcode.FOOTER:
            return
        pos += _HEAD.size + length


def _read(body: bytes, record_type):
    return record_type.read(ReadDataStream(io.BytesIO(body)))


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    if compression == "":
        return data
    raise LogFormatError(f"chunk compression {compression!r} is not supported")


class _Recovery:
    """The walk: chunks checked and copied into ``sink``; schemas and channels kept for the summary."""

    def __init__(self, fh, size: int, sink: ChunkSink, copy: bool = True) -> None:
        self.fh, self.size, self.sink, self.copy = fh, size, sink, copy
        self.schemas: OrderedDict[int, Schema] = OrderedDict()
        self.channels: OrderedDict[int, Channel] = OrderedDict()
        self.chunks = self.dropped = 0
        self.end = len(MAGIC)  # end of the last whole record read

    def run(self) -> None:
        records = scan(self.fh, self.size)
        pending = None  # a chunk waiting for the message index records that follow it
        for op, offset, length in records:
            if op == Opcode.MESSAGE_INDEX and pending is not None:
                pending[2].append(self.fh.read(length))
                self.end = offset + 9 + length
                continue
            if pending is not None:  # another record follows: the chunk's message indexes are all there
                self._copy(*pending, whole=True)
                pending = None
            if op in (Opcode.DATA_END, Opcode.FOOTER):
                break  # the summary follows: rebuilt, not copied
            self.end = offset + 9 + length
            if op == Opcode.CHUNK:
                pending = (offset, length, [])
                continue
            body = self.fh.read(length) if op != Opcode.HEADER else b""
            if op == Opcode.METADATA:
                md = _read(body, Metadata)
                self.sink.run("metadata", md.name, dict(md.metadata))
            elif op == Opcode.ATTACHMENT:
                a = _read(body, Attachment)
                self.sink.run("attachment", a.create_time, a.log_time, a.name, a.media_type, a.data)
            elif op == Opcode.SCHEMA:
                self._schema(_read(body, Schema))
            elif op == Opcode.CHANNEL:
                self._channel(_read(body, Channel))
        if pending is not None:  # the file ends in (or just after) this chunk's indexes: they may be cut
            self._copy(*pending, whole=False)
        if self.sink.error is not None:
            raise self.sink.error

    def _schema(self, s: Schema) -> None:
        self.schemas.setdefault(s.id, s)

    def _channel(self, c: Channel) -> None:
        self.channels.setdefault(c.id, c)

    def _copy(self, offset: int, length: int, index_bodies: list[bytes], whole: bool) -> None:
        """Check one chunk and copy it with its message indexes (rebuilt unless the source's are ``whole``
        and will do). Counting only (``copy`` False), a chunk with such indexes is not even decompressed."""
        self.fh.seek(offset + 9)
        if not self.copy and whole:
            head = self.fh.read(_CHUNK_FIXED.size + 4)
            start, end, usize, _crc = _CHUNK_FIXED.unpack_from(head, 0)
            indexes = self._source_indexes(index_bodies, usize)
            if indexes is not None:
                self.sink.run("raw_chunk", (b"",), indexes, start, end, "", 0, usize)
                self.chunks += 1
                return
            self.fh.seek(offset + 9)
        body = self.fh.read(length)
        try:
            start, end, usize, crc = _CHUNK_FIXED.unpack_from(body, 0)
            (clen,) = struct.unpack_from("<I", body, _CHUNK_FIXED.size)
            p = _CHUNK_FIXED.size + 4
            compression = body[p: p + clen].decode()
            (dlen,) = struct.unpack_from("<Q", body, p + clen)
            data_at = p + clen + 8
            compressed = body[data_at: data_at + dlen]
            data = _decompress(compression, compressed, usize)
            if len(data) != usize or (crc and zlib.crc32(data) != crc):
                raise ValueError("size or CRC mismatch")
        except Exception:  # noqa: BLE001 - a damaged chunk is dropped, the walk goes on
            self.dropped += 1
            return
        indexes = self._source_indexes(index_bodies, usize) if whole else None
        if indexes is None:
            indexes = self._parse(data)
        if not indexes and start == end == 0:
            return  # no messages (schemas and channels only, now kept in the summary)
        head = chunk_head(start, end, usize, crc, compression, len(compressed))
        self.sink.run("raw_chunk", (head, compressed), indexes, start, end, compression, len(compressed), usize)
        self.chunks += 1

    def _source_indexes(self, bodies: list[bytes], usize: int) -> dict[int, bytes] | None:
        """The source's MessageIndex records for the chunk, when whole, in range and for known channels."""
        if not bodies:
            return None
        out = {}
        for b in bodies:
            if len(b) < 6:
                return None
            cid, n = struct.unpack_from("<HI", b, 0)
            if cid not in self.channels or n != len(b) - 6 or n % 16:
                return None
            entries = np.frombuffer(b, "<u8", offset=6)
            if len(entries) and entries[1::2].max() >= usize:
                return None
            out[cid] = _HEAD.pack(Opcode.MESSAGE_INDEX, len(b)) + b
        return out

    def _parse(self, data: bytes) -> dict[int, bytes]:
        """Index the chunk's messages from its records; keep the schemas and channels it defines."""
        flat: dict[int, array] = {}
        i, n = 0, len(data)
        while i + 9 <= n:
            op, length = _HEAD.unpack_from(data, i)
            if op == Opcode.MESSAGE:
                cid, _seq, log_time = _MSG.unpack_from(data, i + 9)
                a = flat.get(cid)
                if a is None:
                    a = flat[cid] = array("Q")
                a.append(log_time)
                a.append(i)
            elif op == Opcode.SCHEMA:
                self._schema(_read(data[i + 9: i + 9 + length], Schema))
            elif op == Opcode.CHANNEL:
                self._channel(_read(data[i + 9: i + 9 + length], Channel))
            i += 9 + length
        return {cid: message_index(cid, a) for cid, a in flat.items()}


class _Nowhere(io.RawIOBase):
    """A stream that takes every byte and keeps none (counting without writing)."""

    def writable(self) -> bool:
        return True

    def write(self, b) -> int:
        return len(b)


def salvage_statistics(path: str | Path) -> tuple[dict[str, int], int | None, int | None]:
    """(messages per topic, first and last log_time in ns) of the complete chunks of a log cut short, from
    the message indexes that follow each chunk (only a chunk without whole indexes is decompressed)."""
    with open(path, "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        sink = ChunkSink(_Nowhere())
        walk = _Recovery(fh, size, sink, copy=False)
        walk.run()
    counts = {walk.channels[cid].topic: n for cid, n in sink.counts.items() if cid in walk.channels}
    if not sink.message_count:
        return counts, None, None
    return counts, sink.start, sink.end


def salvage_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """The metadata records of a log cut short, from its top-level records (no chunk is read)."""
    out: dict[str, dict[str, str]] = {}
    with open(path, "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        for op, _offset, length in scan(fh, size):
            if op == Opcode.METADATA:
                md = _read(fh.read(length), Metadata)
                out[md.name] = dict(md.metadata)
            elif op in (Opcode.DATA_END, Opcode.FOOTER):
                break
    return out


def recover_log(src: str | Path, dst: str | Path) -> RecoveryReport:
    """Rewrite the log ``src`` (cut short or not) as a complete MCAP file ``dst``; see the module docstring."""
    check_log(src)
    src, dst = Path(src), Path(dst)
    if same_file(src, dst):
        raise LogFormatError(f"--recover {str(dst)!r} is the input log itself (the same file, or a link to it): "
                             "choose another output path")
    folder = dst.parent if str(dst.parent) else Path(".")
    if not folder.is_dir():
        raise LogFormatError(f"--recover {str(dst)!r}: folder {str(folder)!r} does not exist")
    if dst.is_dir():
        raise LogFormatError(f"--recover {str(dst)!r} is a folder: name the output file")
    fd, tmp = tempfile.mkstemp(prefix=f".{dst.name}.", suffix=".part", dir=folder)
    umask = os.umask(0)
    os.umask(umask)
    os.fchmod(fd, 0o666 & ~umask)  # as an ordinary new file (mkstemp makes it 0600)
    try:
        with os.fdopen(fd, "wb") as out, open(src, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            sink = ChunkSink(out)
            sink.run("header", "ros2", "rotor-cosim log-recover")
            walk = _Recovery(fh, size, sink)
            walk.run()
            span = (sink.end - sink.start) / 1e9 if sink.message_count else 0.0
            sink.run("metadata", "recovery", {"source": str(src), "messages": str(sink.message_count),
                                              "simulated_s": repr(span), "chunks": str(walk.chunks),
                                              "chunks_dropped": str(walk.dropped),
                                              "bytes_cut": str(size - walk.end)})
            sink.finish(walk.schemas, walk.channels)
            if sink.error is not None:
                raise sink.error
        os.replace(tmp, dst)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return RecoveryReport(sink.message_count, span, walk.chunks, walk.dropped, size - walk.end, str(dst))
