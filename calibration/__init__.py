"""Calibration of the rat robot's servos, IMU and foot sensors (import calibration).

- calibration.file: the per-robot calibration file (TOML, schema SCHEMA, content hash) kept
  in the user's data directory; load() refuses a corrupt, foreign or outdated file with a
  CalibrationError.
- calibration.upload: a file's servo table onto the firmware (RAT_CALIB_SET, disarmed) and
  the check of the hash the firmware reports (RAT_INFO, RAT_CALIB).
- calibration.servos: the servo procedure of `rat-hil calibrate` (jog to reference poses).
- calibration.imu: gyro bias standing still, accelerometer offset and scale from six
  orientations, mounting tilt from the level one (`--only imu`).
- calibration.feet: lifted vs standing foot readings -> a contact threshold per foot, with a
  margin check (`--only feet`).
- calibration.limits: the action range a firmware table lets each servo move in (deploy's
  safety filter clamps to it).

calibration.upload puts the servo table, the IMU and the feet parts on the firmware
(RAT_CALIB_SET, RAT_CALIB_IMU_SET, RAT_CALIB_FEET_SET) and checks their hashes
(docs/calibration.md).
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
