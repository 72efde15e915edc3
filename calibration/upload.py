"""A calibration file's servo table onto the firmware, and the check that it is there.

upload() writes each servo with RAT_CALIB_SET (the firmware takes it only while DISARMED, in
the host's session; signed when paired) and reads the whole table back: the firmware's hash
(RAT_INFO / RAT_CALIB.calibration_hash) must then be the file's. verify() only compares.
"""

from __future__ import annotations

from typing import Any

from calibration.file import Calibration, CalibrationMismatch


def firmware_hash_hex(robot: Any) -> str:
    """The hash of the table the firmware holds (as LinkRobot last read it), 8 hex digits."""
    return str(robot.info.calibration_hash)


def check_robot(robot: Any, cal: Calibration, source: str = "") -> None:
    """Refuse another robot's calibration (robot ids as RAT_INFO reports them)."""
    robot_id = int(robot.info.robot_id, 16)
    if cal.robot_id != robot_id:
        raise CalibrationMismatch(source or None, f"belongs to robot {cal.robot_hex}, but "
                                  f"the firmware on {robot.port!r} is robot {robot_id:08x}",
                                  "give this robot's file, or calibrate it "
                                  f"(rat-hil calibrate --port {robot.port} --robot-id "
                                  f"{robot_id:08x})")  # fmt: skip


def verify(robot: Any, cal: Calibration, source: str = "") -> str:
    """The firmware holds this file's servo table: returns its hash, or CalibrationMismatch."""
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
    return want


def upload(robot: Any, cal: Calibration, source: str = "") -> str:
    """Write the file's servo table to the firmware (disarmed) and check it; returns the hash.

    The firmware checks every servo with the same rule the file passed (ratfw_servo_cal_valid),
    so only its state can refuse (FirmwareRefused: DENIED while armed), and that already at
    servo 0: a refused upload changes nothing.
    """
    check_robot(robot, cal, source)
    for servo, row in enumerate(cal.firmware_table()):
        robot.set_calibration(servo, row)
    robot.read_calibration()  # the table as the firmware holds it now, with its hash
    return verify(robot, cal, source)
