"""The DBC bus contract: load it once and describe each frame."""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources

import cantools
from cantools.database.can import Database
from cantools.database.can import Message as DbcMessage

#: Frame names in the DBC, used as keys everywhere else.
MEASUREMENT = "PlantMeasurement"
PLANT_STATUS = "PlantStatus"
COMMAND = "ActuatorCommand"
CONTROLLER_STATUS = "ControllerStatus"

#: DBC database attribute holding the bus contract version (both sides check it at start-up).
VERSION_ATTRIBUTE = "BusContractVersion"

#: Nodes in the DBC.
PLANT_NODE = "PLANT"
CONTROLLER_NODE = "CTRL"


@dataclass(frozen=True)
class SignalSpec:
    """Scaling and range of one signal, read from the DBC."""

    name: str
    start: int
    length: int
    signed: bool
    scale: float
    offset: float
    minimum: float
    maximum: float
    unit: str

    @property
    def quantization(self) -> float:
        """Size of one raw step in physical units."""
        return abs(self.scale)


@dataclass(frozen=True)
class FrameSpec:
    """One frame of the contract: id, size, FD flags, E2E parameters, signals."""

    name: str
    frame_id: int
    length: int
    is_extended: bool
    is_fd: bool
    bitrate_switch: bool
    sender: str
    e2e_profile: str
    data_id: int
    counter_signal: str
    crc_signal: str
    session_signal: str
    cycle_time: float
    signals: tuple[SignalSpec, ...]
    message: DbcMessage

    def signal(self, name: str) -> SignalSpec:
        """Return the named signal's spec (KeyError if absent)."""
        for sig in self.signals:
            if sig.name == name:
                return sig
        raise KeyError(f"frame {self.name} has no signal {name}")


def load_database() -> Database:
    """Load the packaged ``rotor.dbc``."""
    text = resources.files("buscontract").joinpath("rotor.dbc").read_text(encoding="utf-8")
    return cantools.database.load_string(text, database_format="dbc")


def _attr(msg: DbcMessage, name: str, default: object) -> object:
    attrs = msg.dbc.attributes if msg.dbc is not None else {}
    if name in attrs:
        return attrs[name].value
    return default


def _frame_spec(msg: DbcMessage) -> FrameSpec:
    signals = tuple(
        SignalSpec(
            name=s.name,
            start=s.start,
            length=s.length,
            signed=s.is_signed,
            scale=float(s.scale),
            offset=float(s.offset),
            minimum=float(s.minimum),
            maximum=float(s.maximum),
            unit=s.unit or "",
        )
        for s in msg.signals
    )
    crc = next(s.name for s in signals if s.name.endswith("Crc"))
    counter = next(s.name for s in signals if s.name.endswith("Counter"))
    session = next((s.name for s in signals if s.name.endswith("Session")), None)
    if session is None:
        raise ValueError(f"frame {msg.name}: every contract frame needs a ...Session signal")
    by_name = {s.name: s for s in signals}
    if (by_name[crc].start, by_name[crc].length) != (0, 16) or (
        by_name[counter].start,
        by_name[counter].length,
    ) != (16, 8):
        raise ValueError(f"frame {msg.name}: E2E P05 needs CRC in bits 0-15, counter in 16-23")
    profile = str(_attr(msg, "E2EProfile", "P05"))
    if profile != "P05":
        raise ValueError(f"frame {msg.name}: only E2E profile P05 is supported, got {profile}")
    return FrameSpec(
        name=msg.name,
        frame_id=msg.frame_id,
        length=msg.length,
        is_extended=msg.is_extended_frame,
        is_fd=msg.is_fd,
        bitrate_switch=bool(int(_attr(msg, "CANFD_BRS", 0))),  # type: ignore[arg-type]
        sender=msg.senders[0],
        e2e_profile=profile,
        data_id=int(_attr(msg, "E2EDataId", 0)),  # type: ignore[arg-type]
        counter_signal=counter,
        crc_signal=crc,
        session_signal=session,
        cycle_time=float(_attr(msg, "GenMsgCycleTime", 0)) / 1000.0,  # type: ignore[arg-type]
        signals=signals,
        message=msg,
    )


@dataclass(frozen=True)
class Contract:
    """All frames of the bus contract, by name and by arbitration id, and its version."""

    database: Database
    frames: dict[str, FrameSpec]
    version: int

    @classmethod
    def load(cls) -> Contract:
        """Load the packaged DBC."""
        db = load_database()
        frames = {m.name: _frame_spec(m) for m in db.messages}
        for name in (MEASUREMENT, PLANT_STATUS, COMMAND, CONTROLLER_STATUS):
            if name not in frames:
                raise ValueError(f"rotor.dbc lacks frame {name}")
        attrs = db.dbc.attributes if db.dbc is not None else {}
        if VERSION_ATTRIBUTE not in attrs:
            raise ValueError(f"rotor.dbc lacks the database attribute {VERSION_ATTRIBUTE}")
        return cls(database=db, frames=frames, version=int(attrs[VERSION_ATTRIBUTE].value))

    def by_id(self, frame_id: int) -> FrameSpec | None:
        """Frame spec for a (standard) arbitration id, or None."""
        for spec in self.frames.values():
            if spec.frame_id == frame_id:
                return spec
        return None

    def sent_by(self, node: str) -> tuple[FrameSpec, ...]:
        """Frames whose sender is ``node``."""
        return tuple(f for f in self.frames.values() if f.sender == node)
