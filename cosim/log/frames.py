"""The /can channel: every CAN frame the master's tap sees, stamped with the simulated time."""

from __future__ import annotations

from collections import deque

import can

from cosim.log.writer import RunLog


class FrameLog:
    """Every frame the tap sees, stamped with the simulated time, written to ``/can`` on :meth:`flush`.

    The master flushes while it waits for the controller, so the frames' log writes stay off the
    critical path of a lock-step cycle; write order (and so ``log_time``) never decreases.
    """

    def __init__(self, log: RunLog) -> None:
        self.log = log
        self.t = 0.0  # the simulated time that stamps frames now
        self._queue: deque[tuple[float, can.Message, bool]] = deque()

    def on_frame(self, msg: can.Message, is_rx: bool) -> None:
        self._queue.append((self.t, msg, is_rx))

    def flush(self) -> None:
        """Write the queued frames in order; a frame leaves the queue once written."""
        queue, write = self._queue, self.log.write
        while queue:
            t, msg, is_rx = queue[0]
            write("/can", t, t, msg.arbitration_id, msg.is_extended_id, msg.is_fd, is_rx, msg.dlc, bytes(msg.data))
            queue.popleft()


def attach_log(log: RunLog, tap, reference: tuple, detail: str) -> FrameLog:
    """Write the first chunk (run_started + the /reference message's values) and route every frame of ``tap``
    (a bus with an ``on_frame`` hook, :class:`cosim.run.tapbus.TapBus`) through the log.

    Returns the frame log whose ``t`` stamps the frames; attach it before the controller starts, so its
    first status frame is logged too, and flush it after the last receive.
    """
    frames = FrameLog(log)
    log.started("/events", 0.0, 0.0, "run_started", detail)
    log.write("/reference", 0.0, *reference)
    tap.on_frame = frames.on_frame
    return frames
