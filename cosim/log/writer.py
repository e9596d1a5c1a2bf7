"""MCAP run logs, the writing side: ros2msg/CDR channels readable in Foxglove.

Writing order: header, metadata and attachments first, then the schemas and channels together
with a first message, on disk before the run goes on. After that a chunk closes every
``chunk_duration_s`` of simulated time (default 0.5 s), at ``chunk_size`` bytes, after
``flush_every_s`` of wall time without a chunk closing on its own (a slow lock-step run), or every
``flush_every_messages`` messages; a background thread compresses (zstd) and writes each closed chunk,
so the loop pays only for appending its messages and never waits for a compression unless two closed
chunks are still waiting. A run killed at any moment leaves a file readable up to its last written
chunk (:mod:`cosim.log.reader` salvages it): it loses the open chunk and any chunk still queued for
the thread (normally none). ``log_time`` is simulated time.

The first failed write (disk full, a file-size limit, the file or its folder removed) raises
:class:`LogWriteError` once, from the next :meth:`RunLog.write`; later writes do nothing, and
:meth:`RunLog.close` leaves the file readable up to its last complete chunk (with a summary when
there is room for one).
"""

from __future__ import annotations

import contextlib
import errno
import os
import time
from pathlib import Path

from cosim.errors import RunFailed
from cosim.log.cdr import MessageType
from cosim.log.mcap_writer import ChunkedWriter
from cosim.log.schemas import CHANNELS


def ns(t_s: float) -> int:
    return int(round(t_s * 1e9))


class LogWriteError(RunFailed, OSError):
    """The run log could not be written: ``path``, ``reason`` (the OSError's text), ``errno`` and ``kept_s``
    (simulated seconds the file keeps, readable). A :class:`~cosim.errors.RunFailed`: one line, exit code 1."""

    def __init__(self, path: str | Path, reason: str, code: int | None = None, kept_s: float = 0.0) -> None:
        super().__init__(code or errno.EIO, reason, str(path))
        self.path, self.reason, self.kept_s = Path(path), reason, kept_s

    def __reduce__(self):
        return type(self), (str(self.path), self.reason, self.errno, self.kept_s)

    def __str__(self) -> str:
        return (f"cannot write the log {str(self.path)!r}: {self.reason}; the file keeps the first "
                f"{self.kept_s:.3f} s of simulated time, readable")


class RunLog:
    """One run's MCAP file. Use as a context manager: the file is finished on every exit path.

    ``compression``: "zstd" (default), "lz4" or "" (none); ``background``: compress and write in a
    thread (default True).
    """

    def __init__(self, path: str | Path, types: dict[str, MessageType], *, metadata: dict[str, dict[str, str]],
                 attachments: dict[str, tuple[str, bytes]] | None = None, flush_every_messages: int | None = None,
                 flush_every_s: float = 1.0, chunk_size: int = 4 << 20, chunk_duration_s: float = 0.5,
                 compression: str = "zstd", background: bool = True):
        self.path = Path(path)
        if not self.path.parent.is_dir():
            raise FileNotFoundError(f"log folder {str(self.path.parent)!r} does not exist")
        if not chunk_duration_s > 0:
            raise ValueError(f"chunk_duration_s {chunk_duration_s!r} must be positive")
        self._fh = open(self.path, "wb", buffering=0)  # noqa: SIM115 - closed in close(); whole chunks per write
        st = os.fstat(self._fh.fileno())
        self._identity = (st.st_dev, st.st_ino)
        self._w = ChunkedWriter(self._fh, chunk_size=chunk_size, compression=compression,
                                chunk_duration_ns=ns(chunk_duration_s), background=background,
                                check=self._check_file)
        self._sink = self._w.sink
        self._w.start(profile="ros2", library="rotor-cosim")
        for name, data in metadata.items():
            self._w.add_metadata(name, {k: str(v) for k, v in data.items()})
        now = time.time_ns()
        for name, (media_type, blob) in (attachments or {}).items():
            self._w.add_attachment(create_time=now, log_time=0, name=name, media_type=media_type, data=blob)
        self._channels: dict[str, int] = {}
        self._types = types
        for topic, mtype in types.items():
            sid = self._w.register_schema(name=mtype.name, encoding="ros2msg", data=mtype.schema_text.encode())
            self._channels[topic] = self._w.register_channel(topic=topic, message_encoding="cdr", schema_id=sid)
        self._count = 0
        self._last_flush = time.monotonic()
        self._chunks_at_flush = 0
        self._flush_every_messages = flush_every_messages or (1 << 62)
        self._flush_at = self._flush_every_messages  # message count of the next flush by count
        self._next_check = min(256, self._flush_at)
        self._flush_every_s = flush_every_s
        self._closed = False
        self._raised = False
        self._error: LogWriteError | None = None

    def _check_file(self) -> None:
        """Before each chunk write (in the writer thread): the path still names the file being written."""
        try:
            st = os.stat(self.path)
        except FileNotFoundError:
            raise OSError(errno.ENOENT, "the file or its folder was removed during the run") from None
        if (st.st_dev, st.st_ino) != self._identity:
            raise OSError(errno.ENOENT, "the file was replaced by another during the run")

    def started(self, first_topic: str, t_s: float, *values) -> None:
        """Write the first message and wait until it is on disk with the schemas and channels."""
        self.write(first_topic, t_s, *values)
        self.flush()
        self._w.sink.settle()

    def write(self, topic: str, t_s: float, *values) -> None:
        self.write_raw(topic, t_s, self._types[topic].encode(*values))

    def write_raw(self, topic: str, t_s: float, payload: bytes) -> None:
        """Append one message; raises :class:`LogWriteError` once after a failed write, then does nothing."""
        if self._sink.error is not None:
            self._fail()
            return
        t = round(t_s * 1e9)  # ns(t_s), inline: the hot path
        count = self._count
        self._w.add_message(self._channels[topic], t, payload, t, count)
        self._count = count = count + 1
        if count >= self._next_check:  # every 256 messages: the wall-clock flush; or the message-count one
            self._next_check = min(count + 256, self._flush_at)
            if count >= self._flush_at:
                self.flush()
            elif self._w.chunks_closed != self._chunks_at_flush:  # a chunk closed on its own: that is the flush
                self._chunks_at_flush = self._w.chunks_closed
                self._last_flush = time.monotonic()
            elif time.monotonic() - self._last_flush > self._flush_every_s:
                self.flush()

    def _fail(self) -> None:
        if not self._raised:
            self._raised = True
            raise self.write_error

    def flush(self) -> None:
        if self._sink.error is not None:
            self._fail()
            return
        self._w.flush()
        self._chunks_at_flush = self._w.chunks_closed
        self._flush_at = self._count + self._flush_every_messages
        self._next_check = min(self._count + 256, self._flush_at)
        self._last_flush = time.monotonic()

    @property
    def write_error(self) -> LogWriteError | None:
        """The failed write as a :class:`LogWriteError` (None while every write succeeded)."""
        exc = self._sink.error
        if exc is None:
            return None
        if self._error is None:
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc) or type(exc).__name__
            self._error = LogWriteError(self.path, reason, getattr(exc, "errno", None), self.simulated_s)
        return self._error

    @property
    def message_count(self) -> int:
        """Messages given to the log (those after a failed write included)."""
        return self._count

    @property
    def bytes_written(self) -> int:
        """Bytes of the file written whole so far (after :meth:`close`: the file's size)."""
        return self._sink.position

    @property
    def simulated_s(self) -> float:
        """Simulated time spanned by the messages written so far (last minus first log_time), s."""
        sink = self._sink
        return (sink.end - sink.start) / 1e9 if sink.message_count else 0.0

    @property
    def bytes_per_simulated_s(self) -> float | None:
        """:attr:`bytes_written` / :attr:`simulated_s` (None before a chunk spanning time is written)."""
        span = self.simulated_s
        return self.bytes_written / span if span > 0 else None

    def close(self) -> None:
        """Write the last chunk and the summary; raises :class:`LogWriteError` if a write failed and no
        write has raised it yet (the file is left readable up to its last complete chunk either way)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._w.finish()
        except Exception:  # noqa: BLE001 - kept in the sink's error, raised below as LogWriteError
            pass
        finally:
            with contextlib.suppress(OSError):
                self._fh.close()
        if self._sink.error is not None:
            self._fail()

    def __enter__(self) -> RunLog:
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is None:
            self.close()
            return
        with contextlib.suppress(LogWriteError):  # an exception is on its way out: do not replace it
            self.close()


def open_log(path: Path, *, metadata: dict[str, dict[str, str]], attachments: dict[str, tuple[str, bytes]],
             types: dict | None = None) -> RunLog:
    """The run's log; ``types``: its channels (default the paper rotor's, cosim.log.schemas.channels(nb, na))."""
    return RunLog(path, CHANNELS if types is None else types, metadata=metadata, attachments=attachments)
