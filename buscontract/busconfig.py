"""Open the contract bus through python-can's configuration machinery.

Resolution order is python-can's own (explicit arguments, ``can.rc``, the environment
variables ``CAN_INTERFACE``/``CAN_CHANNEL``/``CAN_CONFIG``, then ``~/can.conf``,
``/etc/can.conf``, ``~/.canrc``, optionally a named section via ``context``); when none of
them names an interface, the embedded software bus ``rotorbus`` on channel ``rotor`` is used.
"""

from __future__ import annotations

import errno
from typing import Any

import can
from can import util

DEFAULT_INTERFACE = "rotorbus"
DEFAULT_CHANNEL = "rotor"


class BusUnavailableError(can.CanInitializationError):
    """The configured CAN interface cannot be opened on this machine."""


def _configured_interface(context: str | None) -> bool:
    sources: list[dict[str, Any]] = [
        dict(can.rc),
        util.load_environment_config(context),
        util.load_environment_config(),
        util.load_file_config(None, context),
        util.load_file_config(None),
    ]
    return any(s.get("interface") or s.get("bustype") for s in sources)


def resolve_bus_config(
    interface: str | None = None,
    channel: str | int | None = None,
    context: str | None = None,
    **kwargs: Any,
) -> dict[str, Any]:
    """The python-can config dict that :func:`open_bus` would use."""
    given: dict[str, Any] = dict(kwargs)
    if interface is not None:
        given["interface"] = interface
    elif not _configured_interface(context):
        given["interface"] = DEFAULT_INTERFACE
    if channel is not None:
        given["channel"] = channel
    config = dict(util.load_config(config=given, context=context))
    if config.get("channel") is None and config["interface"] == DEFAULT_INTERFACE:
        config["channel"] = DEFAULT_CHANNEL
    if config["interface"] == "socketcan":
        config.setdefault("fd", True)
    return config


def open_bus(
    interface: str | None = None,
    channel: str | int | None = None,
    context: str | None = None,
    **kwargs: Any,
) -> can.BusABC:
    """Open the bus; raise :class:`BusUnavailableError` with a clear reason on failure."""
    config = resolve_bus_config(interface, channel, context, **kwargs)
    name = f"{config['interface']}:{config.get('channel')}"
    try:
        return can.Bus(ignore_config=True, **config)
    except OSError as exc:
        # python-can's socketcan raises a bare OSError where the kernel lacks AF_CAN.
        hint = ""
        if exc.errno == errno.EAFNOSUPPORT:
            hint = " (this kernel has no CAN support; use the embedded bus: interface rotorbus)"
        elif exc.errno == errno.ENODEV:
            hint = " (no such CAN device; see the vcan set-up commands)"
        raise BusUnavailableError(f"cannot open CAN bus {name}: {exc}{hint}") from exc
    except can.CanInitializationError as exc:
        raise BusUnavailableError(f"cannot open CAN bus {name}: {exc}") from exc


def parse_bus_spec(spec: str | None) -> tuple[str | None, str | None]:
    """``INTERFACE[:CHANNEL]`` as typed on the command line -> (interface, channel); None/"" -> (None, None).

    >>> parse_bus_spec("socketcan:vcan0")
    ('socketcan', 'vcan0')
    >>> parse_bus_spec("rotorbus")
    ('rotorbus', None)
    """
    if not spec:
        return None, None
    interface, _, channel = spec.partition(":")
    if not interface:
        raise ValueError(f"bus {spec!r}: give INTERFACE[:CHANNEL], e.g. socketcan:vcan0 or rotorbus")
    return interface, channel or None
