"""Put a program that reads and writes CAN frames on stdin/stdout onto any python-can bus.

A controller under test that has no CAN interface where it runs (a kernel without AF_CAN, a
simulator of an ECU, a program in another language) speaks ``struct canfd_frame`` records
(<linux/can.h>, 72 bytes: can_id with the CAN_EFF/RTR/ERR flags, len, flags with CANFD_BRS,
CANFD_ESI and CANFD_FDF for a CAN FD frame, two reserved bytes, 64 data bytes) on its stdin and
stdout; the bridge forwards every frame of the bus to the program and every record of the program
to the bus. The C example controller does this with ``--stdio``::

    python -m cosim.conformance.stdio_bridge --bus rotorbus:rig1 -- examples/c_controller/build/rotor_ctrl --stdio \
        --gamma -8e13 --force-limit 1 --sample-rate 5000

It adds one process hop each way (tens of microseconds); the frames and their order are unchanged.
"""

from __future__ import annotations

import argparse
import os
import signal
import struct
import subprocess
import sys
import threading
from types import TracebackType

import can

from cosim.conformance.lifetime import die_with_parent

RECORD = struct.Struct("<IBBBB64s")  # struct canfd_frame
CAN_EFF_FLAG, CAN_RTR_FLAG, CAN_ERR_FLAG = 0x80000000, 0x40000000, 0x20000000
CAN_EFF_MASK, CAN_SFF_MASK = 0x1FFFFFFF, 0x7FF
CANFD_BRS, CANFD_ESI, CANFD_FDF = 0x01, 0x02, 0x04


def to_record(msg: can.Message) -> bytes:
    """One python-can message as a struct canfd_frame record."""
    can_id = msg.arbitration_id | (CAN_EFF_FLAG if msg.is_extended_id else 0)
    can_id |= (CAN_RTR_FLAG if msg.is_remote_frame else 0) | (CAN_ERR_FLAG if msg.is_error_frame else 0)
    flags = (CANFD_BRS if msg.bitrate_switch else 0) | (CANFD_ESI if msg.error_state_indicator else 0)
    flags |= CANFD_FDF if msg.is_fd else 0
    data = bytes(msg.data)
    return RECORD.pack(can_id, len(data), flags, 0, 0, data)


def from_record(record: bytes) -> can.Message:
    """A struct canfd_frame record as a python-can message."""
    can_id, length, flags, _, _, data = RECORD.unpack(record)
    extended = bool(can_id & CAN_EFF_FLAG)
    return can.Message(
        arbitration_id=can_id & (CAN_EFF_MASK if extended else CAN_SFF_MASK), is_extended_id=extended,
        is_remote_frame=bool(can_id & CAN_RTR_FLAG), is_error_frame=bool(can_id & CAN_ERR_FLAG),
        is_fd=bool(flags & CANFD_FDF), bitrate_switch=bool(flags & CANFD_BRS),
        error_state_indicator=bool(flags & CANFD_ESI), data=data[: min(length, 64)], check=False)


def _read_exactly(fd: int, n: int) -> bytes | None:
    buf = bytearray()
    while len(buf) < n:
        chunk = os.read(fd, n - len(buf))
        if not chunk:
            return None
        buf += chunk
    return bytes(buf)


class StdioBridge:
    """Runs ``argv`` as a child whose stdin/stdout carry frames, forwarding them to and from ``bus``.

    The child's stderr is collected in :attr:`stderr`. ``stop()`` signals the child, waits for it and
    returns its exit code; the bus stays open (it is the caller's).
    """

    def __init__(self, argv: list[str], bus: can.BusABC, env: dict[str, str] | None = None) -> None:
        self.argv = list(argv)
        self.bus = bus
        self.env = env
        self.proc: subprocess.Popen[bytes] | None = None
        self.stderr = ""
        self.frames_to_child = 0
        self.frames_from_child = 0
        self._running = threading.Event()
        self._threads: list[threading.Thread] = []
        self._err_chunks: list[bytes] = []

    def start(self) -> StdioBridge:
        """Start the child and the forwarding threads.

        The two forwarding threads share the interpreter: the GIL passes between them every 0.1 ms rather than
        every 5 ms, so a frame waiting on one side is not held up by the other (a real-time rehearsal through
        the bridge budgets a sample or two for the round trip).
        """
        sys.setswitchinterval(min(sys.getswitchinterval(), 1e-4))
        self.proc = subprocess.Popen(self.argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, bufsize=0, env=self.env, preexec_fn=die_with_parent)
        self._running.set()
        for target in (self._bus_to_child, self._child_to_bus, self._collect_stderr):
            t = threading.Thread(target=target, daemon=True, name=f"stdio-bridge-{target.__name__}")
            t.start()
            self._threads.append(t)
        return self

    def _bus_to_child(self) -> None:
        fd = self.proc.stdin.fileno()  # type: ignore[union-attr]
        while self._running.is_set():
            try:
                msg = self.bus.recv(0.05)
            except can.CanOperationError:
                break
            if msg is None:
                continue
            try:
                os.write(fd, to_record(msg))
            except (BrokenPipeError, OSError):
                break
            self.frames_to_child += 1

    def _child_to_bus(self) -> None:
        fd = self.proc.stdout.fileno()  # type: ignore[union-attr]
        while (record := _read_exactly(fd, RECORD.size)) is not None:
            try:
                self.bus.send(from_record(record))
            except can.CanError:
                break
            self.frames_from_child += 1

    def _collect_stderr(self) -> None:
        fd = self.proc.stderr.fileno()  # type: ignore[union-attr]
        while chunk := os.read(fd, 65536):
            self._err_chunks.append(chunk)

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 10.0) -> int:
        """Signal the child (unless it already exited), wait, stop forwarding; returns its exit code."""
        proc = self.proc
        if proc is None:
            raise RuntimeError("bridge was not started")
        if proc.poll() is None:
            proc.send_signal(sig)
        try:
            code = proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            code = proc.wait()
        self._running.clear()
        for t in self._threads:
            t.join(timeout=2.0)
        for pipe in (proc.stdin, proc.stdout, proc.stderr):
            if pipe is not None:
                pipe.close()
        self.stderr = b"".join(self._err_chunks).decode(errors="replace")
        return code

    def __enter__(self) -> StdioBridge:
        return self.start()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self.proc is not None and self.proc.returncode is None:
            self.stop()


def main(argv: list[str] | None = None) -> int:
    """``python -m cosim.conformance.stdio_bridge --bus I[:C] -- PROGRAM [ARGS...]``; exits with the program's code."""
    from buscontract.busconfig import BusUnavailableError, open_bus

    parser = argparse.ArgumentParser(prog="python -m cosim.conformance.stdio_bridge",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--bus", metavar="I[:C]", help="python-can bus (default: python-can config, else rotorbus)")
    parser.add_argument("program", nargs=argparse.REMAINDER, help="-- PROGRAM [ARGS...]")
    args = parser.parse_args(argv)
    program = args.program[1:] if args.program[:1] == ["--"] else args.program
    if not program:
        parser.error("give the program to run after --")
    interface, _, channel = (args.bus or "").partition(":")
    try:
        bus = open_bus(interface or None, channel or None)
    except BusUnavailableError as exc:
        print(f"stdio_bridge: {exc}", file=sys.stderr)
        return 1
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        bridge = StdioBridge(program, bus).start()
    except OSError as exc:
        bus.shutdown()
        print(f"stdio_bridge: cannot start {program[0]!r}: {exc.strerror}", file=sys.stderr)
        return 127
    try:
        while not stop.is_set() and bridge.proc.poll() is None:  # type: ignore[union-attr]
            stop.wait(0.1)
        code = bridge.stop(signal.SIGTERM)
    finally:
        bus.shutdown()
    sys.stderr.write(bridge.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
