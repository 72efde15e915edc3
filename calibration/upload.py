"""A calibration file's servo table, IMU and feet parts onto the firmware, and the check
that they are there.

upload() writes each servo with RAT_CALIB_SET (the firmware takes it only while DISARMED, in
the host's session; signed when paired) and reads the whole table back: the firmware's hash
(RAT_INFO / RAT_CALIB.calibration_hash) must then be the file's. A file with an [imu] part
also writes it with RAT_CALIB_IMU_SET (same rules), when the firmware reports
RAT_CAP_IMU_CALIBRATION; its own hash (RAT_CALIB_IMU.imu_calibration_hash) is checked the
same way. A file with a [feet] part writes its thresholds with RAT_CALIB_FEET_SET when the
firmware reports RAT_CAP_FOOT_CALIBRATION, checked against RAT_CALIB_FEET.foot_calibration_hash.
The servo hash stays the servo table's alone: LinkRobot checks every telemetry decode table
against it. verify() only compares (all three hashes).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from calibration.file import Calibration, CalibrationMismatch, FeetCalibration, ImuCalibration

if TYPE_CHECKING:  # the robot interface a procedure drives (any backend that has it)
    from rat_hil.robot.capabilities import CalibrationRobot

#: RobotInfo.capabilities name of RAT_CAP_IMU_CALIBRATION (rat_hil.protocol.CAPABILITY_NAMES)
IMU_CAPABILITY = "imu_calibration"
#: and of RAT_CAP_FOOT_CALIBRATION
FOOT_CAPABILITY = "foot_calibration"


def firmware_hash_hex(robot: CalibrationRobot) -> str:
    """The hash of the table the firmware holds (as LinkRobot last read it), 8 hex digits."""
    return str(robot.info.calibration_hash)


def check_robot(robot: CalibrationRobot, cal: Calibration, source: str = "") -> None:
    """Refuse another robot's calibration (robot ids as RAT_INFO reports them)."""
    robot_id = int(robot.info.robot_id, 16)
    if cal.robot_id != robot_id:
        raise CalibrationMismatch(
            source or None,
            f"belongs to robot {cal.robot_hex}, but "
            f"the firmware on {robot.port!r} is robot {robot_id:08x}",
            "give this robot's file, or calibrate it "
            f"(rat-hil calibrate --port {robot.port} --robot-id "
            f"{robot_id:08x})",
        )


def takes_imu(robot: CalibrationRobot) -> bool:
    """The firmware corrects its IMU samples with an uploaded calibration."""
    return IMU_CAPABILITY in robot.info.capabilities


def imu_hash(imu: ImuCalibration) -> int:
    """The hash the firmware reports (RAT_CALIB_IMU) once this IMU part is uploaded."""
    from rat_hil.protocol import imu_calibration_hash

    return imu_calibration_hash(imu.gyro_bias, imu.accel_offset, imu.accel_scale, imu.mounting)


def verify_imu(robot: CalibrationRobot, cal: Calibration, source: str = "") -> str | None:
    """The firmware applies this file's [imu] part: its hash; None if there is nothing to
    check (no [imu], or a firmware without RAT_CAP_IMU_CALIBRATION); else CalibrationMismatch."""
    if cal.imu is None or not takes_imu(robot):
        return None
    return _check_part(
        robot,
        cal,
        source,
        "its IMU calibration",
        "it",
        "imu",
        imu_hash(cal.imu),
        int(robot.imu_calibration().imu_calibration_hash),
    )


def _check_part(
    robot: CalibrationRobot,
    cal: Calibration,
    source: str,
    what: str,
    pronoun: str,
    only: str,
    want_hash: int,
    have_hash: int,
) -> str:
    """The file's part `what` (calibrate --only `only`) hashes as the firmware reports it:
    its hash, else CalibrationMismatch."""
    want, have = f"{want_hash:08x}", f"{have_hash:08x}"
    if have != want:
        verb = "hashes" if pronoun == "it" else "hash"
        raise CalibrationMismatch(
            source or None,
            f"{what} {verb} to {want}, but the firmware on {robot.port!r} "
            f"(robot {cal.robot_hex}) applies {have}",
            f"upload {pronoun} (rat-hil deploy ... --upload-calibration, or rat-hil calibrate "
            f"--only {only}, while disarmed), or give the file that belongs to the robot's "
            "calibration",
        )
    return want


def upload_imu(robot: CalibrationRobot, cal: Calibration, source: str = "") -> str | None:
    """Write the file's [imu] part (disarmed) and check it; its hash, None if not uploaded
    (no [imu], or a firmware that takes none)."""
    check_robot(robot, cal, source)
    return verify_imu(robot, cal, source) if _write_imu(robot, cal) else None


def _write_imu(robot: CalibrationRobot, cal: Calibration) -> bool:
    """Send the file's [imu] part; False if there is none or the firmware takes none."""
    if cal.imu is None or not takes_imu(robot):
        return False
    from rat_hil.robot.capabilities import ImuCalibrationSet

    imu = cal.imu
    robot.imu_calibration(
        ImuCalibrationSet(
            gyro_bias=imu.gyro_bias,
            acc_offset=imu.accel_offset,
            acc_scale=imu.accel_scale,
            mounting=imu.mounting,
        )
    )
    return True


def takes_feet(robot: CalibrationRobot) -> bool:
    """The firmware makes its contact bits from uploaded foot thresholds."""
    return FOOT_CAPABILITY in robot.info.capabilities


def feet_hash(feet: FeetCalibration) -> int:
    """The hash the firmware reports (RAT_CALIB_FEET) once this [feet] part is uploaded."""
    from rat_hil.protocol import foot_calibration_hash

    return foot_calibration_hash(feet.threshold)


def verify_feet(robot: CalibrationRobot, cal: Calibration, source: str = "") -> str | None:
    """The firmware applies this file's [feet] thresholds: their hash; None if there is
    nothing to check (no [feet], or a firmware without RAT_CAP_FOOT_CALIBRATION); else
    CalibrationMismatch."""
    if cal.feet is None or not takes_feet(robot):
        return None
    return _check_part(
        robot,
        cal,
        source,
        "its foot thresholds",
        "them",
        "feet",
        feet_hash(cal.feet),
        int(robot.foot_calibration().foot_calibration_hash),
    )


def upload_feet(robot: CalibrationRobot, cal: Calibration, source: str = "") -> str | None:
    """Write the file's [feet] thresholds (disarmed) and check them; their hash, None if not
    uploaded (no [feet], or a firmware that takes none)."""
    check_robot(robot, cal, source)
    return verify_feet(robot, cal, source) if _write_feet(robot, cal) else None


def _write_feet(robot: CalibrationRobot, cal: Calibration) -> bool:
    """Send the file's [feet] thresholds; False if there are none or the firmware takes none."""
    if cal.feet is None or not takes_feet(robot):
        return False
    from rat_hil.robot.capabilities import FootCalibrationSet

    robot.foot_calibration(FootCalibrationSet(threshold=tuple(cal.feet.threshold)))
    return True


def verify(robot: CalibrationRobot, cal: Calibration, source: str = "") -> str:
    """The firmware holds this file's servo table (and applies its [imu] and [feet] parts,
    when it can): returns the servo table's hash, or CalibrationMismatch."""
    check_robot(robot, cal, source)
    want = f"{cal.firmware_hash():08x}"
    have = firmware_hash_hex(robot)
    if have != want:
        raise CalibrationMismatch(
            source or None,
            f"its servo calibration hashes to {want}, but the firmware on {robot.port!r} "
            f"(robot {cal.robot_hex}) holds {have}",
            "upload it (rat-hil deploy ... --upload-calibration, while disarmed), or give the "
            "file that belongs to the robot's current calibration",
        )
    verify_imu(robot, cal, source)
    verify_feet(robot, cal, source)
    return want


def upload(robot: CalibrationRobot, cal: Calibration, source: str = "") -> str:
    """Write the file's servo table (and [imu] and [feet] parts) to the firmware (disarmed)
    and check it;
    returns the servo table's hash.

    The firmware checks every servo with the same rule the file passed (ratfw_servo_cal_valid),
    so only its state can refuse (FirmwareRefused: DENIED while armed), and that already at
    servo 0: a refused upload changes nothing.
    """
    check_robot(robot, cal, source)
    for servo, row in enumerate(cal.firmware_table()):
        robot.set_calibration(servo, row)
    robot.read_calibration()  # the table as the firmware holds it now, with its hash
    _write_imu(robot, cal)
    _write_feet(robot, cal)
    return verify(robot, cal, source)  # every part checked once
