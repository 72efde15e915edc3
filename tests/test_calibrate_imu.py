"""`rat-hil calibrate --only imu` (the gyro bias) on a miscalibrated SITL, and its stillness check.

The SITL's IMU model gets a known fixed gyro bias (`--miscalibrate SEED`, up to 0.05 rad/s
per axis) on top of its turn-on bias; the step must recover the bias the IMU has (the model's
own, read from the twin after the run) to the issue's 0.005 rad/s.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from calibration_operator import ScriptedOperator, sitl_in_thread

from calibration.file import Calibration, ServoCalibration, load
from calibration.imu import STILL_GYRO_STD, NotStill, gyro_bias
from rat_hil.cli import calibrate as cli
from rat_hil.cli.main import build_parser
from rat_hil.protocol import DEFAULT_SERVO_CALIBRATION
from rat_hil.sitl import ImuErrors

pytestmark = pytest.mark.timeout(300)

GYRO_TOL = 0.005  # rad/s, issue 11's goal


def calibrate_imu(path: str, out: Path, op: ScriptedOperator) -> int:
    args = build_parser().parse_args(["calibrate", "--port", path, "--robot-id", "0",
                                      "--only", "imu", "--out", str(out)])  # fmt: skip
    return cli.main(args, operator=op)


@pytest.mark.parametrize("seed", [1, 7])
def test_gyro_bias_is_recovered_and_the_servo_part_kept(seed: int, tmp_path: Path) -> None:
    out = tmp_path / "cal.toml"
    servos = (ServoCalibration.from_firmware_row(DEFAULT_SERVO_CALIBRATION),) * 8
    Calibration(robot_id=0, servos=servos).save(out)  # an earlier servo calibration
    with sitl_in_thread(miscalibrate=seed) as (sitl, path, events):
        op = ScriptedOperator(sitl.twin.servo_setpoints)
        assert calibrate_imu(path, out, op) == cli.EXIT_OK
        truth = sitl.twin.imu.bias[3:].copy()  # the model's gyro bias: turn-on + injected
    cal = load(out, robot_id=0)
    assert cal.servos == servos  # kept
    got = np.array(cal.imu.gyro_bias)
    injected = np.array(ImuErrors.draw(seed).gyro_bias)
    assert np.abs(got - truth).max() <= GYRO_TOL, (got, truth)
    assert np.abs(injected).max() > 0.01  # a bias worth measuring was injected
    assert cal.imu.mounting == (1.0, 0.0, 0.0, 0.0) and cal.imu.accel_scale == (1.0, 1.0, 1.0)
    print(f"seed {seed}: gyro bias {np.round(got, 5)} rad/s, IMU model {np.round(truth, 5)}, "
          f"error {np.abs(got - truth).max():.2e} (injected fixed part {np.round(injected, 4)})")


def test_declined_imu_step_moves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "cal.toml"
    with sitl_in_thread(miscalibrate=2) as (sitl, path, events):
        op = ScriptedOperator(sitl.twin.servo_setpoints, answers=[False])
        assert calibrate_imu(path, out, op) == cli.EXIT_ABORTED
        assert sitl.episodes == 0 and not out.exists()
        op = ScriptedOperator(sitl.twin.servo_setpoints, answers=[True, False])
        assert calibrate_imu(path, out, op) == cli.EXIT_ABORTED  # measured, not written
        assert not out.exists()


def test_the_stillness_check() -> None:
    rng = np.random.default_rng(0)
    still = rng.normal(0.0, 0.0013, (120, 3)) + [0.02, -0.01, 0.03]
    mean, std = gyro_bias(still)
    np.testing.assert_allclose(mean, [0.02, -0.01, 0.03], atol=5e-4)
    shaken = still.copy()
    shaken[40:60, 1] += 0.2  # someone touched it for a third of a second
    with pytest.raises(NotStill, match="the robot moved"):
        gyro_bias(shaken)
    turning = still + np.linspace(0.0, 0.02, 120)[:, None]  # a slow drift (still settling)
    assert turning.std(axis=0).max() < STILL_GYRO_STD  # not caught by the spread...
    with pytest.raises(NotStill, match="drift"):
        gyro_bias(turning)  # ... by the halves' means
    with pytest.raises(ValueError, match="at least 20"):
        gyro_bias(still[:5])
