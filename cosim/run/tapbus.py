"""A bus wrapper for the master: records every raw frame and injects seeded faults.

It wraps any python-can bus (the embedded ``rotorbus`` or SocketCAN) and is what the master hands to
``PlantLink``. Faults are drawn from one seeded generator, so a fault run is reproducible:
- ``drop``: the frame is never sent (TX) or is discarded on arrival (RX);
- ``duplicate``: the frame is sent twice (the receiver's counter check must catch it);
- ``corrupt``: one data byte is flipped (the receiver's E2E CRC check must catch it);
- ``delay``: the frame is held back ``delay_s`` before sending.

Raw frames (``send_frame``/``recv_frame``, the compiled path of :mod:`buscontract.fastpath`) pass through
the same faults and the same ``on_frame`` as python-can Messages; ``frame_port`` is None so that no
endpoint reaches the ring past the tap.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import can
import numpy as np


@dataclass(frozen=True)
class FaultPlan:
    """Per-frame probabilities of each fault, applied to frames in both directions."""

    drop: float = 0.0
    duplicate: float = 0.0
    corrupt: float = 0.0
    delay: float = 0.0
    delay_s: float = 0.002
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("drop", "duplicate", "corrupt", "delay"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"fault probability {name} = {p!r} must be in [0, 1]")
        if not 0.0 <= self.delay_s <= 1.0:
            raise ValueError(f"fault delay_s = {self.delay_s!r} must be in [0, 1] s")

    @property
    def active(self) -> bool:
        return any((self.drop, self.duplicate, self.corrupt, self.delay))


@dataclass
class FaultCounts:
    dropped: int = 0
    duplicated: int = 0
    corrupted: int = 0
    delayed: int = 0
    by_direction: dict[str, int] = field(default_factory=lambda: {"tx": 0, "rx": 0})

    def to_dict(self) -> dict:
        return {"dropped": self.dropped, "duplicated": self.duplicated, "corrupted": self.corrupted,
                "delayed": self.delayed, **{f"faults_{k}": v for k, v in self.by_direction.items()}}


class TapBus:
    """Delegates send/recv to ``bus``; calls ``on_frame(msg, is_rx)`` for every frame that crossed the wire."""

    frame_port = None  # every frame goes through this tap: an endpoint never calls the ring behind it

    def __init__(self, bus: can.BusABC, on_frame: Callable[[can.Message, bool], None],
                 faults: FaultPlan | None = None, sleep: Callable[[float], None] | None = None):
        import time

        self.bus = bus
        self.on_frame = on_frame
        self.faults = faults or FaultPlan()
        self.counts = FaultCounts()
        self._rng = np.random.default_rng(self.faults.seed)
        self._sleep = sleep or time.sleep
        self.frames_tx = 0
        self.frames_rx = 0

    def _draw(self, p: float) -> bool:
        return p > 0.0 and self._rng.random() < p

    @property
    def frames_native(self) -> bool:
        """True when the wrapped bus carries raw frames (``send_frame``/``recv_frame``)."""
        return bool(getattr(self.bus, "frames_native", False))

    def _corrupt(self, msg: can.Message) -> can.Message:
        data = bytearray(msg.data)
        if data:
            i = int(self._rng.integers(len(data)))
            data[i] ^= 1 << int(self._rng.integers(8))
        if not isinstance(msg, can.Message):  # a raw frame
            return msg.with_data(bytes(data))
        return can.Message(arbitration_id=msg.arbitration_id, data=bytes(data), is_extended_id=msg.is_extended_id,
                           is_fd=msg.is_fd, bitrate_switch=msg.bitrate_switch, timestamp=msg.timestamp)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._transmit(msg, lambda m: self.bus.send(m, timeout))

    def send_frame(self, frame) -> None:
        self._transmit(frame, self.bus.send_frame)

    def _transmit(self, msg, send: Callable) -> None:
        f = self.faults
        if f.active:
            if self._draw(f.drop):
                self.counts.dropped += 1
                self.counts.by_direction["tx"] += 1
                return
            if self._draw(f.corrupt):
                msg = self._corrupt(msg)
                self.counts.corrupted += 1
                self.counts.by_direction["tx"] += 1
            if self._draw(f.delay):
                self.counts.delayed += 1
                self.counts.by_direction["tx"] += 1
                self._sleep(f.delay_s)
            copies = 2 if self._draw(f.duplicate) else 1
            if copies == 2:
                self.counts.duplicated += 1
                self.counts.by_direction["tx"] += 1
        else:
            copies = 1
        for _ in range(copies):
            send(msg)
            self.frames_tx += 1
            self.on_frame(msg, False)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self._arrived(self.bus.recv(timeout))

    def recv_frame(self, timeout: float | None = None):
        return self._arrived(self.bus.recv_frame(timeout))

    def _arrived(self, msg):
        if msg is None:
            return None
        f = self.faults
        if f.active:
            if self._draw(f.drop):
                self.counts.dropped += 1
                self.counts.by_direction["rx"] += 1
                return None
            if self._draw(f.corrupt):
                msg = self._corrupt(msg)
                self.counts.corrupted += 1
                self.counts.by_direction["rx"] += 1
        self.frames_rx += 1
        self.on_frame(msg, True)
        return msg

    def shutdown(self) -> None:
        self.bus.shutdown()

    def __getattr__(self, name: str):
        return getattr(self.bus, name)
