"""A channel of the embedded bus: one shared-memory ring of CAN frames, woken by a futex.

The ring is a file ``<channel>.ring`` in the private (0700) bus directory, mapped by every
bus on the channel. Writers append under the ring's writers' lock; each reader keeps its own
position, so every frame reaches every reader in one total order. A reader that falls a whole
ring behind loses the oldest frames and learns exactly how many (each slot carries its
sequence number). Readers sleep on a futex on the ring's write counter; a writer wakes them
after each frame.

The writers' lock is a robust, process-shared pthread mutex in the ring's header: taken and
released in user space (no system call) when uncontended, and released by the kernel if its
holder dies (the next writer gets ``EOWNERDEAD``, marks it consistent and goes on). A writer
that dies mid-frame leaves its slot marked invalid and the write counter where it was, so the
next writer overwrites that slot. This module reaches the mutex through ctypes; the compiled
path (``buscontract/fast/port.c``) uses the same one.

Waking is skipped when no reader can be asleep: a compiled reader counts itself in the
header's ``sleepers`` word around its futex wait; a reader that does not count itself (this
module's) sets the sticky ``uncounted readers`` flag when it attaches, after which every
writer always wakes. A counted reader that dies asleep leaves the count up: writers then wake
needlessly, never too little.

Membership is a shared ``flock`` on the ring file, so a crashed process leaves nothing
that blocks the channel: the kernel drops its locks, the next bus to open or close a
channel of the directory removes rings that nobody holds.

Layout (version 2, ``RBRING02``): header of 128 bytes -- magic, slot count (u32), slot size
(u32), the writers' mutex (40 bytes at 16), ``sleepers`` (u32 at 56), flags (u32 at 60), the
write counter (u64 at 64) -- then the slots: sequence (u64), ``SLOT_BODY``, data. A bus of
another version refuses to join the ring.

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

MAGIC = b"RBRING02"
SLOT_SIZE = 96
HEADER_SIZE = 128
DEFAULT_SLOTS = 1 << 16  # 6 MiB per channel: 65,536 frames a late reader can still catch up on
MIN_SLOTS, MAX_SLOTS = 16, 1 << 22
MAX_DATA = 64
_INVALID = (1 << 64) - 1  # slot sequence while a writer fills it
# header: magic, slot count, slot size; the writers' mutex at 16, sleepers and flags (u32) at 56 and 60,
# the write counter is the u64 word at byte 64
_GEOMETRY = struct.Struct("<8sII")
_SIZES = struct.Struct("<II")  # slot count, slot size (after the magic)
MUTEX_OFFSET, MUTEX_SIZE = 16, 40  # glibc/musl x86-64 sizeof(pthread_mutex_t)
SLEEPERS_OFFSET, FLAGS_OFFSET = 56, 60
FLAG_UNCOUNTED_READERS = 0x1  # a reader that does not count itself in ``sleepers`` may sleep: always wake
_WRITE_WORD = 64 // 8
# slot after its u64 sequence: timestamp [s], source bus id, arbitration id, flags, dlc, data length
SLOT_BODY = struct.Struct("<dQIBBBx")
SLOT_DATA = 8 + SLOT_BODY.size  # 32

_SYS_FUTEX = 202  # x86-64
_FUTEX_WAIT, _FUTEX_WAKE = 0, 1
_INT_MAX = 0x7FFFFFFF
_PTHREAD_MUTEX_ROBUST, _PTHREAD_PROCESS_SHARED = 1, 1


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _libc() -> ctypes.CDLL:
    lib = ctypes.CDLL(None, use_errno=True)
    lib.syscall.restype = ctypes.c_long
    for name in ("pthread_mutex_lock", "pthread_mutex_unlock", "pthread_mutex_consistent",
                 "pthread_mutexattr_init", "pthread_mutexattr_destroy"):
        getattr(lib, name).argtypes = [ctypes.c_void_p]
        getattr(lib, name).restype = ctypes.c_int
    for name in ("pthread_mutexattr_setpshared", "pthread_mutexattr_setrobust"):
        getattr(lib, name).argtypes = [ctypes.c_void_p, ctypes.c_int]
        getattr(lib, name).restype = ctypes.c_int
    lib.pthread_mutex_init.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    lib.pthread_mutex_init.restype = ctypes.c_int
    return lib


def _check(rc: int, what: str) -> None:
    if rc != 0:
        raise OSError(rc, f"{what}: {os.strerror(rc)}")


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

    def __init__(self, path: Path, slots: int = DEFAULT_SLOTS, lock_timeout: float = 10.0,
                 counted_reader: bool = False) -> None:
        """Attach to (or create) the ring at ``path``.

        ``counted_reader``: the caller's reads go through a reader that counts itself in ``sleepers``
        (the compiled port); otherwise this ring flags the channel as having uncounted readers.
        """
        reason = supported()
        if reason:
            raise OSError(errno.ENOSYS, reason)
        self.path = path
        self._libc = _libc()
        with paths.dir_lock(path.parent, lock_timeout):
            prune_stale(path.parent)
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
            try:
                self.slots, first = self._attach(fd, slots)
                size = HEADER_SIZE + self.slots * SLOT_SIZE
                self._mm = mmap.mmap(fd, size, mmap.MAP_SHARED, mmap.PROT_READ | mmap.PROT_WRITE)
                self._anchor = ctypes.c_char.from_buffer(self._mm)
                self._mutex = ctypes.c_void_p(ctypes.addressof(self._anchor) + MUTEX_OFFSET)
                if first:  # initialized, then marked as a ring, then shared: no one joins a half-made ring
                    self._init_writers_lock()
                    self._mm[0:len(MAGIC)] = MAGIC
                    fcntl.flock(fd, fcntl.LOCK_SH)
            except BaseException:
                if getattr(self, "_anchor", None) is not None:
                    del self._anchor
                if getattr(self, "_mm", None) is not None:
                    self._mm.close()
                os.close(fd)
                raise
        self._fd = fd
        self._words = memoryview(self._mm).cast("Q")
        self._futex = ctypes.c_void_p(ctypes.addressof(self._anchor) + _WRITE_WORD * 8)
        if not counted_reader:
            memoryview(self._mm).cast("I")[FLAGS_OFFSET // 4] = FLAG_UNCOUNTED_READERS  # sticky, only ever set
        self._tx_lock = threading.Lock()
        self._rx_lock = threading.Lock()
        self._timespec = _Timespec()
        self.position = self._words[_WRITE_WORD]  # a new bus hears what is sent from now on
        self.lost = 0
        self.closed = False
        self._owner_pid = os.getpid()  # a forked child shares our lock: it must not remove the ring

    @staticmethod
    def _attach(fd: int, slots: int) -> tuple[int, bool]:
        """Take a share of the ring, or hold it alone to (re)initialize it: (slot count, first).

        The first holder keeps its exclusive lock; the caller initializes the header and then shares it.
        """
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
            return n, False
        os.ftruncate(fd, 0)  # nobody holds it: a fresh ring (zeros, no magic yet)
        os.ftruncate(fd, HEADER_SIZE + slots * SLOT_SIZE)
        os.pwrite(fd, _SIZES.pack(slots, SLOT_SIZE), len(MAGIC))
        return slots, True

    def _init_writers_lock(self) -> None:
        """Make the header's mutex robust and process-shared (the creator, before anyone else joins)."""
        lib = self._libc
        attr = ctypes.create_string_buffer(64)  # pthread_mutexattr_t is 4 bytes on x86-64
        _check(lib.pthread_mutexattr_init(attr), "pthread_mutexattr_init")
        try:
            _check(lib.pthread_mutexattr_setpshared(attr, _PTHREAD_PROCESS_SHARED), "pthread_mutexattr_setpshared")
            _check(lib.pthread_mutexattr_setrobust(attr, _PTHREAD_MUTEX_ROBUST), "pthread_mutexattr_setrobust")
            _check(lib.pthread_mutex_init(self._mutex, attr), "pthread_mutex_init")
        finally:
            lib.pthread_mutexattr_destroy(attr)

    def _lock_writers(self) -> None:
        """Take the writers' lock; a holder that died leaves it to us, consistent again."""
        rc = self._libc.pthread_mutex_lock(self._mutex)
        if rc == errno.EOWNERDEAD:
            rc = self._libc.pthread_mutex_consistent(self._mutex)
        _check(rc, "rotorbus writers' lock")

    def _unlock_writers(self) -> None:
        _check(self._libc.pthread_mutex_unlock(self._mutex), "rotorbus writers' unlock")

    # ------------------------------------------------------------------ writing
    def append(self, body: bytes) -> None:
        """Publish one frame: ``body`` is SLOT_BODY plus data (at most SLOT_SIZE - 8 bytes)."""
        words, mm = self._words, self._mm
        with self._tx_lock:
            if self.closed:
                raise OSError(errno.EBADF, "ring is closed")
            self._lock_writers()
            try:
                seq = words[_WRITE_WORD]
                off = HEADER_SIZE + (seq % self.slots) * SLOT_SIZE
                words[off >> 3] = _INVALID
                mm[off + 8:off + 8 + len(body)] = body
                words[off >> 3] = seq
                words[_WRITE_WORD] = seq + 1
            finally:
                self._unlock_writers()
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
            del self._mutex, self._futex, self._anchor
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
