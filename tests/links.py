"""The links the deploy and link tests run on (one parametrised suite, issue 13): the serial
link (the SITL's pty, MAVLink) and the CAN link (`rat-hil sitl --can`: python-can's slcan
interface on the SITL's pty, the DBC's frames). socketcan:// needs a vcan interface that the
SITL does not attach to; tests/test_can_transport.py runs the host side on vcan0 where the
kernel has it."""

from __future__ import annotations

from typing import Any

import pytest

LINKS = ("serial", "slcan")


def sitl_args(link: str) -> tuple[str, ...]:
    """The `rat-hil sitl` arguments of a link."""
    return ("--can",) if link == "slcan" else ()


def serial_only(sitl: Any, why: str) -> None:
    """Skip a test of a serial-link (MAVLink byte stream) detail on a CAN SITL."""
    if sitl.can:
        pytest.skip(f"serial link only: {why}")
