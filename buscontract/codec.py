"""Encode/decode contract frames with cantools, with our own range checks and E2E P05."""

from __future__ import annotations

from enum import IntEnum, StrEnum

import can

from buscontract import e2e
from buscontract.bitlayout import FrameLayout
from buscontract.messages import (
    Command,
    ControllerMode,
    ControllerState,
    ControllerStatus,
    Measurement,
    Payload,
    PlantState,
    PlantStatus,
)
from buscontract.spec import (
    COMMAND,
    CONTROLLER_STATUS,
    MEASUREMENT,
    PLANT_STATUS,
    Contract,
    FrameSpec,
)

_U32 = 0xFFFFFFFF


class RejectReason(StrEnum):
    """Why a received frame was dropped."""

    DLC = "dlc"
    UNKNOWN_ID = "unknown_id"
    CRC = "crc"
    COUNTER = "counter"
    FORMAT = "format"


class FrameRejected(Exception):
    """A received frame failed a contract check."""

    def __init__(self, reason: RejectReason, detail: str) -> None:
        super().__init__(f"{reason.value}: {detail}")
        self.reason = reason
        self.detail = detail


class SignalRangeError(ValueError):
    """A value to encode lies outside its DBC signal range (or is not finite)."""

    def __init__(self, frame: str, signal: str, value: object, lo: float, hi: float) -> None:
        super().__init__(
            f"{frame}.{signal} = {value!r} is outside the allowed range [{lo:g}, {hi:g}]"
        )
        self.frame = frame
        self.signal = signal
        self.value = value


class Codec:
    """Stateless codec for the four contract frames.

    ``encode_*`` validate every value against the DBC range (raising
    :class:`SignalRangeError`), pack the bits as cantools ``encode(strict=False)`` would
    (by :mod:`buscontract.bitlayout`, which the tests hold to cantools bit for bit) and
    apply the E2E profile 5 CRC for the given counter.
    :meth:`validate` checks format, DLC and CRC of a received frame; :meth:`decode`
    turns its payload into the typed dataclass.
    """

    def __init__(self, contract: Contract | None = None) -> None:
        self.contract = contract if contract is not None else Contract.load()
        self.measurement = self.contract.frames[MEASUREMENT]
        self.command = self.contract.frames[COMMAND]
        self.plant_status = self.contract.frames[PLANT_STATUS]
        self.controller_status = self.contract.frames[CONTROLLER_STATUS]
        self._by_id: dict[int, FrameSpec] = {f.frame_id: f for f in self.contract.frames.values()}
        self._ranges: dict[tuple[str, str], tuple[float, float]] = {
            (f.name, s.name): (s.minimum, s.maximum)
            for f in self.contract.frames.values()
            for s in f.signals
        }
        self._by_type: dict[type, FrameSpec] = {
            Measurement: self.measurement,
            Command: self.command,
            PlantStatus: self.plant_status,
            ControllerStatus: self.controller_status,
        }
        self._layouts: dict[str, FrameLayout] = {}
        for spec in self.contract.frames.values():
            e2e.self_check(spec.length, spec.data_id)
            self._layouts[spec.name] = FrameLayout(spec.message)

    # ---------------------------------------------------------------- helpers
    def spec_for_id(self, frame_id: int) -> FrameSpec | None:
        """The frame spec with this standard id, or None."""
        return self._by_id.get(frame_id)

    def spec_of(self, payload: Payload) -> FrameSpec:
        """The frame spec that carries this payload type."""
        try:
            return self._by_type[type(payload)]
        except KeyError:
            raise TypeError(f"not a bus contract payload: {type(payload).__name__}") from None

    def _check(self, frame: str, signal: str, value: float) -> float:
        lo, hi = self._ranges[(frame, signal)]
        if not lo <= value <= hi:
            raise SignalRangeError(frame, signal, value, lo, hi)
        return value

    def _check_index(self, frame: str, signal: str, value: int) -> int:
        if int(value) != value:
            raise SignalRangeError(frame, signal, value, 0, _U32)
        return int(self._check(frame, signal, value))

    def _finish(self, spec: FrameSpec, values: dict[str, float], counter: int) -> bytearray:
        values[spec.counter_signal] = counter & 0xFF
        values[spec.crc_signal] = 0
        payload = self._layouts[spec.name].pack(values)  # = spec.message.encode(values, strict=False)
        return e2e.apply_profile5(payload, spec.data_id)

    # ---------------------------------------------------------------- encoders
    def encode_measurement(self, m: Measurement, counter: int,
                           session: int | None = None) -> bytearray:
        """Payload of a PlantMeasurement frame."""
        f = MEASUREMENT
        values = {
            "SampleIndex": self._check_index(f, "SampleIndex", m.sample_index),
            "UyfBearing1": self._check(f, "UyfBearing1", m.u_yf[0]),
            "UyfBearing2": self._check(f, "UyfBearing2", m.u_yf[1]),
            "ShaftSpeed": self._check(f, "ShaftSpeed", m.shaft_speed),
            "MeasSession": self._check_index(f, "MeasSession", m.session if session is None else session),
        }
        return self._finish(self.measurement, values, counter)

    def encode_command(self, c: Command, counter: int,
                       session: int | None = None) -> bytearray:
        """Payload of an ActuatorCommand frame."""
        f = COMMAND
        values = {
            "SampleIndexEcho": self._check_index(f, "SampleIndexEcho", c.sample_index),
            "ForceActuator1": self._check(f, "ForceActuator1", c.force[0]),
            "ForceActuator2": self._check(f, "ForceActuator2", c.force[1]),
            "SaturatedActuator1": 1 if c.saturated[0] else 0,
            "SaturatedActuator2": 1 if c.saturated[1] else 0,
            "Failsafe": 1 if c.failsafe else 0,
            "CmdSession": self._check_index(f, "CmdSession", c.session if session is None else session),
        }
        return self._finish(self.command, values, counter)

    def encode_plant_status(self, s: PlantStatus, counter: int,
                            session: int | None = None) -> bytearray:
        """Payload of a PlantStatus frame."""
        f = PLANT_STATUS
        values = {
            "PlantState": int(PlantState(s.state)),
            "PlantSampleRate": self._check(f, "PlantSampleRate", s.sample_rate),
            "PlantSampleIndex": self._check_index(f, "PlantSampleIndex", s.sample_index),
            "PlantSession": self._check_index(f, "PlantSession", s.session if session is None else session),
            "PlantContractVersion": self._check_index(f, "PlantContractVersion",
                                                      s.contract_version),
            "PairRequest": 1 if s.pair_request else 0,
        }
        return self._finish(self.plant_status, values, counter)

    def encode_controller_status(self, s: ControllerStatus, counter: int,
                                 session: int | None = None) -> bytearray:
        """Payload of a ControllerStatus frame; counts are sent modulo 2**32."""
        f = CONTROLLER_STATUS
        values = {
            "CtrlState": int(ControllerState(s.state)),
            "CtrlMode": int(ControllerMode(s.mode)),
            "FramesReceived": s.frames_received & _U32,
            "FramesSent": s.frames_sent & _U32,
            "RejectedDlc": s.rejected_dlc & _U32,
            "RejectedId": s.rejected_id & _U32,
            "RejectedCrc": s.rejected_crc & _U32,
            "RejectedCounter": s.rejected_counter & _U32,
            "RejectedFormat": s.rejected_format & _U32,
            "LostFrames": s.lost_frames & _U32,
            "DeadlineMisses": s.deadline_misses & _U32,
            "WatchdogTrips": s.watchdog_trips & _U32,
            "LastSampleIndex": s.last_sample_index & _U32,
            "SaturationDuty1": self._check(f, "SaturationDuty1", s.saturation_duty[0]),
            "SaturationDuty2": self._check(f, "SaturationDuty2", s.saturation_duty[1]),
            "FramesIgnored": s.frames_ignored & _U32,
            "ControlSamples": s.control_samples & _U32,
            "CtrlSession": self._check_index(f, "CtrlSession", s.session if session is None else session),
            "CtrlContractVersion": self._check_index(f, "CtrlContractVersion",
                                                     s.contract_version),
        }
        return self._finish(self.controller_status, values, counter)

    def encode(self, payload: Payload, counter: int,
               session: int | None = None) -> tuple[FrameSpec, bytearray]:
        """Encode any payload dataclass (``session`` overrides its own); returns spec and bytes."""
        if isinstance(payload, Measurement):
            return self.measurement, self.encode_measurement(payload, counter, session)
        if isinstance(payload, Command):
            return self.command, self.encode_command(payload, counter, session)
        if isinstance(payload, PlantStatus):
            return self.plant_status, self.encode_plant_status(payload, counter, session)
        if isinstance(payload, ControllerStatus):
            return self.controller_status, self.encode_controller_status(payload, counter, session)
        raise TypeError(f"not a bus contract payload: {type(payload).__name__}")

    @staticmethod
    def to_message(spec: FrameSpec, data: bytes | bytearray) -> can.Message:
        """Wrap an encoded payload in a python-can Message with the contract's flags."""
        return can.Message(
            arbitration_id=spec.frame_id,
            is_extended_id=spec.is_extended,
            is_fd=spec.is_fd,
            bitrate_switch=spec.bitrate_switch,
            data=data,
            check=False,
        )

    # ---------------------------------------------------------------- receive side
    def validate(self, msg: can.Message) -> FrameSpec:
        """Check format, id, DLC and CRC of a received frame; raise FrameRejected."""
        if msg.is_error_frame or msg.is_remote_frame:
            raise FrameRejected(RejectReason.FORMAT, "error or remote frame")
        spec = None if msg.is_extended_id else self._by_id.get(msg.arbitration_id)
        if spec is None:
            kind = "extended" if msg.is_extended_id else "standard"
            raise FrameRejected(
                RejectReason.UNKNOWN_ID, f"{kind} id 0x{msg.arbitration_id:X} not in contract"
            )
        data = msg.data
        if len(data) != spec.length:
            raise FrameRejected(
                RejectReason.DLC, f"{spec.name}: {len(data)} bytes, expected {spec.length}"
            )
        if msg.is_fd != spec.is_fd:
            raise FrameRejected(RejectReason.FORMAT, f"{spec.name}: FD flag {msg.is_fd}")
        if not e2e.check_profile5(data, spec.data_id):
            raise FrameRejected(RejectReason.CRC, f"{spec.name}: E2E CRC mismatch")
        return spec

    def status_mismatch(self, msg: can.Message) -> str | None:
        """Why a status frame with a valid E2E CRC speaks another contract version (else None).

        A PlantStatus or ControllerStatus frame whose CRC is right for its data id but whose
        length or ``...ContractVersion`` differs from this DBC's comes from a node built on
        another contract version; the start-up checks report it in one line.
        """
        spec = None if msg.is_extended_id else self._by_id.get(msg.arbitration_id)
        if spec is None or spec.name not in (PLANT_STATUS, CONTROLLER_STATUS):
            return None
        data = msg.data
        if len(data) < 4 or not e2e.check_profile5(data, spec.data_id):
            return None
        ours = self.contract.version
        if len(data) != spec.length:
            return (f"{spec.name} frame of {len(data)} bytes: the sender speaks another bus "
                    f"contract version (this side: version {ours}, {spec.length} bytes)")
        field = "PlantContractVersion" if spec.name == PLANT_STATUS else "CtrlContractVersion"
        theirs = int(self._layouts[spec.name].unpack(data)[field])
        if theirs != ours:
            shown = f"version {theirs}" if theirs else "version 1 (unversioned)"
            return f"the sender of {spec.name} speaks bus contract {shown}, this side version {ours}"
        return None

    def decode(self, spec: FrameSpec, data: bytes | bytearray) -> Payload:
        """Decode a validated payload into its dataclass."""
        v = self._layouts[spec.name].unpack(data)  # = spec.message.decode(data, decode_choices=False)
        name = spec.name
        if name == MEASUREMENT:
            return Measurement(
                sample_index=int(v["SampleIndex"]),
                u_yf=(float(v["UyfBearing1"]), float(v["UyfBearing2"])),
                shaft_speed=float(v["ShaftSpeed"]),
                session=int(v["MeasSession"]),
            )
        if name == COMMAND:
            return Command(
                sample_index=int(v["SampleIndexEcho"]),
                force=(float(v["ForceActuator1"]), float(v["ForceActuator2"])),
                saturated=(bool(v["SaturatedActuator1"]), bool(v["SaturatedActuator2"])),
                failsafe=bool(v["Failsafe"]),
                session=int(v["CmdSession"]),
            )
        if name == PLANT_STATUS:
            return PlantStatus(
                state=_enum(PlantState, v["PlantState"], name),
                sample_rate=float(v["PlantSampleRate"]),
                sample_index=int(v["PlantSampleIndex"]),
                session=int(v["PlantSession"]),
                contract_version=int(v["PlantContractVersion"]),
                pair_request=bool(v["PairRequest"]),
            )
        return ControllerStatus(
            state=_enum(ControllerState, v["CtrlState"], name),
            mode=_enum(ControllerMode, v["CtrlMode"], name),
            frames_received=int(v["FramesReceived"]),
            frames_sent=int(v["FramesSent"]),
            rejected_dlc=int(v["RejectedDlc"]),
            rejected_id=int(v["RejectedId"]),
            rejected_crc=int(v["RejectedCrc"]),
            rejected_counter=int(v["RejectedCounter"]),
            rejected_format=int(v["RejectedFormat"]),
            lost_frames=int(v["LostFrames"]),
            deadline_misses=int(v["DeadlineMisses"]),
            watchdog_trips=int(v["WatchdogTrips"]),
            last_sample_index=int(v["LastSampleIndex"]),
            saturation_duty=(float(v["SaturationDuty1"]), float(v["SaturationDuty2"])),
            frames_ignored=int(v["FramesIgnored"]),
            control_samples=int(v["ControlSamples"]),
            session=int(v["CtrlSession"]),
            contract_version=int(v["CtrlContractVersion"]),
        )



def _enum(cls: type[IntEnum], raw: float, frame: str) -> IntEnum:
    try:
        return cls(int(raw))
    except ValueError:
        raise FrameRejected(
            RejectReason.FORMAT, f"{frame}: {cls.__name__} value {int(raw)} undefined"
        ) from None
