"""Calibration of the rat robot's servos, IMU and foot sensors (import calibration).

calibration.file: the per-robot calibration file (TOML, schema SCHEMA, content hash) kept in
the user's data directory; load() refuses a corrupt, foreign or outdated file with a
CalibrationError. The firmware carries the servo part (RAT_CALIB_GET/SET, docs/protocol.md
section 8) and reports its hash in RAT_INFO; calibration.upload writes a file's servo
table to the firmware and checks that hash.
"""

from calibration.file import (
    SCHEMA,
    Calibration,
    CalibrationError,
    CalibrationMismatch,
    FeetCalibration,
    ImuCalibration,
    ServoCalibration,
    calibration_path,
    load,
    load_for_robot,
    parse_robot_id,
)

__all__ = [
    "SCHEMA",
    "Calibration",
    "CalibrationError",
    "CalibrationMismatch",
    "FeetCalibration",
    "ImuCalibration",
    "ServoCalibration",
    "calibration_path",
    "load",
    "load_for_robot",
    "parse_robot_id",
]
