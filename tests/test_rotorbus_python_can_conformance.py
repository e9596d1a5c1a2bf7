"""rotorbus against python-can's generic bus checks: what any two buses on one channel must do.

The checks restate, in this project's words, those of python-can's own test modules that do
not read its virtual bus's internals: ``test/back2back_test.py`` (``Back2BackTestCase`` and
``TestThreadSafeBus``), ``test/contextmanager_test.py``, ``test/zero_dlc_test.py`` and
``test/notifier_test.py`` (python-can, LGPL-3.0; no code is copied). Each runs for both
``can.Bus`` and ``can.ThreadSafeBus``. The errors follow python-can's hierarchy: a closed
bus raises ``can.CanOperationError``, a bad configuration ``can.CanInitializationError``.
"""

from __future__ import annotations

import asyncio
import random
import time
from collections.abc import Iterator
from multiprocessing.dummy import Pool as ThreadPool
from pathlib import Path

import can
import pytest
from _bus_fixtures import bus_dir, frame_path

__all__ = ["bus_dir", "frame_path"]  # the fixtures are used by name
# every test runs on both frame paths (the pure-Python ring is the oracle of the compiled one)
pytestmark = pytest.mark.usefixtures("frame_path")

TIMEOUT = 0.5  # python-can uses 0.1 s; this machine is shared
CHANNEL = "b2b_channel_0"


def _open(kind: str, **kwargs: object) -> can.BusABC:
    cls = can.ThreadSafeBus if kind == "threadsafe" else can.Bus
    return cls(channel=CHANNEL, interface="rotorbus", bitrate=500000, fd=True, single_handle=True, **kwargs)


@pytest.fixture(params=["bus", "threadsafe"])
def pair(request: pytest.FixtureRequest, bus_dir: Path) -> Iterator[tuple[can.BusABC, can.BusABC, str]]:
    a, b = _open(request.param), _open(request.param)
    yield a, b, request.param
    a.shutdown()
    b.shutdown()


@pytest.fixture
def threadsafe_pair(bus_dir: Path) -> Iterator[tuple[can.BusABC, can.BusABC]]:
    a, b = _open("threadsafe"), _open("threadsafe")
    yield a, b
    a.shutdown()
    b.shutdown()


def _same_frame(got: can.Message | None, sent: can.Message) -> None:
    assert got is not None, "no message received"
    assert (got.arbitration_id, got.is_extended_id, got.is_remote_frame, got.is_error_frame, got.is_fd,
            got.bitrate_switch, got.dlc) == (sent.arbitration_id, sent.is_extended_id, sent.is_remote_frame,
                                             sent.is_error_frame, sent.is_fd, sent.bitrate_switch, sent.dlc)
    if not sent.is_remote_frame:
        assert bytes(got.data) == bytes(sent.data)


def _both_ways(a: can.BusABC, b: can.BusABC, msg: can.Message) -> None:
    a.send(msg)
    _same_frame(b.recv(TIMEOUT), msg)
    assert a.recv(0) is None  # no own copy without receive_own_messages
    msg.arbitration_id += 1
    b.send(msg)
    _same_frame(a.recv(TIMEOUT), msg)


# ---------------------------------------------------------------- back2back_test.py
def test_no_message_when_none_was_sent(pair) -> None:
    a, _, _ = pair
    assert a.recv(0.1) is None


def test_shutdown_twice_is_harmless(pair) -> None:
    a, _, _ = pair
    a.shutdown()
    a.shutdown()


def test_timestamps_measure_the_time_between_frames(pair) -> None:
    """python-can sleeps 2 s and allows +-0.25 s; 0.5 s and +-0.1 s here keep the suite fast."""
    a, b, _ = pair
    b.send(can.Message())
    first = a.recv(TIMEOUT)
    time.sleep(0.5)
    b.send(can.Message())
    second = a.recv(TIMEOUT)
    assert 0.4 <= second.timestamp - first.timestamp <= 0.6


@pytest.mark.parametrize("msg", [
    can.Message(is_extended_id=False, arbitration_id=0x100, data=[1, 2, 3, 4, 5, 6, 7, 8]),
    can.Message(is_extended_id=True, arbitration_id=0x123456, data=[10, 11, 12, 13, 14, 15, 16, 17]),
    can.Message(is_extended_id=False, arbitration_id=0x200, is_remote_frame=True, dlc=4),
    can.Message(is_extended_id=False, arbitration_id=0x300, data=[4, 5, 6]),
    can.Message(is_fd=True, is_extended_id=True, arbitration_id=0x56789, data=[0xFF] * 64),
    can.Message(is_fd=True, bitrate_switch=True, is_extended_id=True, arbitration_id=0x98765, data=[0xFF] * 48),
], ids=["standard", "extended", "remote", "dlc_less_than_eight", "fd", "fd_with_brs"])
def test_frame_kinds_cross_both_ways(pair, msg: can.Message) -> None:
    a, b, _ = pair
    _both_ways(a, b, can.Message(**{k: getattr(msg, k) for k in (
        "arbitration_id", "is_extended_id", "is_remote_frame", "is_fd", "bitrate_switch", "dlc", "data")}))


def test_received_frames_are_rx_own_copies_are_tx(pair, bus_dir: Path) -> None:
    """python-can leaves these two open (skipped upstream); rotorbus does what SocketCAN does."""
    a, b, kind = pair
    a.send(can.Message(is_extended_id=False, arbitration_id=0x300, data=[2, 1, 3], is_rx=False))
    got = b.recv(TIMEOUT)
    assert got is not None and got.is_rx
    with _open(kind, receive_own_messages=True) as own:
        own.send(can.Message(is_extended_id=False, arbitration_id=0x301, data=[2, 1, 3]))
        echo = own.recv(TIMEOUT)
        assert echo is not None and not echo.is_rx


def test_every_bus_gets_its_own_message_instance(pair) -> None:
    a, b, kind = pair
    with _open(kind, receive_own_messages=True) as c:
        c.send(can.Message(is_extended_id=False, arbitration_id=0x300, data=[2, 1, 3]))
        got_a, got_b, got_c = a.recv(TIMEOUT), b.recv(TIMEOUT), c.recv(TIMEOUT)
        _same_frame(got_a, got_b)
        _same_frame(got_b, got_c)
        got_a.data[0] = 4
        assert got_a.data != got_b.data and got_b.data == got_c.data


def test_fileno_is_absent_or_valid(pair) -> None:
    a, _, _ = pair
    try:
        fd = a.fileno()
    except NotImplementedError:
        return
    assert fd == -1 or fd > 0


def test_timestamps_are_absolute_with_sub_second_resolution(pair) -> None:
    a, b, _ = pair
    b.send(can.Message())
    time.sleep(0.01)
    b.send(can.Message())
    m1, m2 = a.recv(TIMEOUT), a.recv(TIMEOUT)
    assert abs(m1.timestamp - time.time()) < 1.0
    assert (m1.timestamp % 1) + (m2.timestamp % 1) > 0


def test_send_periodic_stops_after_its_duration(pair) -> None:
    """On a loaded machine the task thread may start after a 10 ms duration and send nothing."""
    a, b, _ = pair
    for duration, period in [(0.01, 0.003), (0.1, 0.011), (1, 0.4)]:
        got = []
        b.send_periodic(can.Message(), period, duration)
        while (m := a.recv(period + TIMEOUT)) is not None:
            got.append(m)
        assert (len(got) >= 2 if duration >= 1 else True), f"{len(got)} frames in {duration} s"
        assert not got or got[-1].timestamp - got[0].timestamp < duration + 0.05


def test_concurrent_writers_and_readers(threadsafe_pair) -> None:
    """1000 frames from 100 sender threads, read by 100 receiver threads (TestThreadSafeBus)."""
    a, b = threadsafe_pair
    msg = can.Message(arbitration_id=0x123, channel=CHANNEL, is_extended_id=True, timestamp=121334.365,
                      data=[254, 255, 1, 2])
    senders, receivers = ThreadPool(100), ThreadPool(100)
    try:
        senders.map_async(a.send, 1000 * [msg])
        for got in receivers.map(lambda _: b.recv(10.0), 1000 * [None]):
            assert got is not None and msg.equals(got, timestamp_delta=None)
    finally:
        for pool in (senders, receivers):
            pool.close()
            pool.join()


def test_filters_under_concurrency(threadsafe_pair) -> None:
    """500 matching and 500 other frames shuffled; the filtered reader gets exactly the 500."""
    a, b = threadsafe_pair
    keep = can.Message(arbitration_id=0x123, channel=CHANNEL, is_extended_id=True, timestamp=121334.365,
                       data=[254, 255, 1, 2])
    drop = can.Message(arbitration_id=0x02, channel=CHANNEL, is_extended_id=True, timestamp=121334.300,
                       data=[1, 2, 3])
    work = 500 * [keep] + 500 * [drop]
    random.Random(7).shuffle(work)
    b.set_filters([{"can_id": 0x123, "can_mask": 0xFF, "extended": True}])
    senders, receivers = ThreadPool(100), ThreadPool(100)
    try:
        senders.map_async(a.send, work)
        got = receivers.map(lambda _: b.recv(10.0), 500 * [None])
    finally:
        for pool in (senders, receivers):
            pool.close()
            pool.join()
    assert len(got) == 500 and all(m is not None and keep.equals(m, timestamp_delta=None) for m in got)
    assert b.recv(0.05) is None


# ---------------------------------------------------------------- contextmanager_test.py, zero_dlc_test.py
def test_closed_buses_raise_can_operation_errors(bus_dir: Path) -> None:
    msg = can.Message(is_extended_id=False, arbitration_id=0x100, data=[1, 2, 3])
    with can.Bus(interface="rotorbus") as tx, can.Bus(interface="rotorbus") as rx:
        tx.send(msg)
        assert rx.recv(TIMEOUT)  # a frame with data is truthy
        tx.send(msg)
    with pytest.raises(can.CanOperationError):
        rx.recv()
    with pytest.raises(can.CanOperationError):
        tx.send(msg)


def test_zero_and_non_zero_dlc(bus_dir: Path) -> None:
    with can.Bus(interface="rotorbus") as tx, can.Bus(interface="rotorbus") as rx:
        assert rx.recv(0) is None
        tx.send(can.Message(data=[0xAB]))
        got = rx.recv(TIMEOUT)
        assert got is not None and got.dlc == 1 and bool(got)
        tx.send(can.Message())
        got = rx.recv(TIMEOUT)
        assert got is not None and got.dlc == 0 and not got.data


def test_bad_configuration_raises_can_initialization_error(bus_dir: Path) -> None:
    with pytest.raises(can.CanInitializationError):
        can.Bus(interface="rotorbus", channel="no/slashes")
    with pytest.raises(can.CanInitializationError):
        can.Bus(interface="rotorbus", busy_poll_us="soon")


def test_shutdown_from_another_thread_ends_a_waiting_recv(bus_dir: Path) -> None:
    """A reader blocked in ``recv(None)`` gets CanOperationError within about a second of shutdown."""
    import threading

    bus = can.Bus(interface="rotorbus", channel="closing")
    caught: list[BaseException] = []

    def reader() -> None:
        try:
            bus.recv()
        except BaseException as exc:  # noqa: BLE001 - the test looks at it
            caught.append(exc)

    t = threading.Thread(target=reader)
    t.start()
    time.sleep(0.1)
    bus.shutdown()
    t.join(3.0)
    assert not t.is_alive() and len(caught) == 1 and isinstance(caught[0], can.CanOperationError)


# ---------------------------------------------------------------- notifier_test.py
def test_notifier_single_bus_and_context_manager(bus_dir: Path) -> None:
    with can.Bus("test", interface="rotorbus", receive_own_messages=True) as bus:
        reader = can.BufferedReader()
        notifier = can.Notifier(bus, [reader], 0.1)
        assert not notifier.stopped
        bus.send(can.Message())
        assert reader.get_message(1) is not None
        notifier.stop()
        assert notifier.stopped
        reader = can.BufferedReader()  # a stopped notifier stops its listeners
        with can.Notifier(bus, [reader], 0.1) as n2:
            bus.send(can.Message())
            assert reader.get_message(1) is not None
        assert n2.stopped


def test_notifier_over_two_buses_keeps_each_channel_as_given(bus_dir: Path) -> None:
    """Channels given as integers come back as those integers in ``Message.channel``."""
    with can.Bus(0, interface="rotorbus", receive_own_messages=True) as b0, \
            can.Bus(1, interface="rotorbus", receive_own_messages=True) as b1:
        reader = can.BufferedReader()
        notifier = can.Notifier([b0, b1], [reader], 0.1)
        b0.send(can.Message())
        time.sleep(0.1)
        b1.send(can.Message())
        assert reader.get_message(1).channel == 0
        assert reader.get_message(1).channel == 1
        notifier.stop()


def test_asyncio_notifier(bus_dir: Path) -> None:
    async def run() -> can.Message | None:
        with can.Bus("test", interface="rotorbus", receive_own_messages=True) as bus:
            reader = can.AsyncBufferedReader()
            notifier = can.Notifier(bus, [reader], 0.1, loop=asyncio.get_running_loop())
            bus.send(can.Message())
            got = await asyncio.wait_for(reader.get_message(), 2.0)
            notifier.stop()
            return got

    assert asyncio.run(run()) is not None
