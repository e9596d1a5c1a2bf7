"""The master's log order: log_time never decreases in write order, on every way a run can end."""

from __future__ import annotations

import can
import numpy as np
import pytest

from buscontract.messages import Command
from cosim.log.frames import FrameLog
from cosim.run.bus_session import drain
from cosim.run.exchange import BusExchange
from cosim.run.loop import LoopOptions, run_lockstep
from cosim.run.plant_fmu import PlantError, PlantSample


class RecordingLog:
    """Stands in for RunLog: keeps (topic, log_time) in write order."""

    def __init__(self) -> None:
        self.rows: list[tuple[str, float]] = []

    def started(self, topic: str, t: float, *_values) -> None:
        self.rows.append((topic, t))

    def write(self, topic: str, t: float, *_values) -> None:
        self.rows.append((topic, t))

    def write_raw(self, topic: str, t: float, _payload: bytes) -> None:
        self.rows.append((topic, t))


class FailingPlant:
    """A plant whose step ``fail_at`` hits the wall (0 = never)."""

    def __init__(self, fail_at: int) -> None:
        self.k = 0
        self.fail_at = fail_at

    def read(self) -> PlantSample:
        return PlantSample(np.zeros(24))

    def step(self, t: float, dt: float, force) -> PlantSample:
        self.k += 1
        if self.k == self.fail_at:
            raise PlantError("journal 1 reached the bearing wall (contact)")
        return PlantSample(np.zeros(24))

    def contact(self) -> bool:
        return True


class Tap:
    on_frame = None


class EchoLink:
    """Each measurement is answered at once; both frames pass the tap (and so the frame log)."""

    last_status = None

    def __init__(self, tap: Tap, silent_from: int | None = None) -> None:
        self.tap = tap
        self.silent_from = silent_from
        self.sent = 0
        self.answered = 0

    @staticmethod
    def _frame() -> can.Message:
        return can.Message(arbitration_id=0x100, data=bytes(16), is_fd=True, is_extended_id=False)

    def send_measurement(self, m) -> None:
        self.sent += 1
        self.tap.on_frame(self._frame(), False)

    def wait_command(self, index: int, timeout: float) -> Command:
        if self.silent_from is not None and self.sent > self.silent_from:
            raise TimeoutError("no command")
        self.tap.on_frame(self._frame(), True)
        self.answered += 1
        return Command(index, (0.0, 0.0), (False, False), False)


@pytest.mark.parametrize(("fail_at", "silent_from", "end"), [
    (0, None, "completed"), (5, None, "contact"), (0, 3, "controller_failure")])
def test_log_time_never_decreases(fail_at: int, silent_from: int | None, end: str) -> None:
    """Oracle: the MCAP ordering contract (replay reads files in file order), checked on the write sequence."""
    log, tap = RecordingLog(), Tap()
    frames = FrameLog(log)
    tap.on_frame = frames.on_frame
    opts = LoopOptions(sample_rate_hz=1000.0, command_timeout_s=0.001, max_missed=2)
    link = EchoLink(tap, silent_from)
    exchange = BusExchange(link, mode=opts.mode, command_timeout_s=opts.command_timeout_s)
    rec = run_lockstep(FailingPlant(fail_at), exchange, log, speed_rad_s=100.0, duration_s=0.01, opts=opts,
                       frames=frames)
    drain(type("Quiet", (), {"recv": lambda self, timeout: None})(), frames)
    assert rec.end_reason == end
    times = [t for _, t in log.rows]
    assert all(b >= a for a, b in zip(times, times[1:], strict=False)), log.rows
    topics = [topic for topic, _ in log.rows]
    assert topics[-1] == "/events" and topics.count("/plant") == rec.n
    assert topics.count("/can") == link.sent + link.answered > 0  # every frame that crossed the tap, once
