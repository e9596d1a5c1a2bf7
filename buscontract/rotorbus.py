"""``RotorBus``: the python-can interface "rotorbus", an embedded software CAN bus without a hub.

Every frame sent by one bus reaches every other bus on the same channel (and the sender too
with ``receive_own_messages=True``), in one order for all, CAN FD included: the semantics of
a vcan device, across processes of one user on one machine. The buses of a channel share a
memory-mapped ring (:mod:`buscontract.ring`); no process serves the channel, so nothing
outlives its users and a crash leaves nothing to clean up.

Unlike vcan, which drops the newest frame when a socket's receive queue is full, a reader
more than a ring (65,536 frames) behind loses the oldest frames; the loss is never silent:
``frames_lost`` counts them and ``recv`` returns a CAN error frame (controller problem, RX
overflow, as SocketCAN reports a controller's overflow) in their place.

Two implementations of the data path share the ring format (:mod:`buscontract.fastpath`): the
compiled one (``frame_path == "compiled"``, when ``buscontract._fastpath`` is built) and the pure-Python
one (:class:`buscontract.ring.Ring`, the oracle). A compiled bus also carries raw frames without
python-can ``Message`` objects: :meth:`RotorBus.send_frame` and :meth:`RotorBus.recv_frame`.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Sequence
from typing import Any

import can
from can.bus import CanProtocol
from can.exceptions import CanInitializationError, CanOperationError

from buscontract import fastpath, paths, realtime, ring

DEFAULT_CHANNEL = "rotor"
ENV_BUSY_POLL = "ROTORBUS_BUSY_POLL_US"
ENV_SPIN_DUTY = "ROTORBUS_SPIN_DUTY"
MAX_BUSY_POLL_US = 100_000.0
_MAX_SLEEP_S = 1.0  # a sleeping reader re-checks the ring at least this often
_SPIN_WINDOW_S = 0.01  # the spin duty cycle is kept over windows of 10 ms (as in buscontract/fast/port.c)

FLAG_EXTENDED = 0x01
FLAG_REMOTE = 0x02
FLAG_ERROR = 0x04
FLAG_FD = 0x08
FLAG_BRS = 0x10
FLAG_ESI = 0x20
# SocketCAN error frame for "controller problem: RX buffer overflow" (linux/can/error.h)
CAN_ERR_CRTL = 0x00000004
CAN_ERR_CRTL_RX_OVERFLOW = 0x01

log = logging.getLogger("can.rotorbus")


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


def _spin_duty(value: float | str | None) -> float | None:
    """``spin_duty`` (argument, config string or ``$ROTORBUS_SPIN_DUTY``) as a number, None if not given."""
    source = "spin_duty"
    if value is None:
        value = os.environ.get(ENV_SPIN_DUTY)
        source = f"${ENV_SPIN_DUTY}"
        if value is None:
            return None
    try:
        return float(value)
    except ValueError:
        raise CanInitializationError(f"{source} must be a fraction in [0, 1], got {value!r}") from None


class RotorBus(can.BusABC):
    """python-can bus on a rotorbus channel (interface name ``"rotorbus"``).

    :param channel: channel name (1-64 of ``A-Za-z0-9_.-``); it maps to ``<dir>/<channel>.ring``.
        Received messages carry the channel as given.
    :param receive_own_messages: also receive the frames this bus sends (``is_rx`` False).
    :param socket_dir: private bus directory (default ``$ROTORBUS_DIR``, else
        ``$XDG_RUNTIME_DIR/rotorbus``, else ``/dev/shm/rotorbus-<uid>``, else
        ``<tmp>/rotorbus-<uid>``), mode 0700.
    :param connect_timeout: seconds to wait for the directory lock when attaching.
    :param ring_slots: frames the ring holds if this bus creates the channel (default 65536,
        at least 16); a bus joining a channel uses the ring as its creator sized it.
    :param busy_poll_us: before sleeping in ``recv``, watch the ring for up to this many
        microseconds (default ``$ROTORBUS_BUSY_POLL_US`` or 0). Waking a sleeping process
        on a virtual machine takes tens of microseconds; spinning trades CPU time for that
        latency in lock-step loops, and only pays when every spinning process has a CPU of
        its own (see :func:`buscontract.affinity.busy_poll_budget_us`). At most 100000. Under a
        real-time policy (SCHED_FIFO/RR at the time the bus opens) it is clamped, see
        :func:`buscontract.realtime.spin_policy`.
    :param spin_duty: the share of every 10 ms that spins may take, in [0, 1] (below 1 under a real-time
        policy); given, it replaces the real-time clamp (``$ROTORBUS_SPIN_DUTY``; default: none under a
        normal policy, :data:`buscontract.realtime.FIFO_SPIN_DUTY` with the per-wait cap under a real-time one).
    :param frame_path: ``"compiled"``, ``"python"`` or ``"auto"`` (default ``$ROTORBUS_FRAME_PATH``,
        else auto: compiled when the extension is built); the path taken is ``self.frame_path``.

    Other keyword arguments of python-can configs (``bitrate``, ``fd``, ``data_bitrate``, …)
    are accepted and ignored: the software bus has no bit timing and always carries CAN FD.
    """

    def __init__(
        self,
        channel: str | int = DEFAULT_CHANNEL,
        can_filters: can.typechecking.CanFilters | None = None,
        receive_own_messages: bool = False,
        socket_dir: str | os.PathLike[str] | None = None,
        connect_timeout: float = 10.0,
        busy_poll_us: float | str | None = None,
        ring_slots: int = ring.DEFAULT_SLOTS,
        frame_path: str | None = None,
        spin_duty: float | str | None = None,
        **kwargs: Any,
    ) -> None:
        given = channel if channel is not None else DEFAULT_CHANNEL
        name = str(given)
        try:
            self.ring_path = ring.ring_path(name, socket_dir)
        except (ValueError, PermissionError) as exc:
            raise CanInitializationError(str(exc)) from None
        self._port = None
        self._window = [0.0, 0.0]  # start [s] and time spun in the current spin duty window
        try:
            self._busy_poll_s, self.spin_duty = realtime.spin_policy(_busy_poll_seconds(busy_poll_us),
                                                                     _spin_duty(spin_duty))
        except ValueError as exc:
            raise CanInitializationError(str(exc)) from None
        self._clamped = self.spin_duty < 1.0 and spin_duty is None and ENV_SPIN_DUTY not in os.environ
        try:
            self.frame_path, self.frame_path_reason = fastpath.choose(frame_path)
        except ValueError as exc:
            raise CanInitializationError(str(exc)) from None
        if not ring.MIN_SLOTS <= int(ring_slots) <= ring.MAX_SLOTS:
            raise CanInitializationError(
                f"ring_slots must be in [{ring.MIN_SLOTS}, {ring.MAX_SLOTS}], got {ring_slots}")
        self.receive_own_messages = bool(receive_own_messages)
        self.channel = given
        self.channel_info = f"rotorbus channel '{name}' ({self.ring_path})"
        self._can_protocol = CanProtocol.CAN_FD
        self._held: can.Message | None = None
        try:
            self._ring = ring.Ring(self.ring_path, int(ring_slots), lock_timeout=connect_timeout,
                                   counted_reader=self.frame_path == fastpath.COMPILED)
        except (TimeoutError, OSError) as exc:
            raise CanInitializationError(f"cannot open rotorbus channel {name}: {exc}") from exc
        self.bus_id = int.from_bytes(os.urandom(8), "little") or 1
        if self.frame_path == fastpath.COMPILED:
            try:
                self._port = fastpath.open_port(self._ring, self.bus_id, self.receive_own_messages, given,
                                                CanOperationError, self._on_lost, self._busy_poll_s,
                                                self.spin_duty)
            except (OSError, ValueError, TypeError) as exc:
                self._ring.close()
                raise CanInitializationError(f"cannot open rotorbus channel {name}: {exc}") from exc
            # the methods below, without a Python frame in between (the class keeps them for the Python path)
            self.send_frame = self._port.send_frame
            self.recv_frame = self._port.recv_frame
        super().__init__(given, can_filters=can_filters, **kwargs)

    @property
    def busy_poll_s(self) -> float:
        """How long ``recv`` watches the ring before it sleeps [s]."""
        return self._busy_poll_s

    @busy_poll_s.setter
    def busy_poll_s(self, seconds: float) -> None:
        self._busy_poll_s = _busy_poll_seconds(seconds * 1e6)
        if self._clamped:  # opened under a real-time policy, no duty of its own
            self._busy_poll_s = min(self._busy_poll_s, realtime.FIFO_SPIN_CAP_US * 1e-6)
        if self._port is not None:
            self._port.busy_poll_us = self._busy_poll_s * 1e6

    @property
    def frames_lost(self) -> int:
        """Frames this bus lost by falling a whole ring behind (each loss was reported by an error frame)."""
        return self._port.lost if self._port is not None else self._ring.lost

    # ------------------------------------------------------------------ raw frames (compiled path)
    @property
    def frames_native(self) -> bool:
        """True when this bus carries raw frames (:meth:`send_frame`, :meth:`recv_frame`)."""
        return self._port is not None

    @property
    def frame_port(self):  # noqa: ANN201 - buscontract._fastpath.Port, or None
        """The compiled ring port (None on the Python path); what a fused endpoint link calls."""
        return self._port

    def send_frame(self, frame) -> None:  # noqa: ANN001 - buscontract.fastpath.Frame
        """Put a :class:`buscontract.fastpath.Frame` on the channel (compiled path only)."""
        self._need_port().send_frame(frame)

    def recv_frame(self, timeout: float | None = None, *, deadline: float | None = None):  # noqa: ANN201
        """The next frame as a :class:`buscontract.fastpath.Frame`, or None after ``timeout`` s or at the
        ``deadline`` (a ``time.monotonic()`` value), whichever comes first. Busy-polls like :meth:`recv`;
        software filters do not apply (compiled path only)."""
        return self._need_port().recv_frame(timeout, deadline=deadline)

    def _need_port(self):  # noqa: ANN202
        if self._port is None:
            raise CanOperationError(f"rotorbus raw frames need the compiled path; this bus is on the Python "
                                    f"path ({self.frame_path_reason})")
        return self._port

    def _on_lost(self, count: int) -> None:
        log.warning("rotorbus channel %s: %d frames lost (this reader fell a whole ring behind; "
                    "%d lost in total)", self.channel, count, self.frames_lost)

    # ------------------------------------------------------------------ transmit
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Put ``msg`` on the channel for every other bus (timestamped now); never blocks."""
        if self._is_shutdown:
            raise CanOperationError("rotorbus send on a bus that was shut down")
        data = bytes(msg.data) if msg.data is not None else b""
        n = len(data)
        is_fd = msg.is_fd
        if n > 8 and (not is_fd or n > ring.MAX_DATA):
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
        if self._port is not None:
            self._port.append(aid, flags, msg.dlc & 0xFF, data)
            return
        body = ring.SLOT_BODY.pack(time.time(), self.bus_id, aid, flags, msg.dlc & 0xFF, n) + data
        try:
            self._ring.append(body)
        except (OSError, ValueError) as exc:
            raise CanOperationError(f"rotorbus send failed: {exc}") from exc

    # ------------------------------------------------------------------ receive
    def _take(self) -> can.Message | None:
        """The next frame for this bus from the ring, or None when there is none yet."""
        held = self._held
        if held is not None:  # the frame that followed a loss, after its error frame
            self._held = None
            return held
        rg = self._ring
        while True:
            lost_before = rg.lost
            raw = rg.take()
            if raw is None:
                return None
            msg = self._message(raw)
            if rg.lost != lost_before:
                self._held = msg
                return self._overflow(rg.lost - lost_before)
            if msg is not None:
                return msg

    def _message(self, raw: bytes) -> can.Message | None:
        """The message in one slot, or None for this bus's own frame when it does not receive those."""
        ts, src, aid, flags, dlc, n = ring.SLOT_BODY.unpack_from(raw)
        own = src == self.bus_id
        if own and not self.receive_own_messages:
            return None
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
            data=raw[ring.SLOT_BODY.size:ring.SLOT_BODY.size + n],
            channel=self.channel,
            is_rx=not own,
            check=False,
        )

    def _overflow(self, count: int) -> can.Message:
        """Report ``count`` frames lost to overrun as an RX-overflow error frame."""
        self._on_lost(count)
        return can.Message(timestamp=time.time(), arbitration_id=CAN_ERR_CRTL, is_error_frame=True,
                           is_extended_id=False, dlc=8,
                           data=bytes([0, CAN_ERR_CRTL_RX_OVERFLOW, 0, 0, 0, 0, 0, 0]),
                           channel=self.channel, is_rx=True)

    def _spin(self, duration_s: float) -> bool:
        """Watch the ring without sleeping for up to ``duration_s`` (within the spin duty cycle, see
        :func:`buscontract.realtime.spin_policy`); True once a frame is pending."""
        rg = self._ring
        start = time.perf_counter()
        if self.spin_duty < 1.0:
            if start - self._window[0] >= _SPIN_WINDOW_S:
                self._window = [start, 0.0]
            duration_s = min(duration_s, max(self.spin_duty * _SPIN_WINDOW_S - self._window[1], 0.0))
        end = start + duration_s
        try:
            while not rg.pending():
                if time.perf_counter() >= end:
                    return False
                os.sched_yield()  # a runnable peer on this CPU goes first
            return True
        finally:
            self._window[1] += time.perf_counter() - start

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._is_shutdown:
            raise CanOperationError("rotorbus recv on a bus that was shut down")
        if self._port is not None:
            frame = self._port.recv_frame(timeout)
            return (None if frame is None else frame.to_message()), False
        try:
            return self._receive(timeout)
        except OSError as exc:  # the bus was shut down by another thread meanwhile
            raise CanOperationError(f"rotorbus receive failed: {exc}") from exc

    def _receive(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        msg = self._take()
        if msg is not None:
            return msg, False
        deadline = None if timeout is None else time.monotonic() + timeout
        if self.busy_poll_s > 0.0 and (timeout is None or timeout > 0.0) \
                and self._spin(self.busy_poll_s if timeout is None else min(timeout, self.busy_poll_s)):
            msg = self._take()
            if msg is not None:
                return msg, False
        while True:
            left = _MAX_SLEEP_S if deadline is None else min(deadline - time.monotonic(), _MAX_SLEEP_S)
            if left <= 0.0:
                return None, False
            self._ring.wait(left)
            if self._is_shutdown:
                raise CanOperationError("rotorbus bus was shut down while receiving")
            msg = self._take()
            if msg is not None:
                return msg, False

    # ------------------------------------------------------------------ misc
    def flush_tx_buffer(self) -> None:
        """Nothing to flush: ``send`` puts each frame on the channel immediately."""

    def shutdown(self) -> None:
        """Detach from the channel (the last bus removes the ring file)."""
        if self._is_shutdown:
            return
        super().shutdown()
        port = getattr(self, "_port", None)
        if port is not None:
            port.close()  # drops its view of the mapping first
        rg = getattr(self, "_ring", None)
        if rg is not None:
            rg.close()

    @staticmethod
    def _detect_available_configs() -> Sequence[can.typechecking.AutoDetectedConfig]:
        """Channels with at least one bus attached in the default private directory."""
        try:
            channels = ring.live_channels(paths.private_dir())
        except OSError:
            return []
        return [{"interface": "rotorbus", "channel": c}  # type: ignore[typeddict-item]
                for c in channels]
