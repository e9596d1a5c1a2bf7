"""Benchmark: the per-frame path of one lock-step cycle, stage by stage, and the two-process round trip.

Run::

    .venv/bin/python benchmarks/bench_frame_path.py stages [--frames 20000] [--repeats 5]
    .venv/bin/python benchmarks/bench_frame_path.py roundtrip [--cycles 20000] [--rate 5000] [--runs 3]

``stages`` times each step a frame takes on both sides (``Measurement`` and python-can ``Message``
construction, ``BusABC.send``/``recv``, codec encode/decode, E2E, ring append/take, the futex wake,
the endpoint's accept checks), in one process, on a rotorbus channel: every figure is microseconds per
call, the total of ``--frames`` calls divided by their number, median over ``--repeats``. Frames are
real (increasing E2E counters, a ring that fills and drains), so each stage does the work it does in a
run.

``roundtrip`` runs the controller's real loop (``python -m controller``, lock-step) in a child process
and measures measurement -> command round trips from this process (``PlantLink.send_measurement`` then
``wait_command``) over rotorbus: p50/p99/p99.9/p99.99/max per variant. ``--rate`` paces the
measurements (0: back to back). Variants differ in the frame path (``ROTORBUS_FRAME_PATH``), the
wake-up (sleep on the futex, or busy-poll), and real-time scheduling of both processes.

Both print the 1-minute load average at start and end: on this shared machine the figures are only
comparable within one run of the script.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


from buscontract import e2e, fastpath, ring  # noqa: E402
from buscontract.codec import Codec  # noqa: E402
from buscontract.endpoint import Endpoint, PlantLink  # noqa: E402
from buscontract.messages import Command, Measurement  # noqa: E402
from buscontract.rotorbus import RotorBus  # noqa: E402
from buscontract.spec import CONTROLLER_NODE, PLANT_NODE  # noqa: E402

U = (3.2e-5, -1.7e-5)
SPEED = 150.0


def _per_call(fn: Callable[[int], object], n: int, setup: Callable[[], object] | None, repeats: int) -> float:
    """Median over ``repeats`` of the time per call of ``fn(i)`` for i in range(n), in microseconds."""
    out = []
    for _ in range(repeats):
        if setup is not None:
            setup()
        t0 = time.perf_counter()
        for i in range(n):
            fn(i)
        out.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(out)


class _Pair:
    """Two buses on one private channel (the master's and the controller's), in this process."""

    def __init__(self, path: str) -> None:
        os.environ["ROTORBUS_FRAME_PATH"] = path
        self.channel = f"bench-stages-{path}-{os.getpid()}"
        self.a = RotorBus(self.channel)
        self.b = RotorBus(self.channel)

    def drain(self) -> None:
        for bus in (self.a, self.b):
            while bus.recv(0.0) is not None:
                pass

    def close(self) -> None:
        self.a.shutdown()
        self.b.shutdown()


def python_stages(n: int, repeats: int) -> list[tuple[str, float]]:
    """The generic path: dataclasses, python-can Messages, the pure-Python codec and ring."""
    from controller.core import ControllerCore, CoreConfig, Mode
    from controller.law import ControlLaw

    pair = _Pair("python")
    codec = Codec()
    plant = Endpoint(pair.a, PLANT_NODE, codec, session=7)
    ctrl = Endpoint(pair.b, CONTROLLER_NODE, codec, session=7)
    layout = codec._layouts[codec.measurement.name]
    meas = Measurement(1, U, SPEED, 7)
    values = {"MeasCrc": 0, "MeasCounter": 1, "SampleIndex": 1, "UyfBearing1": U[0], "UyfBearing2": U[1],
              "ShaftSpeed": SPEED, "MeasSession": 7}
    packed = layout.pack(values)
    data = bytes(codec.encode_measurement(meas, 1, 7))
    msg = Codec.to_message(codec.measurement, data)
    body = ring.SLOT_BODY.pack(0.0, pair.a.bus_id, 0x100, 0x18, 20, 20) + data
    rg = pair.a._ring
    rows: list[tuple[str, float]] = []

    def row(name: str, fn: Callable[[int], object], setup: Callable[[], object] | None = None) -> None:
        rows.append((name, _per_call(fn, n, setup, repeats)))

    # ---- master: the measurement out
    row("Measurement(...) dataclass", lambda i: Measurement(i, U, SPEED))
    row("codec.encode_measurement (range checks, bit packing, E2E)", lambda i: codec.encode_measurement(meas, i & 255))
    row("  FrameLayout.pack (bit packing)", lambda i: layout.pack(values))
    row("  e2e.apply_profile5 (CRC)", lambda i: e2e.apply_profile5(packed, 4352))
    row("can.Message(...) (Codec.to_message)", lambda i: Codec.to_message(codec.measurement, data))
    row("RotorBus.send (BusABC, flags, SLOT_BODY.pack, ring append)", lambda i: pair.a.send(msg), pair.drain)
    row("  Ring.append (writers' mutex through ctypes, copy, futex wake)", lambda i: rg.append(body), pair.drain)
    row("  Ring.append's futex wake alone", lambda i: rg._libc.syscall(ring._SYS_FUTEX, rg._futex,
                                                                      ring._FUTEX_WAKE, 1, None, None, 0))
    row("Endpoint.send(Measurement) (all of the above)", lambda i: plant.send(Measurement(i, U, SPEED)), pair.drain)

    # ---- controller: receive, check, decode, law, answer
    def fill_measurements() -> None:
        pair.drain()
        for i in range(n):
            plant.send(Measurement(i, U, SPEED))

    rb = pair.b._ring
    row("RotorBus.recv (BusABC.recv, ring take, can.Message)", lambda i: pair.b.recv(0.0), fill_measurements)
    row("  Ring.take", lambda i: rb.take(), fill_measurements)
    raw = body[: ring.SLOT_SIZE - 8]
    row("  RotorBus._message (can.Message from the slot)", lambda i: pair.b._message(raw))
    frames = [Codec.to_message(codec.measurement, codec.encode_measurement(Measurement(i, U, SPEED, 7), i & 255))
              for i in range(n)]
    row("Endpoint.accept (validate, decode, session, counter)", lambda i: ctrl.accept(frames[i]),
        lambda: ctrl.bind(7))
    row("  codec.validate (format, id, DLC, CRC)", lambda i: codec.validate(frames[i]))
    row("  codec.decode", lambda i: codec.decode(codec.measurement, frames[i].data))
    core = ControllerCore(CoreConfig(ControlLaw.uniform(-8e13, 50.0, 2, 5000.0), Mode.LOCKSTEP))
    row("ControllerCore.on_measurement (watchdog, law, stats, Command)", lambda i: core.on_measurement(meas, 1.0))
    cmd = Command(1, (1.5, -0.5), (False, False), False, 7)
    row("Endpoint.encode(Command) (encode, E2E, can.Message)", lambda i: ctrl.encode(cmd))
    row("Endpoint.send(Command)", lambda i: ctrl.send(cmd), pair.drain)

    def fill_commands() -> None:
        pair.drain()
        for i in range(n):
            ctrl.send(Command(i, (1.5, -0.5), (False, False), False, 7))

    link = PlantLink(pair.a, codec, session=7, heartbeat_period=3600.0)
    link._next_heartbeat = float("inf")
    row("master: PlantLink.wait_command (recv, accept, checks), frame waiting", lambda i: link.wait_command(i),
        lambda: (fill_commands(), link.endpoint.bind(7)))
    pair.close()
    return rows


def compiled_stages(n: int, repeats: int) -> list[tuple[str, float]]:
    """The compiled path: one C call per side of each frame."""
    if fastpath.unavailable() is not None:
        return []
    from controller.core import ControllerCore, CoreConfig, Mode
    from controller.law import ControlLaw

    pair = _Pair("compiled")
    codec = Codec()
    plant = Endpoint(pair.a, PLANT_NODE, codec, session=7)
    ctrl = Endpoint(pair.b, CONTROLLER_NODE, codec, session=7)
    assert plant.frame_path == ctrl.frame_path == "compiled"
    meas = Measurement(1, U, SPEED, 7)
    cmd = Command(1, (1.5, -0.5), (False, False), False, 7)
    link_p, link_c = plant._fast, ctrl._fast
    port_a, port_b = pair.a.frame_port, pair.b.frame_port
    rows: list[tuple[str, float]] = []

    def row(name: str, fn: Callable[[int], object], setup: Callable[[], object] | None = None) -> None:
        rows.append((name, _per_call(fn, n, setup, repeats)))

    row("C: encode Measurement (checks, packing, E2E) -> Frame", lambda i: link_p.encode(meas))
    frame = link_p.encode(meas)
    row("C: port.send_frame (writers' mutex, copy, futex wake if a reader sleeps)",
        lambda i: port_a.send_frame(frame), pair.drain)
    row("Endpoint.send(Measurement) (encode + send in one C call)", lambda i: plant.send(meas), pair.drain)

    def fill_measurements() -> None:
        pair.drain()
        for i in range(n):
            plant.send(Measurement(i, U, SPEED))

    row("C: port.recv_frame(0) -> Frame", lambda i: port_b.recv_frame(0.0), fill_measurements)
    frames = [link_p.encode(Measurement(i, U, SPEED, 7)) for i in range(n)]
    row("C: accept Frame (DLC, id, CRC, session, counter, decode)", lambda i: link_c.accept(frames[i]),
        lambda: ctrl.bind(7))
    row("Endpoint.receive(0) (receive, validate, decode in one C call)", lambda i: ctrl.receive(0.0),
        lambda: (fill_measurements(), ctrl.bind(7)))
    core = ControllerCore(CoreConfig(ControlLaw.uniform(-8e13, 50.0, 2, 5000.0), Mode.LOCKSTEP))
    row("ControllerCore.on_measurement (watchdog, law, stats, Command)", lambda i: core.on_measurement(meas, 1.0))
    row("Endpoint.send(Command) (encode + send in one C call)", lambda i: ctrl.send(cmd), pair.drain)

    def fill_commands() -> None:
        pair.drain()
        for i in range(n):
            ctrl.send(Command(i, (1.5, -0.5), (False, False), False, 7))

    link = PlantLink(pair.a, codec, session=7, heartbeat_period=3600.0)
    link._next_heartbeat = float("inf")
    row("master: PlantLink.wait_command, frame waiting", lambda i: link.wait_command(i),
        lambda: (fill_commands(), link.endpoint.bind(7)))
    pair.close()
    return rows


def stages_main(args: argparse.Namespace) -> None:
    print(f"python {platform.python_version()}, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f} at start; "
          f"{args.frames} frames per stage, median of {args.repeats}; compiled path: "
          f"{fastpath.unavailable() or 'available'}")
    py = python_stages(args.frames, args.repeats)
    cc = compiled_stages(args.frames, args.repeats)
    print("\n| stage (python path) | us per frame |\n|---|---:|")
    for name, us in py:
        print(f"| {name} | {us:.2f} |")
    if cc:
        print("\n| stage (compiled path) | us per frame |\n|---|---:|")
        for name, us in cc:
            print(f"| {name} | {us:.2f} |")
    print(f"\nload {os.getloadavg()[0]:.2f} at end")


# ---------------------------------------------------------------------------------------------- round trip
def _percentiles(lat: list[float]) -> dict[str, float]:
    lat = sorted(lat)
    n = len(lat)

    def q(p: float) -> float:
        return lat[min(n - 1, int(p * n))] * 1e6

    return {"p50": q(0.5), "p99": q(0.99), "p99.9": q(0.999), "p99.99": q(0.9999), "max": lat[-1] * 1e6}


def round_trip(path: str, busy_poll_us: float, rt_priority: int | None, cycles: int, rate: float,
               cpus: tuple[int, int] | None, master_gc: bool) -> tuple[dict[str, float], dict, dict]:
    """One variant: a fresh controller process; returns percentiles [us], its stats, this side's grant.

    ``master_gc`` False: this (the master's) side keeps the garbage collector out of the measured loop, as
    the controller does."""
    from buscontract.realtime import gc_paused, realtime_grant
    from controller.launch import ControllerOptions, ControllerProcess
    from controller.law import ControlLaw

    os.environ["ROTORBUS_FRAME_PATH"] = path
    os.environ["ROTORBUS_BUSY_POLL_US"] = repr(busy_poll_us)
    channel = f"bench-rt-{path}-{os.getpid()}-{time.monotonic_ns()}"
    grant = None
    try:
        opts = ControllerOptions(ControlLaw.uniform(-8e13, 50.0, 2, rate or 5000.0), bus_interface="rotorbus",
                                 bus_channel=channel, rt_priority=rt_priority, cpu=None if cpus is None else cpus[1])
        with ControllerProcess(opts) as cp:  # started first: it inherits this process's affinity
            # this side's scheduling before its bus opens (the bus sizes its busy-poll by it)
            grant = realtime_grant(rt_priority, None if cpus is None else cpus[0])
            with RotorBus(channel) as bus:
                link = PlantLink(bus)
                link.wait_for_controller(60.0, alive=cp.alive, pair=True)
                for k in range(500):  # warm-up
                    link.exchange(Measurement(k, U, SPEED), 5.0)
                lat = [0.0] * cycles
                period = 1.0 / rate if rate > 0 else 0.0
                with gc_paused() if not master_gc else contextlib.nullcontext():
                    t_next = time.perf_counter()
                    for i in range(cycles):
                        k = 500 + i
                        if period:
                            t_next += period
                            left = t_next - time.perf_counter()
                            if left > 0:
                                time.sleep(left)
                        t0 = time.perf_counter()
                        link.send_measurement(Measurement(k, U, SPEED))
                        link.wait_command(k, 5.0)
                        lat[i] = time.perf_counter() - t0
                link.finish()
                stats = cp.stop()
    finally:
        if grant is not None:
            grant.restore()
    return _percentiles(lat), stats, grant.to_dict()


def timer_floor(cycles: int, rate: float, priority: int | None, cpu: int | None) -> dict[str, float]:
    """The machine's own wake-up latency: how late a sleeper (SCHED_FIFO when ``priority``) wakes from
    ``time.sleep`` at ``rate`` Hz, percentiles [us]. No bus, no second process: a floor for the round trip."""
    from buscontract.realtime import gc_paused, realtime_grant

    grant = realtime_grant(priority, cpu)
    late = [0.0] * cycles
    try:
        with gc_paused():
            period = 1.0 / rate
            t_next = time.perf_counter()
            for i in range(cycles):
                t_next += period
                time.sleep(max(t_next - time.perf_counter(), 0.0))
                late[i] = time.perf_counter() - t_next
    finally:
        grant.restore()
    return _percentiles(late)


def roundtrip_main(args: argparse.Namespace) -> None:
    print(f"python {platform.python_version()}, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f} at start; "
          f"{args.cycles} round trips per run at {args.rate:g} Hz (0: back to back), {args.runs} runs per variant, "
          f"compiled path: {fastpath.unavailable() or 'available'}")
    variants = []
    for path in args.paths.split(","):
        for poll in (float(x) for x in args.busy_poll.split(",")):
            for prio in ([None] + ([args.rt_priority] if args.rt_priority else [])):
                variants.append((path, poll, prio))
    cpus = None if args.no_pin else (0, 1)
    gc_on = args.master_gc == "on"
    print(f"\nmaster side: garbage collector {'on' if gc_on else 'paused'} during the measured loop; "
          f"{'pinned to CPU 0, controller to CPU 1' if cpus else 'not pinned'}")
    print("\n| frame path | busy-poll [us] | SCHED_FIFO | p50 | p99 | p99.9 | p99.99 | max [us] | granted |")
    print("|---|---:|---|---:|---:|---:|---:|---:|---|")
    if args.rate > 0:
        for prio in [None] + ([args.rt_priority] if args.rt_priority else []):
            f = timer_floor(args.cycles, args.rate, prio, None if cpus is None else cpus[1])
            print(f"| machine floor: lateness of a timer sleeper at {args.rate:g} Hz, no bus | - | {prio or '-'} | "
                  f"{f['p50']:.0f} | {f['p99']:.0f} | {f['p99.9']:.0f} | {f['p99.99']:.0f} | {f['max']:.0f} | "
                  f"CPU {'-' if cpus is None else cpus[1]} |", flush=True)
    for path, poll, prio in variants:
        runs = [round_trip(path, poll, prio, args.cycles, args.rate, cpus, gc_on) for _ in range(args.runs)]
        med = {k: statistics.median(r[0][k] for r in runs) for k in runs[0][0]}
        stats, grant = runs[-1][1], runs[-1][2]
        ctrl = stats.get("scheduling", {})
        granted = (f"master {grant['policy']}/{grant['cpu']}, controller {ctrl.get('policy', '?')}/"
                   f"{ctrl.get('cpu', '?')}, path {stats.get('frame_path', '?')}")
        print(f"| {path} | {poll:g} | {prio or '-'} | {med['p50']:.0f} | {med['p99']:.0f} | {med['p99.9']:.0f} | "
              f"{med['p99.99']:.0f} | {med['max']:.0f} | {granted} |", flush=True)
        if args.runs > 1:
            print("|  per run p50/p99.99/max: " + "; ".join(
                f"{r[0]['p50']:.0f}/{r[0]['p99.99']:.0f}/{r[0]['max']:.0f}" for r in runs) + " | | | | | | | | |")
    print(f"\nload {os.getloadavg()[0]:.2f} at end")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    st = sub.add_parser("stages")
    st.add_argument("--frames", type=int, default=20000)
    st.add_argument("--repeats", type=int, default=5)
    rt = sub.add_parser("roundtrip")
    rt.add_argument("--cycles", type=int, default=20000)
    rt.add_argument("--rate", type=float, default=5000.0, help="measurements per second (0: back to back)")
    rt.add_argument("--runs", type=int, default=3)
    rt.add_argument("--paths", default="python,compiled")
    rt.add_argument("--busy-poll", default="0,200", help="comma-separated busy-poll budgets [us]")
    rt.add_argument("--rt-priority", type=int, default=10, help="also run each variant under SCHED_FIFO (0: not)")
    rt.add_argument("--no-pin", action="store_true", help="do not pin master and controller to CPUs 0 and 1")
    rt.add_argument("--spin-duty", type=float, default=None,
                    help="$ROTORBUS_SPIN_DUTY for both processes: the spin budget given explicitly (replaces the "
                         "SCHED_FIFO clamp of 50 us per wait and 50 %% of the time)")
    rt.add_argument("--master-gc", choices=("on", "off"), default="off",
                    help="off (default): the master side pauses the GC in the measured loop, as the controller does")
    args = ap.parse_args(argv)
    if "ROTORBUS_DIR" not in os.environ:
        os.environ["ROTORBUS_DIR"] = tempfile.mkdtemp(prefix="rotorbus-bench-",
                                                      dir="/dev/shm" if os.path.isdir("/dev/shm") else None)
    if getattr(args, "spin_duty", None) is not None:
        os.environ["ROTORBUS_SPIN_DUTY"] = repr(args.spin_duty)
        print(f"spin duty {args.spin_duty:g} given for both processes ($ROTORBUS_SPIN_DUTY)")
    if args.cmd == "stages":
        stages_main(args)
    else:
        roundtrip_main(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
