"""The controller exchange of one sample, behind one small interface (:class:`Exchange`).

:class:`BusExchange` talks to the controller process over CAN through the master's ``PlantLink``;
:class:`InProcessExchange` runs the codec and ``controller.core`` in this process, bit for bit the
same numbers (every value still goes through the DBC codec's encode/decode).
"""

from __future__ import annotations

from typing import Protocol

from buscontract.messages import Command, ControllerStatus, Measurement


class Exchange(Protocol):
    """One controller sample: the measurement out, the command back."""

    last_status: ControllerStatus | None

    def send(self, meas: Measurement, t: float) -> None:
        """Send the measurement of sample ``meas.sample_index`` taken at simulated time ``t``.

        Raises ``buscontract.codec.SignalRangeError`` when a value does not fit its DBC range.
        """

    def receive(self, meas: Measurement) -> Command | None:
        """Lock-step: the command answering ``meas`` (TimeoutError when it is later than the command timeout)."""

    def poll(self) -> list[Command]:
        """Real time: every command that arrived since the last poll, without waiting (failsafe ones included)."""

    def alive(self) -> bool:
        """False once the controller is known to be gone."""


class BusExchange:
    """The controller process over CAN, through the master's ``PlantLink``."""

    def __init__(self, link, *, mode: str, command_timeout_s: float, controller_alive=None) -> None:
        self.link = link
        self.mode = mode
        self.timeout = command_timeout_s
        self._alive = controller_alive

    @property
    def last_status(self) -> ControllerStatus | None:
        return self.link.last_status

    def send(self, meas: Measurement, t: float) -> None:
        self.link.send_measurement(meas)

    def receive(self, meas: Measurement) -> Command | None:
        return self.link.wait_command(meas.sample_index, timeout=self.timeout)

    def poll(self) -> list[Command]:
        link, out = self.link, []
        while True:
            payload = link.endpoint.receive(0.0)
            if payload is None:
                return out
            if isinstance(payload, Command):
                if payload.failsafe:
                    link.unsolicited += 1  # the controller's watchdog: not a sample's answer
                    link.last_unsolicited = payload
                out.append(payload)
            elif isinstance(payload, ControllerStatus):
                link.last_status = payload

    def alive(self) -> bool:
        return self._alive is None or bool(self._alive())


class InProcessExchange:
    """The controller core in this process; every value still goes through the DBC codec's encode/decode."""

    last_status = None

    def __init__(self, law, codec=None) -> None:
        """``law``: a :class:`controller.law.ControlLaw` (its sample rate included)."""
        from buscontract.codec import Codec
        from controller.core import ControllerCore, CoreConfig, Mode

        self.codec = codec or Codec()
        self.core = ControllerCore(CoreConfig(law, Mode.LOCKSTEP))
        self._answer: Command | None = None

    def command_for(self, meas: Measurement, t: float) -> Command | None:
        """The core's command for a measurement as it arrives over the wire (DBC quantization, range check)."""
        c = self.codec
        return self.core.on_measurement(c.decode(c.measurement, c.encode_measurement(meas, 0)), t)

    def frame_of(self, cmd: Command, counter: int) -> bytes:
        """The command frame's payload with E2E ``counter``."""
        return bytes(self.codec.encode_command(cmd, counter))

    def send(self, meas: Measurement, t: float) -> None:
        cmd = self.command_for(meas, t)
        self._answer = None if cmd is None else self.codec.decode(self.codec.command,
                                                                 self.frame_of(cmd, meas.sample_index & 0xFF))

    def receive(self, meas: Measurement) -> Command | None:
        return self._answer

    def poll(self) -> list[Command]:
        raise NotImplementedError("the in-process controller runs in lock-step only")

    def alive(self) -> bool:
        return True
