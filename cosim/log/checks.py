"""Is this file an MCAP run log, and did its writer finish it? (The reader's and the recovery's first checks.)"""

from __future__ import annotations

from pathlib import Path

MAGIC = b"\x89MCAP0\r\n"


class LogFormatError(ValueError):
    """The file is not an MCAP run log (empty, another format, or no channel of that name)."""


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
