"""One factory: the robot a port string names (docs/architecture.md, "The factory").

Like python-can's `can.Bus(interface=...)` over its BACKENDS table: a port string's scheme
picks the backend class, imported only when used, and the backend builds itself from the
string (`from_port`). Construction does no I/O (lerobot style): `open()` opens the channel
to the robot without talking to it, `connect()` opens it if needed and handshakes.

Today every scheme is the firmware over a link (LinkRobot): a bare device or pty path, the
pyserial URLs, slcan://, socketcan:// (the link's own transport table,
rat_hil.link.transport.BACKENDS, says which). A new backend is one row here and a Robot
subclass with a `from_port` classmethod.
"""

from __future__ import annotations

import importlib
from typing import Any, Protocol

from rat_hil.link.errors import LinkError
from rat_hil.link.transport import BACKENDS as _TRANSPORTS
from rat_hil.link.transport import DEFAULT_BAUD, split_port
from rat_hil.link.transport import PORT_HELP as _LINK_PORT_HELP
from rat_hil.robot.base import Robot

__all__ = ["BACKENDS", "DEFAULT_BAUD", "PORT_HELP", "RobotBackend", "backend_for", "robot_for"]

_LINK = ("rat_hil.robot.link", "LinkRobot")
#: port scheme -> (module, Robot class), imported when used (a twin never imports pyserial,
#: a link never imports MuJoCo). Every transport the link has is the firmware behind it.
BACKENDS: dict[str, tuple[str, str]] = {scheme: _LINK for scheme in _TRANSPORTS}
#: what a --port takes: the port strings of every backend in BACKENDS (the CLI's help text)
PORT_HELP = _LINK_PORT_HELP


class RobotBackend(Protocol):
    """A Robot class the factory can build: from the whole port string and its options."""

    @classmethod
    def from_port(cls, port: str, **options: Any) -> Robot: ...


def backend_for(port: str) -> type[RobotBackend]:
    """The Robot class a port string's scheme names; LinkError for a scheme none takes."""
    scheme, _ = split_port(port)
    if scheme not in BACKENDS:
        raise LinkError(
            f"unknown transport {scheme!r} in port {port!r}: give a serial device or pty path "
            f"(/dev/ttyUSB0), or a URL with one of {', '.join(f'{k}://' for k in BACKENDS)}"
        )
    module, name = BACKENDS[scheme]
    return getattr(importlib.import_module(module), name)  # the table's entry, by its name


def robot_for(port: str, **options: Any) -> Robot:
    """The (not yet opened, not connected) robot behind a port string.

    options go to the backend (LinkRobot: baud, timeout_s, lockstep, telemetry, obs_mode,
    timed=True for a wire clock, ...). LinkError for a port string no backend takes, or
    libraries a backend needs and the install lacks; ValueError for bad options."""
    return backend_for(port).from_port(port, **options)
