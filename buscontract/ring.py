"""A channel of the embedded bus: one shared-memory ring of CAN frames, woken by a futex.

The ring is a file ``<channel>.ring`` in the private (0700) bus directory, mapped by every
bus on the channel. Writers append under an open-file-description lock (released by the
kernel if a writer dies); each reader keeps its own position, so every frame reaches every
reader in one total order. A reader that falls a whole ring behind loses the oldest frames
and learns exactly how many (each slot carries its sequence number). Readers sleep on a
futex on the ring's write counter; a writer wakes them after each frame.

Membership is a shared ``flock`` on the ring file, so a crashed process leaves nothing
that blocks the channel: the kernel drops its locks, the next bus to open or close a
channel of the directory removes rings that nobody holds.

Memory ordering: the counters are aligned 8-byte words read and written whole (a
``memoryview`` of unsigned 64-bit words), in program order, which x86-64 (TSO) keeps
across processes; other architectures are refused.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import mmap
import os
import platform
import struct
import threading
from pathlib import Path

from buscontract import paths

MAGIC = b"RBRING01"
SLOT_SIZE = 96
HEADER_SIZE = 128
DEFAULT_SLOTS = 1 << 16  # 6 MiB per channel: 65,536 frames a late reader can still catch up on
MIN_SLOTS, MAX_SLOTS = 16, 1 << 22
MAX_DATA = 64
_INVALID = (1 << 64) - 1  # slot sequence while a writer fills it
# header: magic, slot count, slot size; the write counter is the u64 word at byte 64
_GEOMETRY = struct.Struct("<8sII")
_WRITE_WORD = 64 // 8
# slot after its u64 sequence: timestamp [s], source bus id, arbitration id, flags, dlc, data length
SLOT_BODY = struct.Struct("<dQIBBBx")
SLOT_DATA = 8 + SLOT_BODY.size  # 32

_SYS_FUTEX = 202  # x86-64
_FUTEX_WAIT, _FUTEX_WAKE = 0, 1
_INT_MAX = 0x7FFFFFFF
_OFD_WRLCK = struct.pack("@hhqqi4x", fcntl.F_WRLCK, os.SEEK_SET, 0, 1, 0)
_OFD_UNLCK = struct.pack("@hhqqi4x", fcntl.F_UNLCK, os.SEEK_SET, 0, 1, 0)


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _libc() -> ctypes.CDLL:
    lib = ctypes.CDLL(None, use_errno=True)
    lib.syscall.restype = ctypes.c_long
    return lib


def supported() -> str | None:
    """None when this machine can carry the ring, else the reason."""
    if platform.system() != "Linux" or platform.machine() not in ("x86_64", "AMD64"):
        return f"the rotorbus ring needs Linux on x86-64 (futex and TSO ordering), not " \
               f"{platform.system()} {platform.machine()}"
    return None


def ring_path(channel: str, directory: str | os.PathLike[str] | None = None) -> Path:
    """The ring file of ``channel`` inside the private bus directory."""
    return paths.private_dir(directory) / f"{paths.check_channel(channel)}.ring"


def _unheld(path: Path) -> bool:
    """True when no bus holds ``path`` (a leftover of a crashed process)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False
    else:
        return True
    finally:
        os.close(fd)


def prune_stale(directory: Path) -> list[Path]:
    """Remove the rings of ``directory`` that nobody holds (call with the directory locked)."""
    gone = []
    for p in directory.glob("*.ring"):
        if _unheld(p):
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
            gone.append(p)
    return gone


def live_channels(directory: Path) -> list[str]:
    """Channels of ``directory`` with at least one bus attached (the probe holds the directory lock,
    so it never meets a bus half attached)."""
    with paths.dir_lock(directory):
        return sorted(p.stem for p in directory.glob("*.ring") if not _unheld(p))


class Ring:
    """One process's attachment to a channel's ring: append, read from its own position, wait.

    Appends from several threads are serialized, and so are reads (one position per bus);
    :meth:`close` waits for a reader or writer in progress, so no thread touches the
    mapping after it is gone (those calls raise ``OSError(EBADF)`` instead).
    """

    def __init__(self, path: Path, slots: int = DEFAULT_SLOTS, lock_timeout: float = 10.0) -> None:
        reason = supported()
        if reason:
            raise OSError(errno.ENOSYS, reason)
        self.path = path
        with paths.dir_lock(path.parent, lock_timeout):
            prune_stale(path.parent)
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
            try:
                self.slots = self._attach(fd, slots)
            except BaseException:
                os.close(fd)
                raise
        self._fd = fd
        size = HEADER_SIZE + self.slots * SLOT_SIZE
        self._mm = mmap.mmap(fd, size, mmap.MAP_SHARED, mmap.PROT_READ | mmap.PROT_WRITE)
        self._words = memoryview(self._mm).cast("Q")
        self._anchor = ctypes.c_char.from_buffer(self._mm)
        self._futex = ctypes.c_void_p(ctypes.addressof(self._anchor) + _WRITE_WORD * 8)
        self._libc = _libc()
        self._tx_lock = threading.Lock()
        self._rx_lock = threading.Lock()
        self._timespec = _Timespec()
        self.position = self._words[_WRITE_WORD]  # a new bus hears what is sent from now on
        self.lost = 0
        self.closed = False
        self._owner_pid = os.getpid()  # a forked child shares our lock: it must not remove the ring

    @staticmethod
    def _attach(fd: int, slots: int) -> int:
        """Take a share of the ring; the first holder (re)initializes it. Returns its slot count."""
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            first = True
        except OSError:
            first = False
        if not first:
            fcntl.flock(fd, fcntl.LOCK_SH)  # others hold it: join their ring as it is
            head = os.pread(fd, _GEOMETRY.size, 0)
            magic, n, slot_size = _GEOMETRY.unpack(head) if len(head) == _GEOMETRY.size else (b"", 0, 0)
            if magic != MAGIC or slot_size != SLOT_SIZE or n <= 0 or \
                    os.fstat(fd).st_size < HEADER_SIZE + n * SLOT_SIZE:
                raise OSError(errno.EINVAL, "not a rotorbus ring (or one of another version)")
            return n
        os.ftruncate(fd, 0)  # nobody holds it: a fresh ring (zeros), then share it
        os.ftruncate(fd, HEADER_SIZE + slots * SLOT_SIZE)
        os.pwrite(fd, _GEOMETRY.pack(MAGIC, slots, SLOT_SIZE), 0)
        fcntl.flock(fd, fcntl.LOCK_SH)
        return slots

    # ------------------------------------------------------------------ writing
    def append(self, body: bytes) -> None:
        """Publish one frame: ``body`` is SLOT_BODY plus data (at most SLOT_SIZE - 8 bytes)."""
        words, mm = self._words, self._mm
        with self._tx_lock:
            if self.closed:
                raise OSError(errno.EBADF, "ring is closed")
            fcntl.fcntl(self._fd, fcntl.F_OFD_SETLKW, _OFD_WRLCK)
            try:
                seq = words[_WRITE_WORD]
                off = HEADER_SIZE + (seq % self.slots) * SLOT_SIZE
                words[off >> 3] = _INVALID
                mm[off + 8:off + 8 + len(body)] = body
                words[off >> 3] = seq
                words[_WRITE_WORD] = seq + 1
            finally:
                fcntl.fcntl(self._fd, fcntl.F_OFD_SETLKW, _OFD_UNLCK)
        self._libc.syscall(_SYS_FUTEX, self._futex, _FUTEX_WAKE, _INT_MAX, None, None, 0)

    # ------------------------------------------------------------------ reading
    def pending(self) -> bool:
        """True when a frame this reader has not read yet is in the ring."""
        with self._rx_lock:
            if self.closed:
                raise OSError(errno.EBADF, "ring is closed")
            return self._words[_WRITE_WORD] != self.position

    def take(self) -> bytes | None:
        """The next frame's slot bytes (after its sequence) or None; counts frames lost to overrun."""
        with self._rx_lock:
            if self.closed:
                raise OSError(errno.EBADF, "ring is closed")
            return self._take()

    def _take(self) -> bytes | None:
        words = self._words
        while True:
            head = words[_WRITE_WORD]
            pos = self.position
            if pos == head:
                return None
            n = self.slots
            if head - pos > n:
                self._skip(head)
                continue
            off = HEADER_SIZE + (pos % n) * SLOT_SIZE
            raw = self._mm[off + 8:off + SLOT_SIZE]
            if words[off >> 3] != pos:  # overwritten while we looked: we were a ring behind
                self._skip(words[_WRITE_WORD])
                continue
            self.position = pos + 1
            return raw

    def _skip(self, head: int) -> None:
        """Jump to a quarter ring behind the writer, counting what was jumped over as lost."""
        new = head - (self.slots - self.slots // 4)
        self.lost += new - self.position
        self.position = new

    def wait(self, timeout: float | None) -> bool:
        """Sleep until a new frame is published or ``timeout`` s pass; True if one is pending."""
        with self._rx_lock:
            if self.closed:
                raise OSError(errno.EBADF, "ring is closed")
            return self._wait(timeout)

    def _wait(self, timeout: float | None) -> bool:
        words = self._words
        seen = words[_WRITE_WORD]
        if seen != self.position:
            return True
        ts = None
        if timeout is not None:
            timeout = max(timeout, 0.0)
            whole = int(timeout)
            self._timespec.tv_sec = whole
            self._timespec.tv_nsec = int((timeout - whole) * 1e9)
            ts = ctypes.byref(self._timespec)
        self._libc.syscall(_SYS_FUTEX, self._futex, _FUTEX_WAIT, seen & 0xFFFFFFFF, ts, None, 0)
        return words[_WRITE_WORD] != self.position

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Detach; the last bus of the channel removes the ring file."""
        if self.closed:
            return
        self.closed = True
        self._libc.syscall(_SYS_FUTEX, self._futex, _FUTEX_WAKE, _INT_MAX, None, None, 0)
        with self._tx_lock, self._rx_lock:  # a sleeping reader of this ring wakes within 1 s at worst
            self._words.release()
            del self._anchor
            self._mm.close()
        if os.getpid() != self._owner_pid:
            os.close(self._fd)
            return
        try:
            with paths.dir_lock(self.path.parent):
                try:
                    fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError:
                    pass  # others still hold it
                else:
                    with contextlib.suppress(FileNotFoundError):
                        if os.stat(self.path).st_ino == os.fstat(self._fd).st_ino:
                            self.path.unlink()
        except OSError:
            pass  # directory gone or unlockable: the ring is pruned by its next user
        finally:
            os.close(self._fd)
