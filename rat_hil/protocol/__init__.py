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

import hashlib
import math
import os
import struct
from collections.abc import Iterable, Sequence
from pathlib import Path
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


def _enum_names(enum: str, *, lower: bool = False) -> dict[int, str]:
    """value -> name without the enum's prefix, of one dialect enum (its ENUM_END left out)."""
    prefix = enum + "_"
    out = {}
    for value, entry in dialect.enums[enum].items():
        name = entry.name.removeprefix(prefix)
        if name != "ENUM_END":
            out[int(value)] = name.lower() if lower else name
    return out


# The protocol's enums, from the dialect (the XML is their one owner; the firmware checks its
# own against it at compile time). Every host module takes them from here.
#: RAT_STATE value -> name ("DISARMED", "ARMED", "RUNNING", "FAULT")
STATE_NAMES: dict[int, str] = _enum_names("RAT_STATE")
STATE_DISARMED: int = dialect.RAT_STATE_DISARMED
STATE_ARMED: int = dialect.RAT_STATE_ARMED
STATE_RUNNING: int = dialect.RAT_STATE_RUNNING
STATE_FAULT: int = dialect.RAT_STATE_FAULT
#: RAT_RESULT value -> name ("ACCEPTED", "DENIED", ...)
RESULT_NAMES: dict[int, str] = _enum_names("RAT_RESULT")
RESULT_ACCEPTED: int = dialect.RAT_RESULT_ACCEPTED
RESULT_DENIED: int = dialect.RAT_RESULT_DENIED
RESULT_INVALID: int = dialect.RAT_RESULT_INVALID
RESULT_UNSUPPORTED: int = dialect.RAT_RESULT_UNSUPPORTED
RESULT_NO_HANDSHAKE: int = dialect.RAT_RESULT_NO_HANDSHAKE
#: RAT_CMD (RAT_COMMAND.command; 0 in a RAT_COMMAND_ACK answers a RAT_CONFIG_SET)
CMD_ARM: int = dialect.RAT_CMD_ARM
CMD_DISARM: int = dialect.RAT_CMD_DISARM
CMD_CLEAR_FAULT: int = dialect.RAT_CMD_CLEAR_FAULT
CMD_FAULT: int = dialect.RAT_CMD_FAULT
CMD_GET_CONFIG: int = dialect.RAT_CMD_GET_CONFIG
CMD_GET_STATUS: int = dialect.RAT_CMD_GET_STATUS
CMD_RESET_COUNTERS: int = dialect.RAT_CMD_RESET_COUNTERS
CMD_SITL_RESET: int = dialect.RAT_CMD_SITL_RESET
CMD_AUTO_ENTER: int = dialect.RAT_CMD_AUTO_ENTER
CMD_AUTO_LEAVE: int = dialect.RAT_CMD_AUTO_LEAVE
CMD_RESEND_STATE: int = dialect.RAT_CMD_RESEND_STATE
CMD_SETUP_SIGNING: int = dialect.RAT_CMD_SETUP_SIGNING
#: RAT_CAP bits of RAT_INFO.capabilities, and bit -> RobotInfo.capabilities name
CAP_LOCKSTEP: int = dialect.RAT_CAP_LOCKSTEP
CAP_TELEMETRY: int = dialect.RAT_CAP_TELEMETRY
CAP_HIL: int = dialect.RAT_CAP_HIL
CAP_CALIBRATION: int = dialect.RAT_CAP_CALIBRATION
CAP_OBS_LAST: int = dialect.RAT_CAP_OBS_LAST
CAP_SITL: int = dialect.RAT_CAP_SITL
CAP_SITL_TRUTH: int = dialect.RAT_CAP_SITL_TRUTH
CAP_POLICY: int = dialect.RAT_CAP_POLICY
CAP_RX_TIMEOUT: int = dialect.RAT_CAP_RX_TIMEOUT
CAP_ARM_SLEW: int = dialect.RAT_CAP_ARM_SLEW
CAP_RESEND_STATE: int = dialect.RAT_CAP_RESEND_STATE
CAP_SESSION: int = dialect.RAT_CAP_SESSION
CAP_SIGNING: int = dialect.RAT_CAP_SIGNING
CAP_ESTIMATOR: int = dialect.RAT_CAP_ESTIMATOR
CAP_IMU_CALIBRATION: int = dialect.RAT_CAP_IMU_CALIBRATION
CAP_FOOT_CALIBRATION: int = dialect.RAT_CAP_FOOT_CALIBRATION
CAP_EST_LEGS: int = dialect.RAT_CAP_EST_LEGS
CAP_EST_SERVO: int = dialect.RAT_CAP_EST_SERVO
CAPABILITY_NAMES: dict[int, str] = _enum_names("RAT_CAP", lower=True)
#: RAT_FLAG bits (cluster state, ack, heartbeat and RAT_INFO flags)
FLAG_LATE: int = dialect.RAT_FLAG_LATE
FLAG_WATCHDOG: int = dialect.RAT_FLAG_WATCHDOG
FLAG_FAULT: int = dialect.RAT_FLAG_FAULT
FLAG_ACTION_REJECTED: int = dialect.RAT_FLAG_ACTION_REJECTED
FLAG_HANDSHAKE: int = dialect.RAT_FLAG_HANDSHAKE
FLAG_PAIRED: int = dialect.RAT_FLAG_PAIRED
#: RAT_AUTO bits of RAT_AUTO_ACTION.flags
AUTO_TRAPPED: int = dialect.RAT_AUTO_TRAPPED
AUTO_FALLEN: int = dialect.RAT_AUTO_FALLEN
AUTO_NAN_ACTION: int = dialect.RAT_AUTO_NAN_ACTION
#: RAT_NODE (RAT_HEARTBEAT.node)
NODE_HOST: int = dialect.RAT_NODE_HOST
NODE_FIRMWARE: int = dialect.RAT_NODE_FIRMWARE
#: RAT_CALIB_GET.servo that asks for every servo's RAT_CALIB (docs/protocol.md section 8)
CALIB_ALL_SERVOS = 255
#: RAT_CALIB_GET.servo that asks for the IMU calibration (one RAT_CALIB_IMU)
CALIB_IMU = 254
#: RAT_CALIB_GET.servo that asks for the foot calibration (one RAT_CALIB_FEET)
CALIB_FEET = 253
#: RAT_CALIB_GET.servo that asks for the estimator's leg table (LEG_TABLE_ROWS RAT_EST_LEGS)
CALIB_EST_LEGS = 252
#: RAT_CALIB_GET.servo that asks for the estimator's servo model (one RAT_EST_SERVO)
CALIB_EST_SERVO = 251
#: RAT_EST_SERVO.refused bits: which value of a RAT_EST_SERVO_SET was out of range
EST_SERVO_REFUSED_NAMES: dict[int, str] = {
    1: "speed_rad_s",
    2: "joint_tau_s",
    4: "latency_ticks",
}
#: the leg table's rows (3 * leg + axis) and coefficients per row (RAT_EST_LEGS_SET)
LEG_TABLE_ROWS = 12
LEG_TABLE_TERMS = 10
#: largest |coefficient| the firmware takes (RATFW_EST_LEG_COEF_MAX)
LEG_TABLE_COEF_MAX = 1.0
#: length of RAT_INFO.policy_id: the first hex digits of the policy file's SHA-256
POLICY_ID_LEN = 16


def policy_id(onnx_path: str | os.PathLike[str]) -> str:
    """The id of a policy file: what rat_hil/policy/to_c.py writes into policy.h (RATFW_POLICY_ID),
    what a firmware with that on-board policy reports in RAT_INFO.policy_id, and the name of
    its generated C directory. One definition, so the three cannot disagree."""
    return hashlib.sha256(Path(onnx_path).read_bytes()).hexdigest()[:POLICY_ID_LEN]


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
    "RAT_CALIB_IMU_SET",
    "RAT_CALIB_FEET_SET",
    "RAT_EST_LEGS_SET",
    "RAT_EST_SERVO_SET",
    "RAT_HIL_CLOCK",  # the HITL simulator's bus only (rat_hil/sim/hitl.py)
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
    "RAT_BOARD_STATUS",  # a port with the board drivers (rat-hil doctor)
    "RAT_CALIB",
    "RAT_CALIB_IMU",
    "RAT_CALIB_FEET",
    "RAT_EST_LEGS",
    "RAT_EST_SERVO",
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


def imu_calibration_hash(
    gyro_bias: Sequence[float],
    acc_offset: Sequence[float],
    acc_scale: Sequence[float],
    mounting: Sequence[float],
) -> int:
    """FNV-1a 32 of an IMU calibration, as the firmware computes it (RAT_CALIB_IMU): the 13
    values as little-endian float32, in this order."""
    h = 0x811C9DC5
    for byte in struct.pack("<13f", *gyro_bias, *acc_offset, *acc_scale, *mounting):
        h = ((h ^ byte) * 16777619) & 0xFFFFFFFF
    return h


def foot_calibration_hash(threshold: Sequence[float]) -> int:
    """FNV-1a 32 of a foot calibration, as the firmware computes it (RAT_CALIB_FEET): the 4
    thresholds as little-endian float32, a NaN (no threshold) as 0x7FC00000."""
    h = 0x811C9DC5
    words = [
        0x7FC00000 if math.isnan(t) else struct.unpack("<I", struct.pack("<f", t))[0]
        for t in threshold
    ]
    for byte in struct.pack("<4I", *words):
        h = ((h ^ byte) * 16777619) & 0xFFFFFFFF
    return h


def leg_table_hash(table: Any) -> int:
    """FNV-1a 32 of the estimator's leg table, as the firmware computes it (RAT_EST_LEGS):
    the (4, 3, 10) coefficients (leg, axis, term) as little-endian float32, in that order."""
    import numpy as np

    t = np.asarray(table, dtype="<f4")
    if t.shape != (LEG_TABLE_ROWS // 3, 3, LEG_TABLE_TERMS):
        raise ValueError(f"a leg table is (4, 3, {LEG_TABLE_TERMS}), got {t.shape}")
    h = 0x811C9DC5
    for byte in t.tobytes():
        h = ((h ^ byte) * 16777619) & 0xFFFFFFFF
    return h


def servo_model_hash(speed_rad_s: float, joint_tau_s: float, latency_ticks: int) -> int:
    """FNV-1a 32 of the estimator's servo model, as the firmware computes it (RAT_EST_SERVO):
    speed and joint lag as little-endian float32, then the latency as one byte."""
    h = 0x811C9DC5
    for byte in struct.pack("<ffB", speed_rad_s, joint_tau_s, latency_ticks):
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
    "CAPABILITY_NAMES",
    "DEFAULT_SERVO_CALIBRATION",
    "POLICY_ID_LEN",
    "RESULT_NAMES",
    "STATE_NAMES",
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
    "imu_calibration_hash",
    "foot_calibration_hash",
    "dialect",
    "firmware_mavlink",
    "host_mavlink",
    "parse_frames",
    "policy_id",
]
