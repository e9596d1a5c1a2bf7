"""Open the contract bus through python-can's configuration machinery.

Resolution order is python-can's own (explicit arguments, ``can.rc``, the environment
variables ``CAN_INTERFACE``/``CAN_CHANNEL``/``CAN_CONFIG``, then ``~/can.conf``,
``/etc/can.conf``, ``~/.canrc``, optionally a named section via ``context``); when none of
them names an interface, the embedded software bus ``rotorbus`` on channel ``rotor`` is used.

A co-simulation run asks :func:`plan_run_bus` instead: where nothing names a rotorbus channel
it gets a private channel of its own (``run-<pid>-<random>``), so runs side by side never
meet; a named channel or a real CAN interface is shared, and the run pairs with its
controller by session id (:mod:`buscontract.endpoint`).
"""

from __future__ import annotations

import errno
import os
import secrets
from dataclasses import dataclass
from typing import Any

import can
from can import util

DEFAULT_INTERFACE = "rotorbus"
DEFAULT_CHANNEL = "rotor"
PRIVATE_PREFIX = "run-"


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
    default_channel: str | None = DEFAULT_CHANNEL,
    **kwargs: Any,
) -> dict[str, Any]:
    """The python-can config dict that :func:`open_bus` would use.

    ``default_channel``: the rotorbus channel when nothing names one (None: leave it unset).
    """
    given: dict[str, Any] = dict(kwargs)
    if interface is not None:
        given["interface"] = interface
    elif not _configured_interface(context):
        given["interface"] = DEFAULT_INTERFACE
    if channel is not None:
        given["channel"] = channel
    config = dict(util.load_config(config=given, context=context))
    if config.get("channel") is None and config["interface"] == DEFAULT_INTERFACE \
            and default_channel is not None:
        config["channel"] = default_channel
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


def private_channel_name() -> str:
    """A rotorbus channel name no other run uses: ``run-<pid>-<6 random hex digits>``."""
    return f"{PRIVATE_PREFIX}{os.getpid()}-{secrets.token_hex(3)}"


@dataclass(frozen=True)
class BusPlan:
    """The bus a run uses: interface, channel, and whether the channel is its own."""

    interface: str
    channel: str | None
    private: bool

    @property
    def spec(self) -> str:
        """``interface:channel`` as the command line writes it."""
        return self.interface if self.channel is None else f"{self.interface}:{self.channel}"


def plan_run_bus(interface: str | None = None, channel: str | int | None = None,
                 context: str | None = None) -> BusPlan:
    """Where a run's frames go: a private rotorbus channel unless a channel is named.

    The interface and channel come from the arguments or python-can's configuration as in
    :func:`resolve_bus_config`; only when that names no rotorbus channel does the run get a
    fresh private one (``private=True``), which the controller it starts is told.
    """
    config = resolve_bus_config(interface, channel, context, default_channel=None)
    iface = str(config["interface"])
    chan = config.get("channel")
    if iface == DEFAULT_INTERFACE and chan is None:
        return BusPlan(iface, private_channel_name(), True)
    return BusPlan(iface, None if chan is None else str(chan), False)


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
