"""Where rotorbus channels live: a private (0700) directory, one ring file per channel."""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import re
import stat
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

ENV_DIR = "ROTORBUS_DIR"
_CHANNEL_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


def default_dir() -> Path:
    """$ROTORBUS_DIR, else $XDG_RUNTIME_DIR/rotorbus, else /dev/shm/rotorbus-<uid>, else <tmp>/rotorbus-<uid>.

    The memory file systems come first: a ring on a disk file system works the same, but the
    kernel writes its pages back to disk now and then.
    """
    env = os.environ.get(ENV_DIR)
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_RUNTIME_DIR")
    if xdg and os.path.isdir(xdg) and os.access(xdg, os.W_OK):
        return Path(xdg) / "rotorbus"
    if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK):
        return Path("/dev/shm") / f"rotorbus-{os.getuid()}"
    return Path(tempfile.gettempdir()) / f"rotorbus-{os.getuid()}"


def private_dir(path: str | os.PathLike[str] | None = None) -> Path:
    """Create (mode 0700) or verify the bus directory; refuse one that is not private."""
    d = Path(path) if path is not None else default_dir()
    with contextlib.suppress(FileExistsError):
        d.mkdir(mode=0o700, parents=True)
    st = os.lstat(d)
    if not stat.S_ISDIR(st.st_mode):
        raise PermissionError(f"rotorbus directory {d} is not a directory")
    if st.st_uid != os.getuid():
        raise PermissionError(f"rotorbus directory {d} is owned by uid {st.st_uid}")
    if st.st_mode & 0o077:
        raise PermissionError(
            f"rotorbus directory {d} has mode {stat.S_IMODE(st.st_mode):o}, needs 700"
        )
    return d


def check_channel(channel: str) -> str:
    """Validate a channel name (it becomes a file name)."""
    if not _CHANNEL_RE.match(channel):
        raise ValueError(
            f"rotorbus channel {channel!r} is invalid: use 1-64 characters from "
            "A-Z a-z 0-9 _ . - , starting with a letter or digit"
        )
    return channel


@contextlib.contextmanager
def dir_lock(directory: Path, timeout: float = 10.0) -> Iterator[None]:
    """Hold an exclusive flock on the directory itself (no lock file is left behind)."""
    fd = os.open(directory, os.O_RDONLY | os.O_DIRECTORY)
    try:
        deadline = time.monotonic() + timeout
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError as exc:
                if exc.errno not in (errno.EAGAIN, errno.EACCES):
                    raise
                if time.monotonic() > deadline:
                    raise TimeoutError(f"could not lock {directory} within {timeout} s") from None
                time.sleep(0.001)
        yield
    finally:
        os.close(fd)
