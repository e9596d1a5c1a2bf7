"""Bus benchmarks: round trip, one-way throughput, lock-step controller cycle rate on rotorbus.

Usage::

    .venv/bin/python benchmarks/bench_bus_latency.py [--runs 5] [--frames 5000]
        [--cycles 5000] [--output benchmarks/RESULTS_bus.md]

Every figure is the median over ``--runs`` runs. Each variant runs three times: sleeping in
``recv`` on any CPU, sleeping with both processes (this one and the echo or controller
child) pinned to one CPU, and busy-polling 200 us on any CPU (only meaningful when each
of the two processes has a CPU of its own).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

import can

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from buscontract.affinity import pin_current_process  # noqa: E402
from buscontract.codec import Codec  # noqa: E402
from buscontract.endpoint import Endpoint, PlantLink  # noqa: E402
from buscontract.messages import Command, Measurement  # noqa: E402
from buscontract.rotorbus import RotorBus  # noqa: E402
from controller.launch import ControllerOptions, ControllerProcess  # noqa: E402
from controller.law import ControlLaw  # noqa: E402

READY_ID, STOP_ID, DATA_ID = 0x7F0, 0x7F1, 0x100


def echo_main(channel: str, mode: str) -> None:
    """Child: echo every frame (mode 'echo') or count them and report ('sink')."""
    bus = RotorBus(channel)
    bus.send(can.Message(arbitration_id=READY_ID, is_extended_id=False))
    count, first, last = 0, 0.0, 0.0
    while True:
        m = bus.recv()
        if m is None:
            continue
        if m.arbitration_id == STOP_ID:
            break
        if mode == "echo":
            bus.send(m)
        else:
            last = time.perf_counter()
            if count == 0:
                first = last
            count += 1
    if mode == "sink":
        rate = (count - 1) / (last - first) if count > 1 else 0.0
        bus.send(can.Message(arbitration_id=STOP_ID, is_extended_id=False,
                             data=int(rate).to_bytes(4, "little")))
    bus.shutdown()


def _child(channel: str, mode: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, __file__, "--child", channel, mode])


def _wait_ready(bus: RotorBus) -> None:
    while (m := bus.recv(10.0)) is None or m.arbitration_id != READY_ID:
        if m is None:
            raise RuntimeError("child did not come up")


def round_trip(channel: str, frames: int) -> tuple[float, float]:
    """(median, p99) round-trip seconds for 16-byte FD frames through an echo child."""
    with RotorBus(channel) as bus:
        child = _child(channel, "echo")
        _wait_ready(bus)
        msg = can.Message(arbitration_id=DATA_ID, is_extended_id=False, is_fd=True,
                          bitrate_switch=True, data=bytes(16))
        lat = []
        for _ in range(frames):
            t0 = time.perf_counter()
            bus.send(msg)
            bus.recv(5.0)
            lat.append(time.perf_counter() - t0)
        bus.send(can.Message(arbitration_id=STOP_ID, is_extended_id=False))
        child.wait(10)
    lat.sort()
    return statistics.median(lat), lat[int(0.99 * len(lat))]


def throughput(channel: str, frames: int) -> float:
    """Frames/s received by a sink child while this process sends as fast as it can."""
    with RotorBus(channel) as bus:
        child = _child(channel, "sink")
        _wait_ready(bus)
        msg = can.Message(arbitration_id=DATA_ID, is_extended_id=False, is_fd=True,
                          data=bytes(16))
        for _ in range(frames):
            bus.send(msg)
        bus.send(can.Message(arbitration_id=STOP_ID, is_extended_id=False))
        while (m := bus.recv(30.0)) is not None and m.arbitration_id != STOP_ID:
            pass
        child.wait(10)
    return float(int.from_bytes(m.data, "little")) if m is not None else 0.0


def lockstep_rate(channel: str, cycles: int, codec: Codec) -> float:
    """Cycles/s: measurement out, command back, through the real controller process."""
    with RotorBus(channel) as bus:
        link = PlantLink(bus, codec)
        opts = ControllerOptions(ControlLaw.uniform(-8e13, 50.0, 2, 5000.0), bus_interface="rotorbus",
                                 bus_channel=channel, session=link.session)
        with ControllerProcess(opts) as cp:
            link.wait_for_controller(60.0, alive=cp.alive)
            for k in range(200):  # warm-up
                link.exchange(Measurement(k, (1e-5, -1e-5), 100.0), 5.0)
            t0 = time.perf_counter()
            for k in range(200, 200 + cycles):
                link.exchange(Measurement(k, (3e-5, -2e-5), 100.0), 5.0)
            rate = cycles / (time.perf_counter() - t0)
            stats = cp.stop()
    if stats["commands_sent"] != cycles + 200:
        raise RuntimeError(f"controller sent {stats['commands_sent']} commands")
    return rate


def codec_costs(codec: Codec) -> dict[str, float]:
    """Microseconds per call of the per-frame codec work (encode+E2E, validate+decode)."""
    plant, ctrl = Endpoint(None, "PLANT", codec), Endpoint(None, "CTRL", codec)
    m = Measurement(1, (1e-5, 2e-5), 100.0)
    c = Command(1, (1.0, -2.0))
    n = 20000
    frames = [plant.encode(Measurement(i, (1e-5, 2e-5), 100.0)) for i in range(n)]
    it = iter(frames)
    return {
        "encode measurement": timeit.timeit(lambda: plant.encode(m), number=n) / n * 1e6,
        "accept measurement": timeit.timeit(lambda: ctrl.accept(next(it)), number=n) / n * 1e6,
        "encode command": timeit.timeit(lambda: ctrl.encode(c), number=n) / n * 1e6,
    }


def run_variant(tag: str, args: argparse.Namespace, codec: Codec) -> dict[str, list[float]]:
    res: dict[str, list[float]] = {"rt_median": [], "rt_p99": [], "oneway": [], "lockstep": []}
    for r in range(args.runs):
        med, p99 = round_trip(f"bench-rt-{tag}-{r}-{os.getpid()}", args.frames)
        res["rt_median"].append(med)
        res["rt_p99"].append(p99)
        res["oneway"].append(throughput(f"bench-tp-{tag}-{r}-{os.getpid()}",
                                        args.throughput_frames))
        res["lockstep"].append(lockstep_rate(f"bench-ls-{tag}-{r}-{os.getpid()}", args.cycles,
                                             codec))
        print(f"[{tag}] run {r + 1}: rt median {med * 1e6:.0f} us, p99 {p99 * 1e6:.0f} us, "
              f"one-way {res['oneway'][-1]:.0f} fr/s, lock-step {res['lockstep'][-1]:.0f} "
              f"cycles/s", file=sys.stderr)
    return res


def report(results: dict[str, dict[str, list[float]]], costs: dict[str, float],
           args: argparse.Namespace, command: str, loads: tuple[float, float]) -> str:
    med = statistics.median
    lines = [
        "## Bus and controller benchmarks (rotorbus ring)",
        "",
        f"Command: `{command}`  ",
        f"Machine: `nproc` = {os.cpu_count()}, Python {platform.python_version()}, "
        f"{platform.system()} {platform.release()}, shared with other jobs "
        f"(1-min load average {loads[0]:.2f} at start, {loads[1]:.2f} at end).  ",
        f"Each figure: median over {args.runs} runs; round trip over {args.frames} frames per "
        f"run (16-byte CAN FD), one-way over {args.throughput_frames} frames, lock-step over "
        f"{args.cycles} cycles through the real controller process (`python -m controller`).",
        "",
        "| variant | RT median [us] | RT p99 [us] | one-way [frames/s] | lock-step [cycles/s] |",
        "|---|---:|---:|---:|---:|",
    ]
    for tag, r in results.items():
        lines.append(f"| {tag} | {med(r['rt_median']) * 1e6:.0f} | {med(r['rt_p99']) * 1e6:.0f}"
                     f" | {med(r['oneway']):.0f} | {med(r['lockstep']):.0f} |")
    lines += ["", "Per-run lock-step rates [cycles/s]: " + "; ".join(
        f"{tag}: " + ", ".join(f"{x:.0f}" for x in r["lockstep"]) for tag, r in results.items()),
        "", "Codec cost per frame (in-process, cantools + E2E CRC + python-can Message): "
        + ", ".join(f"{k} {v:.1f} us" for k, v in costs.items()) + ".", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--frames", type=int, default=5000)
    parser.add_argument("--throughput-frames", type=int, default=50000)
    parser.add_argument("--cycles", type=int, default=5000)
    parser.add_argument("--output", type=Path, default=None, help="write the markdown here")
    parser.add_argument("--child", nargs=2, metavar=("CHANNEL", "MODE"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        echo_main(*args.child)
        return 0
    own_dir = None
    if "ROTORBUS_DIR" not in os.environ:
        own_dir = tempfile.mkdtemp(prefix="rotorbus-bench-", dir="/dev/shm" if os.path.isdir("/dev/shm") else None)
        os.environ["ROTORBUS_DIR"] = own_dir
    load_start = os.getloadavg()[0]
    codec = Codec()
    costs = codec_costs(codec)
    os.environ["ROTORBUS_BUSY_POLL_US"] = "0"
    results = {"sleeping, any CPU": run_variant("free", args, codec)}
    os.environ["ROTORBUS_BUSY_POLL_US"] = "200"
    results["busy-poll 200 us, any CPU"] = run_variant("spin", args, codec)
    os.environ["ROTORBUS_BUSY_POLL_US"] = "0"
    cpu = pin_current_process()
    results[f"sleeping, both pinned to CPU {cpu}"] = run_variant("pinned", args, codec)
    command = "python benchmarks/bench_bus_latency.py " + " ".join(
        a for a in (argv if argv is not None else sys.argv[1:]))
    text = report(results, costs, args, command.strip(), (load_start, os.getloadavg()[0]))
    print(text)
    if args.output is not None:
        args.output.write_text(text + "\n", encoding="utf-8")
    if own_dir is not None:  # the last bus of each channel removed its ring
        Path(own_dir).rmdir()
    return 0


if __name__ == "__main__":
    sys.exit(main())
