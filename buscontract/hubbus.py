"""``HubBus``: the python-can interface "rotorbus", an embedded software CAN bus.

Every frame sent by one connected bus reaches every other bus on the same channel (and the
sender too with ``receive_own_messages=True``), in order, none lost, CAN FD included —
the semantics of a vcan device, across processes of one user on one machine.
Frames travel through a broadcast hub process over a UNIX socket in a private directory;
the first bus of a channel starts the hub (see :mod:`buscontract.hub`).
"""

from __future__ import annotations

import errno
import os
import select
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import can
from can.bus import CanProtocol
from can.exceptions import CanInitializationError, CanOperationError

from buscontract import paths
from buscontract.framing import (
    FLAG_BRS,
    FLAG_ERROR,
    FLAG_ESI,
    FLAG_EXTENDED,
    FLAG_FD,
    FLAG_REMOTE,
    HEADER,
    HEADER_SIZE,
    HELLO,
    HELLO_MAGIC,
    HELLO_RECEIVE_OWN,
    LENGTH_BASE,
    MAX_DATA,
    WELCOME,
    WELCOME_MAGIC,
)
from buscontract.hub import DEFAULT_GRACE

DEFAULT_CHANNEL = "rotor"
ENV_GRACE = "ROTORBUS_GRACE"
ENV_BUSY_POLL = "ROTORBUS_BUSY_POLL_US"
MAX_BUSY_POLL_US = 100_000.0
_RECV_SIZE = 256 * 1024
_COMPACT_AT = 64 * 1024


def _try_connect(path: Path) -> socket.socket | None:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        sock.connect(os.fspath(path))
    except OSError as exc:
        sock.close()
        if exc.errno in (errno.ENOENT, errno.ECONNREFUSED):
            return None
        raise
    return sock


def _spawn_hub(path: Path, grace: float, timeout: float) -> None:
    """Start a detached hub process for ``path`` and wait until it listens."""
    env = dict(os.environ)
    pkg_parent = str(Path(__file__).resolve().parent.parent)
    env["PYTHONPATH"] = pkg_parent + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH")
                                      else "")
    cmd = [sys.executable, "-m", "buscontract.hub", "--path", os.fspath(path),
           "--grace", repr(grace), "--daemon"]
    try:
        done = subprocess.run(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, env=env, timeout=timeout,
                              start_new_session=True, close_fds=True, check=False)
    except subprocess.TimeoutExpired:
        raise CanInitializationError(f"rotorbus hub for {path} did not start in {timeout} s")\
            from None
    if done.returncode != 0:
        msg = done.stderr.decode(errors="replace").strip()
        raise CanInitializationError(f"rotorbus hub for {path} failed to start: {msg}")


def _recv_exact(sock: socket.socket, n: int, timeout: float) -> bytes:
    sock.settimeout(timeout)
    try:
        out = b""
        while len(out) < n:
            chunk = sock.recv(n - len(out))
            if not chunk:
                raise CanInitializationError("rotorbus hub closed the connection during handshake")
            out += chunk
        return out
    except TimeoutError:
        raise CanInitializationError("rotorbus hub did not answer the handshake") from None
    finally:
        sock.settimeout(None)


def _busy_poll_seconds(value: float | str | None) -> float:
    """Validate ``busy_poll_us`` (argument, config string or environment) and convert to s."""
    source = "busy_poll_us"
    if value is None:
        value = os.environ.get(ENV_BUSY_POLL, "0")
        source = f"${ENV_BUSY_POLL}"
    try:
        us = float(value)
    except ValueError:
        raise CanInitializationError(f"{source} must be a number of microseconds, got {value!r}")\
            from None
    if not 0.0 <= us <= MAX_BUSY_POLL_US:
        raise CanInitializationError(f"{source} must be in [0, {MAX_BUSY_POLL_US:g}] us, got {value}")
    return us * 1e-6


class HubBus(can.BusABC):
    """python-can bus on a rotorbus channel (interface name ``"rotorbus"``).

    :param channel: channel name (1-64 of ``A-Za-z0-9_.-``); it maps to
        ``<dir>/<channel>.sock``.
    :param receive_own_messages: also receive the frames this bus sends (``is_rx`` False).
    :param socket_dir: private socket directory (default ``$ROTORBUS_DIR``, else
        ``$XDG_RUNTIME_DIR/rotorbus``, else ``<tmp>/rotorbus-<uid>``), mode 0700.
    :param hub_grace: seconds a hub started by this bus lingers after its last client
        (default ``$ROTORBUS_GRACE`` or 1.0).
    :param connect_timeout: seconds to wait for the lock, the hub start and the handshake.
    :param busy_poll_us: before sleeping in ``recv``, poll the socket without blocking for up
        to this many microseconds (default ``$ROTORBUS_BUSY_POLL_US`` or 0). A sleeping
        process on a virtual machine takes tens of microseconds to wake up; spinning a little
        trades CPU time for that latency in lock-step loops (the idea of Linux's
        ``SO_BUSY_POLL``, which unix sockets lack). At most 100000.

    Other keyword arguments of python-can configs (``bitrate``, ``fd``, ``data_bitrate``, …)
    are accepted and ignored: the software bus has no bit timing and always carries CAN FD.
    """

    def __init__(
        self,
        channel: str | int = DEFAULT_CHANNEL,
        can_filters: can.typechecking.CanFilters | None = None,
        receive_own_messages: bool = False,
        socket_dir: str | os.PathLike[str] | None = None,
        hub_grace: float | None = None,
        connect_timeout: float = 10.0,
        busy_poll_us: float | str | None = None,
        **kwargs: Any,
    ) -> None:
        self.channel = str(channel) if channel is not None else DEFAULT_CHANNEL
        try:
            self.socket_path = paths.socket_path(self.channel, socket_dir)
        except (ValueError, PermissionError) as exc:
            raise CanInitializationError(str(exc)) from None
        if hub_grace is None:
            try:
                hub_grace = float(os.environ.get(ENV_GRACE, DEFAULT_GRACE))
            except ValueError:
                raise CanInitializationError(
                    f"${ENV_GRACE} must be a number of seconds, got {os.environ[ENV_GRACE]!r}"
                ) from None
        if not 0.0 <= hub_grace <= 3600.0:
            raise CanInitializationError(f"hub_grace must be in [0, 3600] s, got {hub_grace}")
        self.busy_poll_s = _busy_poll_seconds(busy_poll_us)
        self.receive_own_messages = bool(receive_own_messages)
        self.channel_info = f"rotorbus channel '{self.channel}' ({self.socket_path})"
        self._can_protocol = CanProtocol.CAN_FD
        sock, self.client_id, self.hub_pid = self._connect(hub_grace, connect_timeout)
        self._sock = sock
        self._fd = sock.fileno()
        self._rlist = [self._fd]
        self._poll = select.poll()
        self._poll.register(self._fd, select.POLLIN | select.POLLPRI)
        self._buf = bytearray()
        self._pos = 0
        super().__init__(self.channel, can_filters=can_filters, **kwargs)

    def _connect(self, grace: float, timeout: float) -> tuple[socket.socket, int, int]:
        path = self.socket_path
        try:
            with paths.dir_lock(path.parent, timeout):
                sock = _try_connect(path)
                if sock is None:
                    _spawn_hub(path, grace, timeout)
                    sock = _try_connect(path)
                    if sock is None:
                        raise CanInitializationError(f"rotorbus hub for {path} is not reachable")
                try:
                    flags = HELLO_RECEIVE_OWN if self.receive_own_messages else 0
                    sock.sendall(HELLO.pack(HELLO_MAGIC, flags))
                    magic, cid, hub_pid = WELCOME.unpack(_recv_exact(sock, WELCOME.size, timeout))
                except BaseException:
                    sock.close()
                    raise
        except (TimeoutError, OSError) as exc:
            raise CanInitializationError(f"cannot open rotorbus channel {self.channel}: {exc}")\
                from exc
        if magic != WELCOME_MAGIC:
            sock.close()
            raise CanInitializationError(f"{path} is not a rotorbus hub")
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        return sock, cid, hub_pid

    # ------------------------------------------------------------------ transmit
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Broadcast ``msg`` to the other buses on the channel (timestamped now)."""
        data = msg.data
        n = len(data)
        is_fd = msg.is_fd
        if n > 8 and (not is_fd or n > MAX_DATA):
            raise CanOperationError(
                f"{'CAN FD' if is_fd else 'classic CAN'} frame cannot carry {n} data bytes"
            )
        aid = msg.arbitration_id
        if aid < 0 or aid > (0x1FFFFFFF if msg.is_extended_id else 0x7FF):
            raise CanOperationError(f"arbitration id 0x{aid:X} out of range")
        flags = (
            (FLAG_EXTENDED if msg.is_extended_id else 0)
            | (FLAG_REMOTE if msg.is_remote_frame else 0)
            | (FLAG_ERROR if msg.is_error_frame else 0)
            | (FLAG_FD if is_fd else 0)
            | (FLAG_BRS if msg.bitrate_switch else 0)
            | (FLAG_ESI if msg.error_state_indicator else 0)
        )
        record = HEADER.pack(LENGTH_BASE + n, time.time(), aid, self.client_id, flags,
                             msg.dlc & 0xFF) + data
        try:
            if timeout is None:
                self._sock.sendall(record)
            else:
                self._sock.settimeout(max(timeout, 0.0))
                try:
                    self._sock.sendall(record)
                finally:
                    self._sock.settimeout(None)
        except TimeoutError:
            raise CanOperationError("rotorbus send timed out (hub not reading)") from None
        except OSError as exc:
            raise CanOperationError(f"rotorbus send failed: {exc}") from exc

    # ------------------------------------------------------------------ receive
    def _take(self) -> can.Message | None:
        buf = self._buf
        pos = self._pos
        size = len(buf)
        if size - pos < HEADER_SIZE:
            return None
        end = pos + 2 + (buf[pos] | (buf[pos + 1] << 8))
        if end > size:
            return None
        _, ts, aid, src, flags, dlc = HEADER.unpack_from(buf, pos)
        data = buf[pos + HEADER_SIZE:end]
        if end == size:
            buf.clear()
            self._pos = 0
        elif end > _COMPACT_AT:
            del buf[:end]
            self._pos = 0
        else:
            self._pos = end
        return can.Message(
            timestamp=ts,
            arbitration_id=aid,
            is_extended_id=bool(flags & FLAG_EXTENDED),
            is_remote_frame=bool(flags & FLAG_REMOTE),
            is_error_frame=bool(flags & FLAG_ERROR),
            is_fd=bool(flags & FLAG_FD),
            bitrate_switch=bool(flags & FLAG_BRS),
            error_state_indicator=bool(flags & FLAG_ESI),
            dlc=dlc,
            data=data,
            channel=self.channel,
            is_rx=src != self.client_id,
        )

    def _wait(self, timeout: float | None) -> bool:
        """Wait until the socket is readable; select() keeps sub-millisecond timeouts."""
        if self._fd < 1024:
            return bool(select.select(self._rlist, (), (), timeout)[0])
        return bool(self._poll.poll(None if timeout is None else timeout * 1000.0))

    def _read_some(self, flags: int = 0) -> can.Message | None:
        """One ``recv`` from the hub into the buffer; the first whole frame now buffered, or None.

        With ``MSG_DONTWAIT`` an empty socket raises BlockingIOError (the caller's to handle).
        """
        try:
            chunk = self._sock.recv(_RECV_SIZE, flags)
        except (BlockingIOError, InterruptedError):
            raise
        except OSError as exc:
            raise CanOperationError(f"rotorbus receive failed: {exc}") from exc
        if not chunk:
            raise CanOperationError(f"rotorbus hub of channel {self.channel} went away")
        self._buf += chunk
        return self._take()

    def _busy_poll(self, duration_s: float) -> can.Message | None:
        """Spin on non-blocking receives for up to ``duration_s``; the first whole frame or None."""
        end = time.perf_counter() + duration_s
        while True:
            try:
                msg = self._read_some(socket.MSG_DONTWAIT)
            except (BlockingIOError, InterruptedError):
                if time.perf_counter() >= end:
                    return None
                os.sched_yield()  # let a runnable peer (the hub, the other end) have this CPU first
                continue
            if msg is not None:
                return msg

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        msg = self._take()
        if msg is not None:
            return msg, False
        deadline = None if timeout is None else time.monotonic() + timeout
        if self.busy_poll_s > 0.0 and (timeout is None or timeout > 0.0):
            msg = self._busy_poll(self.busy_poll_s if timeout is None else min(timeout, self.busy_poll_s))
            if msg is not None:
                return msg, False
        wait = None if deadline is None else max(deadline - time.monotonic(), 0.0)  # the spin counts
        while True:
            if not self._wait(wait):
                return None, False
            try:
                msg = self._read_some()
            except InterruptedError:
                msg = None
            if msg is not None:
                return msg, False
            if deadline is not None:
                wait = max(deadline - time.monotonic(), 0.0)

    # ------------------------------------------------------------------ misc
    def flush_tx_buffer(self) -> None:
        """Nothing to flush: ``send`` hands each frame to the kernel immediately."""

    def shutdown(self) -> None:
        """Disconnect from the hub (the hub exits after its grace period if last)."""
        if self._is_shutdown:
            return
        super().shutdown()
        sock = getattr(self, "_sock", None)
        if sock is not None:
            sock.close()

    @staticmethod
    def _detect_available_configs() -> Sequence[can.typechecking.AutoDetectedConfig]:
        """Channels with a hub socket in the default private directory."""
        try:
            d = paths.private_dir()
        except OSError:
            return []
        return [
            {"interface": "rotorbus", "channel": p.stem}  # type: ignore[typeddict-item]
            for p in sorted(d.glob("*.sock"))
        ]
