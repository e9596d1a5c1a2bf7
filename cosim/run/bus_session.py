"""The exchange over the bus: the master's side of one run's CAN session, from opening the bus to the last frame.

:class:`BusSession` opens the bus (a private rotorbus channel unless one is named), wraps it in the fault-
injecting :class:`cosim.run.tapbus.TapBus`, starts the controller process (or pairs with an external
controller already on the bus), routes every frame into the log's /can channel and hands the loop a
:class:`cosim.run.exchange.BusExchange`. On exit it stops the controller, sends PlantStatus STOP, drains
the bus (so the controller's last status frame is logged) and closes everything, on every exit path.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time

from cosim.errors import RunError
from cosim.log.frames import FrameLog, attach_log
from cosim.run.exchange import BusExchange
from cosim.run.setup import RunConfig
from cosim.run.tapbus import TapBus


def busy_poll(cfg: RunConfig) -> tuple[dict, dict[str, str] | None]:
    """Bus keyword arguments of the master and the controller's environment for ``cfg.busy_poll_us``.

    Only the embedded bus in lock-step spins: there both ends wait for each other every sample, and a
    sleeping process on a VM takes tens of microseconds to wake. A busy-poll set in the python-can config
    (``busy_poll_us``) or ``$ROTORBUS_BUSY_POLL_US`` takes precedence.
    """
    from buscontract.affinity import busy_poll_budget_us
    from buscontract.busconfig import resolve_bus_config
    from buscontract.rotorbus import ENV_BUSY_POLL

    try:
        config = resolve_bus_config(cfg.bus_interface, cfg.bus_channel)
    except Exception:  # noqa: BLE001 - open_bus reports a bad configuration with its reason
        return {}, None
    if cfg.mode != "lockstep" or config.get("interface") != "rotorbus" or "busy_poll_us" in config \
            or ENV_BUSY_POLL in os.environ:
        return {}, None
    us = busy_poll_budget_us(cfg.busy_poll_us, spinners=2)  # master and controller: 0 unless each has a CPU
    env = dict(os.environ)
    env[ENV_BUSY_POLL] = repr(us)
    return {"busy_poll_us": us}, env


def wait_for_controller(link, controller, timeout_s: float, pair: bool = False) -> None:
    """Wait for the controller's first status frame, following the child: if it exits, say why at once.

    ``controller`` None: an external controller, found by asking the bus for a free one (``pair``).
    """
    from buscontract.endpoint import ContractMismatchError

    deadline = time.monotonic() + timeout_s
    while True:
        proc = None if controller is None else controller.proc
        if proc is not None and proc.poll() is not None:
            try:
                _out, err = proc.communicate(timeout=2.0)
            except Exception:  # noqa: BLE001 - the reason is best effort; the exit code is certain
                err = b""
            lines = [ln.strip() for ln in (err or b"").decode(errors="replace").splitlines() if ln.strip()]
            why = lines[-1] if lines else "no message"
            raise RunError(f"the controller exited with code {proc.returncode} before it was ready: {why}")
        left = deadline - time.monotonic()
        if left <= 0:
            if controller is None:
                raise RunError(f"no free controller answered the pairing request within {timeout_s:g} s "
                               "(is it running on this bus and channel, unbound? raise --controller-start-timeout)")
            raise RunError(f"no ControllerStatus frame within {timeout_s:g} s although the controller process "
                           "runs (a slow target? raise --controller-start-timeout)")
        try:
            link.wait_for_controller(min(0.25, left), pair=pair)
            return
        except TimeoutError:
            continue
        except ContractMismatchError as exc:
            raise RunError(str(exc)) from None


def drain(tap: TapBus, frames: FrameLog | None = None, quiet_s: float = 0.2, max_s: float = 2.0,
          clock=time.monotonic) -> int:
    """Receive (and so log) what is still on the bus until it is quiet for ``quiet_s``, for ``max_s`` at most.

    The bound matters on a shared bus: another node sending more often than ``quiet_s`` would
    otherwise hold the end of the run forever.
    """
    n = 0
    deadline = clock() + max_s
    try:
        while (left := deadline - clock()) > 0 and tap.recv(min(quiet_s, left)) is not None:
            n += 1
    finally:
        if frames is not None:
            frames.flush()
    return n


def status_dict(status) -> dict:
    """A ControllerStatus frame's counters as the controller's statistics (an external controller's, which the
    master cannot ask for its exit statistics); {} when none came."""
    if status is None:
        return {}
    return {"source": "last ControllerStatus frame", "state": status.state.name, "mode": status.mode.name,
            "frames_received": status.frames_received, "frames_sent": status.frames_sent,
            "rejected": {"dlc": status.rejected_dlc, "unknown_id": status.rejected_id, "crc": status.rejected_crc,
                         "counter": status.rejected_counter, "format": status.rejected_format},
            "lost_frames": status.lost_frames, "deadline_misses": status.deadline_misses,
            "watchdog_trips": status.watchdog_trips, "last_sample_index": status.last_sample_index,
            "control_samples": status.control_samples, "saturation_duty": list(status.saturation_duty),
            "frames_ignored": status.frames_ignored, "session": f"0x{status.session:04X}",
            "contract_version": status.contract_version}


class BusSession:
    """One run's CAN session (use as a context manager); ``exchange`` is what the loop talks to.

    ``log``: the run's :class:`cosim.log.writer.RunLog` (None: frames are not logged); ``reference`` and
    ``detail``: the first chunk's /reference message values and run_started text (:func:`attach_log`).
    After the ``with`` block: ``stats`` (the controller's exit statistics), :meth:`report` and ``warnings``.
    """

    def __init__(self, cfg: RunConfig, log, reference: tuple, detail: str) -> None:
        self.cfg = cfg
        self.log = log
        self.reference = reference
        self.detail = detail
        self.warnings: list[str] = []
        self.stats: dict = {}
        self.frames: FrameLog | None = None
        self.exchange: BusExchange | None = None
        self._stack = contextlib.ExitStack()

    def __enter__(self) -> BusSession:
        try:
            self._open()
        except BaseException:
            self._stack.close()
            raise
        return self

    def _open(self) -> None:
        from buscontract.busconfig import open_bus, plan_run_bus
        from buscontract.endpoint import PlantLink, foreign_traffic_warning
        from controller.launch import ControllerProcess
        from controller.options import ControllerOptions

        cfg = self.cfg
        from buscontract.realtime import realtime_grant

        priority = cfg.scheduling_priority
        cpus = sorted(os.sched_getaffinity(0))
        # real time: the master and the controller each on a CPU of its own, where there are two
        master_cpu, ctrl_cpu = (cpus[0], cpus[1]) if cfg.mode == "realtime" and len(cpus) >= 2 else (None, None)
        self.grant = realtime_grant(priority)  # before the bus opens: it sizes its busy-poll by it
        self._stack.callback(self.grant.restore)
        self._master_cpu = master_cpu
        bus_kwargs, ctrl_env = busy_poll(cfg)
        try:
            self.plan = plan_run_bus(cfg.bus_interface, cfg.bus_channel)  # a private channel unless one is named
            raw_bus = open_bus(self.plan.interface, self.plan.channel, **bus_kwargs)
        except Exception as exc:
            raise RunError(f"cannot open the CAN bus: {exc}") from None
        self.tap = tap = TapBus(raw_bus, on_frame=lambda msg, rx: None, faults=cfg.faults)
        self._stack.callback(tap.shutdown)
        self.link = link = PlantLink(tap, sample_rate=cfg.sample_rate_hz)
        if not self.plan.private and (line := foreign_traffic_warning(link.listen(0.25))):
            print(f"rotor-cosim run: warning: {line}", file=sys.stderr)
            self.warnings.append(line)
        options = ControllerOptions(cfg.law, mode=cfg.mode, watchdog_timeout=cfg.watchdog_timeout_s,
                                    bus_interface=self.plan.interface, bus_channel=self.plan.channel,
                                    session=link.session, rt_priority=priority, cpu=ctrl_cpu)
        self.controller = None if cfg.external_controller else ControllerProcess(options, env=ctrl_env)
        if self.log is not None:
            self.frames = attach_log(self.log, tap, self.reference, self.detail)
        self._stack.callback(self._close)
        if self.controller is not None:
            self.controller.start()  # before the master pins itself: the child inherits its CPU set
        if self._master_cpu is not None:
            pin = realtime_grant(None, self._master_cpu)
            self._stack.callback(pin.restore)
            self.grant.cpu, self.grant.requested_cpu, self.grant.pinned = pin.cpu, pin.requested_cpu, pin.pinned
            self.grant.notes += pin.notes
        try:
            wait_for_controller(link, self.controller, cfg.controller_start_timeout_s, pair=cfg.external_controller)
        except KeyboardInterrupt:  # Ctrl-C before the loop (which handles it itself) still says so
            if self.log is not None:
                self.log.write("/events", 0.0, 0.0, "interrupted", "SIGINT while waiting for the controller")
            raise
        alive = None if self.controller is None else self.controller.alive
        self.exchange = BusExchange(link, mode=cfg.mode, command_timeout_s=cfg.command_timeout_s,
                                    controller_alive=alive)

    def _close(self) -> None:
        if self.controller is not None:
            self.stats = self._stop_controller()
        else:  # an external controller: what its last ControllerStatus said
            self.stats = status_dict(self.link.last_status)
        with contextlib.suppress(Exception):  # a bus that failed during the run is reported by then
            self.link.finish()  # PlantStatus STOP: an external controller ends its session
        drain(self.tap, self.frames)  # the controller's last status frame is logged too

    def _stop_controller(self) -> dict:
        """Stop the controller process and log its exit at the time of the newest logged message."""
        controller = self.controller
        if self.frames is not None:
            self.frames.flush()
        if controller.proc is None:
            return {}
        alive = controller.proc.poll() is None
        try:
            stats = controller.stop(timeout=10.0) if alive else {}
        except Exception as exc:  # noqa: BLE001 - a controller that hangs on SIGTERM is killed below
            stats = {"error": str(exc)}
        if controller.proc.poll() is None:
            controller.proc.kill()
            controller.proc.wait(timeout=10)
        if self.log is not None and self.frames is not None:
            t = self.frames.t
            self.log.write("/events", t, t, "controller_exit",
                           f"exit code {controller.proc.returncode}" + ("" if alive else " (died during the run)"))
        return stats

    def __exit__(self, *exc) -> None:
        self._stack.close()

    def scheduling(self) -> dict:
        """What the OS granted the master (SCHED_FIFO, its CPU) and the controller, for the summary."""
        from buscontract.realtime import kernel_preemption

        return {"master": self.grant.to_dict(), "controller": self.stats.get("scheduling"),
                "kernel_preemption": kernel_preemption()}

    def report(self, missed_commands: int) -> dict:
        """The bus part of the run summary (frames, faults injected, session, foreign traffic)."""
        from buscontract.endpoint import foreign_traffic_warning

        if self.link.foreign_frames and (line := foreign_traffic_warning(self.link.foreign_sessions)):
            self.warnings.append(f"during the run: {line}")
        return {"frames_tx": self.tap.frames_tx, "frames_rx": self.tap.frames_rx, "missed_commands": missed_commands,
                "injected": self.tap.counts.to_dict(), **self.link.bus_report(), "spec": self.plan.spec,
                "private_channel": self.plan.private}
