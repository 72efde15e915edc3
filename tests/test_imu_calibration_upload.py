"""The IMU calibration on the firmware: upload and verify through calibration.upload (as
deploy and `rat-hil calibrate --only imu` do), refused while armed, deploy's check of the
[imu] part, and the point of it: the calibrated firmware's estimate of a miscalibrated IMU.

The firmware is the real C core behind the SITL (its pty); the IMU is the twin's IMU model
with `--miscalibrate`'s injected errors; the estimate is compared with the twin's exact
values (rat_hil/bench/calibration/estimator.py, TruthSitl).
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
import pytest
from calibration_cases import default_servos, deploy_refuses_then_uploads

from calibration.file import (
    Calibration,
    CalibrationMismatch,
    ImuCalibration,
    load,
)
from calibration.upload import imu_hash, takes_imu, upload, upload_imu, verify
from rat_hil.bench.calibration.estimator import IDENTITY_IMU, estimator_errors, truth_sitl
from rat_hil.bench.calibration.in_sitl import imu_in_sitl, upload_ideal_servos
from rat_hil.bench.calibration.operator import ScriptedOperator
from rat_hil.cli import calibrate as cli
from rat_hil.cli.main import build_parser
from rat_hil.link.errors import FirmwareRefused
from rat_hil.link.messages import ImuCalibrationSet
from rat_hil.robot.link import LinkRobot
from rat_hil.sim.sitl import SitlProcess

pytestmark = pytest.mark.timeout(300)

IDENTITY_HASH = 0x455E9135  # docs/protocol.md section 8
GYRO_TOL = 0.005  # rad/s: issue 11's goal for the gyro bias (the IMU's bias walk adds to it)
IMU = ImuCalibration(
    gyro_bias=(0.021, -0.034, 0.012),
    accel_offset=(0.25, -0.11, 0.07),
    accel_scale=(1.02, 0.985, 1.01),
    mounting=(0.9990482215818578, 0.0436193873653360, 0.0, 0.0),
)


def with_imu(imu: ImuCalibration | None = IMU) -> Calibration:
    return Calibration(robot_id=0, servos=default_servos(), imu=imu)


def f32(values: tuple[float, ...]) -> tuple[float, ...]:
    return tuple(float(v) for v in np.asarray(values, np.float32))


def test_the_identity_is_the_default_and_hashes_as_documented(sitl: SitlProcess) -> None:
    with LinkRobot(sitl.path) as robot:
        assert takes_imu(robot)
        got = robot.imu_calibration()
        assert got.imu_calibration_hash == IDENTITY_HASH == imu_hash(ImuCalibration())
        assert (got.gyro_bias, got.acc_offset, got.acc_scale, got.mounting) == tuple(
            IDENTITY_IMU.values()
        )


def test_upload_and_verify_round_trip_and_deploy_checks_it(
    sitl: SitlProcess, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cal = with_imu()
    with LinkRobot(sitl.path) as robot:
        servo_hash = robot.info.calibration_hash
        with pytest.raises(CalibrationMismatch, match="IMU calibration hashes to"):
            verify(robot, cal)  # the servo table matches, the IMU part does not
        assert upload(robot, cal) == servo_hash  # RAT_INFO's hash stays the servo table's
        assert robot.info.calibration_hash == servo_hash
        got = robot.imu_calibration()
        assert got.imu_calibration_hash == imu_hash(IMU) != IDENTITY_HASH
        assert got.gyro_bias == f32(IMU.gyro_bias) and got.mounting == f32(IMU.mounting)
        assert got.acc_offset == f32(IMU.accel_offset) and got.acc_scale == f32(IMU.accel_scale)
    with LinkRobot(sitl.path) as robot:  # kept across sessions
        assert verify(robot, cal) == servo_hash
        with pytest.raises(CalibrationMismatch, match="IMU calibration hashes to"):
            verify(robot, with_imu(ImuCalibration()))
    # deploy goes through calibration.upload: another [imu] part is a mismatch (exit 5)
    other = with_imu(ImuCalibration(gyro_bias=(0.01, 0.0, 0.0))).save(tmp_path / "robot.toml")
    report = deploy_refuses_then_uploads(capsys, sitl.path, other, "IMU calibration hashes to")
    uploaded = imu_hash(ImuCalibration(gyro_bias=(0.01, 0.0, 0.0)))
    assert uploaded != IDENTITY_HASH
    assert report["imu_hash"] == f"{uploaded:08x}", report
    assert report["servo_hash"] == report["hash"], report
    with LinkRobot(sitl.path) as robot:
        assert robot.imu_calibration().imu_calibration_hash == imu_hash(
            ImuCalibration(gyro_bias=(0.01, 0.0, 0.0))
        )


def test_refused_while_armed_and_invalid_values_change_nothing(sitl: SitlProcess) -> None:
    with LinkRobot(sitl.path) as robot:
        upload_imu(robot, with_imu())
        robot.reset()  # armed
        with pytest.raises(FirmwareRefused, match="DENIED.*only while DISARMED"):
            upload_imu(robot, with_imu(ImuCalibration()))
        robot.disarm()
        bad = ImuCalibrationSet(
            gyro_bias=(0.6, 0.0, 0.0),
            acc_offset=(0.0,) * 3,
            acc_scale=(1.0,) * 3,
            mounting=(1.0, 0.0, 0.0, 0.0),
        )
        with pytest.raises(FirmwareRefused, match="INVALID"):
            robot.imu_calibration(bad)  # |gyro bias| > 0.5 rad/s: a typo, not a part
        assert robot.imu_calibration().imu_calibration_hash == imu_hash(IMU)


@pytest.mark.parametrize("seed", [1, 2])
def test_the_calibrated_firmware_corrects_the_miscalibrated_imu(seed: int) -> None:
    """`rat-hil calibrate --only imu` (scripted operator) uploads; in an episode with the IMU's
    turn-on offsets of the calibration session (its seed), the robot standing: the firmware's
    estimated gyro at rest is ~0 and its tilt error small, against the same episode with the
    identity uploaded (the injected errors: gyro bias up to 0.05 rad/s, tilt up to 5 deg)."""
    with tempfile.TemporaryDirectory() as tmp, truth_sitl(seed) as (sitl, path):
        upload_ideal_servos(path, seed)
        cal = imu_in_sitl(sitl, path, f"{tmp}/cal.toml")
        with LinkRobot(path) as robot:  # the step uploaded what it wrote
            assert robot.imu_calibration().imu_calibration_hash == imu_hash(
                load(f"{tmp}/cal.toml").imu
            )
        same = [sitl.episode_seed]
        with_cal = estimator_errors(sitl, path, same, 36)
        with LinkRobot(path) as robot:
            robot.imu_calibration(ImuCalibrationSet(**IDENTITY_IMU))
        without = estimator_errors(sitl, path, same, 36)
    print(f"seed {seed}: with {with_cal}, without {without}, calibration {cal}")
    assert cal["tilt_deg"] > 1.0  # errors worth correcting were injected
    assert with_cal["gyro_mean"] <= GYRO_TOL, with_cal  # the bias is gone
    assert without["gyro_mean"] >= 3 * with_cal["gyro_mean"], (without, with_cal)
    assert with_cal["tilt_rms_deg"] <= 0.5, with_cal
    assert without["tilt_rms_deg"] >= 0.8 * cal["tilt_deg"], (without, cal)


def test_a_declined_imu_step_uploads_nothing(tmp_path: Path) -> None:
    with truth_sitl(3) as (sitl, path):
        op = ScriptedOperator(sitl.twin.servo_setpoints, answers=[True, False], sitl=sitl)
        args = build_parser().parse_args(
            [
                "calibrate",
                "--port",
                path,
                "--robot-id",
                "0",
                "--only",
                "imu",
                "--out",
                str(tmp_path / "c.toml"),
            ]
        )
        assert cli.main(args, operator=op) == cli.EXIT_ABORTED  # measured, then declined
        assert op.questions[-1].startswith("Upload this IMU calibration")
        with LinkRobot(path) as robot:
            assert robot.imu_calibration().imu_calibration_hash == IDENTITY_HASH
        assert not (tmp_path / "c.toml").exists()


def test_the_sitl_keeps_an_uploaded_imu_calibration_across_restarts(tmp_path: Path) -> None:
    store = tmp_path / "sitl-calibration.json"
    cal = with_imu()
    with SitlProcess("plane", "--calibration-store", str(store)) as proc:
        with LinkRobot(proc.path) as robot:
            upload(robot, cal)
        proc.wait_event(
            lambda e: (
                e["event"] == "calibration_stored" and e.get("imu_hash") == f"{imu_hash(IMU):08x}"
            ),
            5.0,
        )
    # a power cycle
    with (
        SitlProcess("plane", "--calibration-store", str(store)) as proc,
        LinkRobot(proc.path) as robot,
    ):
        verify(robot, cal)  # the servo table's hash and the IMU part's
        assert robot.imu_calibration().imu_calibration_hash == imu_hash(IMU)
    data = json.loads(store.read_text())
    del data["imu"]  # a store of an older SITL: the identity
    store.write_text(json.dumps(data))
    with (
        SitlProcess("plane", "--calibration-store", str(store)) as proc,
        LinkRobot(proc.path) as robot,
    ):
        assert robot.imu_calibration().imu_calibration_hash == IDENTITY_HASH
