"""The rat_hil MAVLink 2 dialect on the host side.

The wire format is defined once, in firmware/protocol/rat_hil.xml (docs/protocol.md is the
specification).  ``dialect`` is the Python module that pymavlink's mavgen generates from it
(committed as rat_hil/protocol/generated/rat_hil.py, never edited; tests/test_protocol.py
fails if it drifts from the XML).  The firmware's C headers are generated from the same XML
at build time.  A copy of the XML ships in the package as rat_hil/protocol/rat_hil.xml
(``XML_PATH``); a test checks that it equals the firmware's.

    from rat_hil import protocol
    mav = protocol.host_mavlink()
    frame = mav.rat_action_encode(7, [0.0] * 8).pack(mav)
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Sequence
from typing import Any

from rat_hil.protocol._generate import PACKAGE_XML as XML_PATH
from rat_hil.protocol.generated import rat_hil as dialect

#: Protocol version spoken by this host (RAT_HELLO / RAT_INFO); must equal the firmware's.
PROTOCOL_VERSION: int = dialect.RAT_PROTOCOL_VERSION
#: MAVLink ids of the two ends (docs/protocol.md, "Addressing").
HOST_SYSTEM_ID = 255
HOST_COMPONENT_ID = 190
FIRMWARE_SYSTEM_ID = 1
FIRMWARE_COMPONENT_ID = 1
#: Message name -> id for every message of the dialect.
MESSAGE_IDS: dict[str, int] = {
    name[len("MAVLINK_MSG_ID_") :]: value
    for name, value in vars(dialect).items()
    if name.startswith("MAVLINK_MSG_ID_") and isinstance(value, int) and value >= 0
}
#: Messages the host sends / the firmware sends.
HOST_TO_FIRMWARE = (
    "RAT_HEARTBEAT",
    "RAT_HELLO",
    "RAT_COMMAND",
    "RAT_CONFIG_SET",
    "RAT_ACTION",
    "RAT_HIL_SENSOR",
    "RAT_CALIB_GET",
    "RAT_CALIB_SET",
    "RAT_HIL_CLOCK",  # the HITL simulator's bus only (rat_hil/hitl.py)
    "RAT_SETUP_SIGNING",  # rat-hil pair
)
FIRMWARE_TO_HOST = (
    "HEARTBEAT",  # the standard one (minimal.xml), for generic MAVLink tools
    "RAT_HEARTBEAT",
    "RAT_INFO",
    "RAT_COMMAND_ACK",
    "RAT_CONFIG",
    "RAT_CLUSTER_STATE",
    "RAT_AUTO_ACTION",
    "RAT_TICK_TELEMETRY",
    "RAT_HIL_SERVO",
    "RAT_STATUSTEXT",
    "RAT_STATUS",
    "RAT_CALIB",
    "RAT_SITL_TRUTH",  # the SITL only (component 200)
    "RAT_HIL_FRAME",  # the HITL board's simulator bus only
)


class _NullFile:
    def write(self, data: bytes) -> None:  # pragma: no cover - sink for pymavlink
        pass


def host_mavlink(file: Any = None) -> dialect.MAVLink:
    """A MAVLink object with the host's ids; ``file`` needs ``write(bytes)`` (or None)."""
    mav = dialect.MAVLink(
        file if file is not None else _NullFile(), HOST_SYSTEM_ID, HOST_COMPONENT_ID
    )
    mav.robust_parsing = True
    return mav


def firmware_mavlink(file: Any = None) -> dialect.MAVLink:
    """A MAVLink object with the firmware's ids (for a Python stand-in of the firmware)."""
    mav = dialect.MAVLink(
        file if file is not None else _NullFile(), FIRMWARE_SYSTEM_ID, FIRMWARE_COMPONENT_ID
    )
    mav.robust_parsing = True
    return mav


def parse_frames(data: bytes, mav: dialect.MAVLink | None = None) -> list[Any]:
    """Decode every complete frame in data (bad data is returned as MAVLink_bad_data)."""
    mav = mav if mav is not None else host_mavlink()
    return list(mav.parse_buffer(bytes(data)) or [])


def calibration_hash(servos: Iterable[Sequence[float]]) -> int:
    """FNV-1a 32 of a calibration table, as the firmware computes it (RAT_INFO).

    Each servo is (centre_us, us_per_rad, min_rad, max_rad, min_us, max_us, direction);
    per servo the little-endian bytes <ffffHHb> (21 bytes) are hashed, in servo order.
    """
    h = 0x811C9DC5
    for centre_us, us_per_rad, min_rad, max_rad, min_us, max_us, direction in servos:
        data = struct.pack(
            "<ffffHHb",
            centre_us,
            us_per_rad,
            min_rad,
            max_rad,
            int(min_us),
            int(max_us),
            int(direction),
        )
        for byte in data:
            h = ((h ^ byte) * 16777619) & 0xFFFFFFFF
    return h


def _f32(x: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


_HALF_PI_F32 = _f32(1.5707963267948966)
#: Default servo calibration of the firmware (firmware/core/include/ratfw/ratfw_servo.h):
#: (centre_us, us_per_rad, min_rad, max_rad, min_us, max_us, direction), float32 values.
DEFAULT_SERVO_CALIBRATION = (
    1500.0,
    _f32(800.0 / _HALF_PI_F32),
    -_HALF_PI_F32,
    _HALF_PI_F32,
    700,
    2300,
    1,
)

__all__ = [
    "DEFAULT_SERVO_CALIBRATION",
    "FIRMWARE_COMPONENT_ID",
    "FIRMWARE_SYSTEM_ID",
    "FIRMWARE_TO_HOST",
    "HOST_COMPONENT_ID",
    "HOST_SYSTEM_ID",
    "HOST_TO_FIRMWARE",
    "MESSAGE_IDS",
    "PROTOCOL_VERSION",
    "XML_PATH",
    "calibration_hash",
    "dialect",
    "firmware_mavlink",
    "host_mavlink",
    "parse_frames",
]
