"""MCAP run logs, the writing side: ros2msg/CDR channels readable in Foxglove.

Writing order: header, metadata and attachments first, then the schemas and channels together
with a first message, flushed at once. After that, one chunk is closed every
``flush_every_messages`` messages or ``flush_every_s`` of wall time. A run killed at any moment
leaves a file readable up to its last closed chunk (:mod:`cosim.log.reader` salvages it).
``log_time`` is simulated time.
"""

from __future__ import annotations

import time
from pathlib import Path

from cosim.log.cdr import MessageType
from cosim.log.mcap_writer import ChunkedWriter
from cosim.log.schemas import CHANNELS


def ns(t_s: float) -> int:
    return int(round(t_s * 1e9))


class RunLog:
    """One run's MCAP file. Use as a context manager: the file is finished on every exit path."""

    def __init__(self, path: str | Path, types: dict[str, MessageType], *, metadata: dict[str, dict[str, str]],
                 attachments: dict[str, tuple[str, bytes]] | None = None, flush_every_messages: int = 20000,
                 flush_every_s: float = 1.0, chunk_size: int = 4 << 20):
        self.path = Path(path)
        if not self.path.parent.is_dir():
            raise FileNotFoundError(f"log folder {str(self.path.parent)!r} does not exist")
        self._fh = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._w = ChunkedWriter(self._fh, chunk_size=chunk_size)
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
        self._since_flush = 0
        self._last_flush = time.monotonic()
        self._flush_every_messages = flush_every_messages
        self._flush_every_s = flush_every_s
        self._closed = False

    def started(self, first_topic: str, t_s: float, *values) -> None:
        """Write the first message and flush, so that schemas and channels are on disk at once."""
        self.write(first_topic, t_s, *values)
        self.flush()

    def write(self, topic: str, t_s: float, *values) -> None:
        self.write_raw(topic, t_s, self._types[topic].encode(*values))

    def write_raw(self, topic: str, t_s: float, payload: bytes) -> None:
        t = ns(t_s)
        self._w.add_message(self._channels[topic], log_time=t, data=payload, publish_time=t, sequence=self._count)
        self._count += 1
        self._since_flush += 1
        if self._since_flush >= self._flush_every_messages or (
            self._since_flush & 255 == 0 and time.monotonic() - self._last_flush > self._flush_every_s
        ):
            self.flush()

    def flush(self) -> None:
        self._w.flush()
        self._since_flush = 0
        self._last_flush = time.monotonic()

    @property
    def message_count(self) -> int:
        return self._count

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._w.finish()
        finally:
            self._fh.close()

    def __enter__(self) -> RunLog:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_log(path: Path, *, metadata: dict[str, dict[str, str]], attachments: dict[str, tuple[str, bytes]],
             types: dict | None = None) -> RunLog:
    """The run's log; ``types``: its channels (default the paper rotor's, cosim.log.schemas.channels(nb, na))."""
    return RunLog(path, CHANNELS if types is None else types, metadata=metadata, attachments=attachments)
