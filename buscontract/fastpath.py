"""The compiled per-frame path: which path a bus and an endpoint take, and the checks that allow it.

``buscontract._fastpath`` (C, built by setup.py at ``pip install -e .``) does a frame's whole journey in one
call each way: ``Link.send`` encodes a hot frame (PlantMeasurement, ActuatorCommand), protects it (E2E
profile 5) and appends it to the ring; ``Link.receive`` takes the next frame from the ring, validates it
(format, id, DLC, CRC), checks session and counter and decodes it. The pure-Python path (``codec``,
``ring``, python-can ``Message``) stays the oracle and the fallback; the tests hold the two to each other
bit for bit.

Which path is taken:

* A ``RotorBus`` uses the compiled ring (``bus.frame_path == "compiled"``) when the extension is built and
  ``$ROTORBUS_FRAME_PATH`` (or the bus's ``frame_path`` argument) is not ``"python"``. Such a bus also
  carries raw frames: ``send_frame(Frame)`` / ``recv_frame(timeout)`` (no python-can ``Message``).
* An ``Endpoint`` uses the compiled codec when its bus carries raw frames (:func:`frame_bus`) and its codec
  is the packaged contract the extension was generated from (:func:`contract_mismatch`). It calls the ring
  directly (``Link.fused``) only when the bus is a ``RotorBus`` itself; through a wrapper such as
  ``cosim.run.tapbus.TapBus`` every frame goes through the wrapper's ``send_frame``/``recv_frame``, so fault
  injection and frame logging see all of them. Other interfaces (socketcan, virtual, ...) keep the
  generic path.

``$ROTORBUS_FRAME_PATH``: ``python`` (never compile), ``compiled`` (a RotorBus fails to open without the
extension), unset or ``auto`` (compiled when available).
"""

from __future__ import annotations

import hashlib
import os
from importlib import resources
from typing import Any

try:
    from buscontract import _fastpath as _c
except ImportError as _exc:  # not built: no compiler at install time, or not Linux on x86-64
    _c = None
    _MISSING = f"the C extension buscontract._fastpath is not built ({_exc}); reinstall with a C compiler " \
               "(pip install -e .)"
else:
    _MISSING = None

ENV_FRAME_PATH = "ROTORBUS_FRAME_PATH"
PATHS = ("auto", "python", "compiled")
COMPILED, PYTHON = "compiled", "python"

#: the compiled frame type (None without the extension)
Frame: Any = _c.Frame if _c is not None else None

_dbc_checked: str | None | bool = False  # False: not checked yet; None: matches; str: why not


def _dbc_mismatch() -> str | None:
    """Why the extension's codec does not follow the packaged rotor.dbc (None when it does)."""
    global _dbc_checked
    if _dbc_checked is False:
        text = resources.files("buscontract").joinpath("rotor.dbc").read_bytes()
        digest = hashlib.sha256(text).hexdigest()
        _dbc_checked = None if digest == _c.DBC_SHA256 else (
            f"the compiled codec was generated from another rotor.dbc (sha256 {_c.DBC_SHA256[:12]}..., the "
            f"packaged one is {digest[:12]}...): regenerate (make c-codec) and rebuild (pip install -e .)")
    return _dbc_checked


def unavailable() -> str | None:
    """None when the compiled path can be used on this machine, else the reason."""
    if _c is None:
        return _MISSING
    from buscontract import ring

    return ring.supported() or _dbc_mismatch()


def requested(value: str | None = None) -> str:
    """The frame path asked for: ``value`` (a bus argument), else ``$ROTORBUS_FRAME_PATH``, else auto."""
    source = "frame_path"
    if value is None:
        value = os.environ.get(ENV_FRAME_PATH) or "auto"
        source = f"${ENV_FRAME_PATH}"
    if value not in PATHS:
        raise ValueError(f"{source} must be one of {', '.join(PATHS)}, got {value!r}")
    return value


def choose(value: str | None = None) -> tuple[str, str | None]:
    """The path a new RotorBus takes and, when it is the Python one, why. ValueError when
    ``compiled`` is asked for and cannot be had."""
    asked = requested(value)
    if asked == PYTHON:
        return PYTHON, "asked for (frame_path / $ROTORBUS_FRAME_PATH = python)"
    why = unavailable()
    if why is not None and asked == COMPILED:
        raise ValueError(f"the compiled frame path was asked for but {why}")
    return (PYTHON, why) if why is not None else (COMPILED, None)


def open_port(ring, bus_id: int, receive_own: bool, channel: object, error: type[Exception], on_lost,
              busy_poll_s: float, spin_duty: float):
    """The C data path over a :class:`buscontract.ring.Ring`'s mapping (which keeps the file's lifetime;
    open it with ``counted_reader=True``: the port counts itself as a sleeper)."""
    return _c.Port(ring._mm, ring.slots, bus_id, ring.position, receive_own=receive_own,
                   channel=channel, error=error, on_lost=on_lost, busy_poll_us=busy_poll_s * 1e6,
                   spin_duty=spin_duty)


def frame_bus(bus: object) -> object | None:
    """``bus`` when it carries raw frames itself, else None.

    It must define ``send_frame`` and ``recv_frame`` in its class (a wrapper that merely forwards unknown
    attributes to a RotorBus would let frames bypass it) and say ``frames_native``; software filters
    (python-can ``can_filters``) apply to ``recv`` only, so a filtered bus takes the generic path.
    """
    cls = type(bus)
    if not (callable(getattr(cls, "send_frame", None)) and callable(getattr(cls, "recv_frame", None))):
        return None
    if not getattr(bus, "frames_native", False) or getattr(bus, "filters", None):
        return None
    return bus


def fused_port(bus: object):
    """The C Port behind ``bus`` when nothing in Python sits between them (a RotorBus itself), else None."""
    prop = getattr(type(bus), "frame_port", None)
    return bus.frame_port if isinstance(prop, property) else None


def contract_mismatch(codec) -> str | None:
    """Why the compiled codec cannot stand in for ``codec`` (None when it can)."""
    from buscontract.codec import Codec

    if type(codec) is not Codec:
        return f"the codec is a {type(codec).__name__}, not buscontract.codec.Codec"
    ours = tuple((f.name, f.frame_id, f.length, f.data_id, f.sender) for f in codec.contract.frames.values())
    if any(f.is_extended or not f.is_fd or not f.bitrate_switch for f in codec.contract.frames.values()) \
            or sorted(ours) != sorted(_c.FRAMES):
        return "the codec's contract is not the one the extension was generated from"
    return None


def make_link(endpoint, port=None):
    """A C Link on ``endpoint``'s own state (session, counters, monitors), optionally fused to ``port``."""
    from buscontract.messages import Command, Measurement
    from buscontract.spec import PLANT_NODE

    codec = endpoint.codec
    plant = endpoint.node == PLANT_NODE
    sends, consumes = (codec.measurement, codec.command) if plant else (codec.command, codec.measurement)
    return _c.Link(endpoint, plant, endpoint._tx[sends.name], endpoint._monitors[consumes.frame_id],
                   Measurement, Command, port)


def attach(endpoint) -> None:
    """Give ``endpoint`` the compiled path when its bus and codec allow it (sets ``frame_path``)."""
    from buscontract.spec import CONTROLLER_NODE, PLANT_NODE

    if _c is None or endpoint.node not in (PLANT_NODE, CONTROLLER_NODE) or endpoint.bus is None:
        return
    bus = frame_bus(endpoint.bus)
    if bus is None or unavailable() is not None or contract_mismatch(endpoint.codec) is not None:
        return
    endpoint._fast = make_link(endpoint, fused_port(bus))
    endpoint._frames = bus
    endpoint.frame_path = COMPILED


def describe() -> str:
    """One line for logs and ``make``: is the compiled path there."""
    why = unavailable()
    return "compiled frame path: available" if why is None else f"compiled frame path: not available ({why})"


if __name__ == "__main__":
    print(describe())
