"""`rat-hil calibrate --only imu` on a miscalibrated SITL: gyro bias, accelerometer offset and
scale (six faces), mounting tilt (level face), and the checks that refuse a bad measurement.

The SITL's IMU model gets known fixed errors (`--miscalibrate SEED`: gyro bias up to
0.05 rad/s, accelerometer bias up to 0.3 m/s^2 and scale up to 3 % per axis, mounting tilt up
to 5 deg) on top of its own turn-on draws; the step must recover what the IMU has (the
model's own values, read from the twin after the run) to the issue's goals. The scripted
operator places the robot with the SITL's test stand (Sitl.hold).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calibration.file import Calibration, FeetCalibration, ServoCalibration, load
from calibration.imu import (
    FACES,
    STILL_GYRO_STD,
    G,
    NotStill,
    gyro_bias,
    mounting_from_level,
    quat_matrix,
    solve_six,
)
from calibration.operator import STANDING
from rat_hil.bench.calibration.in_sitl import imu_errors
from rat_hil.bench.calibration.operator import ScriptedOperator, sitl_in_thread
from rat_hil.cli import calibrate as cli
from rat_hil.cli.main import build_parser
from rat_hil.protocol import DEFAULT_SERVO_CALIBRATION
from rat_hil.sim.sitl import ImuErrors

pytestmark = pytest.mark.timeout(300)

# issue 11's goals
GYRO_TOL = 0.005  # rad/s
ACC_TOL = 0.05  # m/s^2
TILT_TOL_DEG = 0.5
SCALE_TOL = 0.005  # (no goal in the issue: a tenth of the injected range's 3 % plus the model's)


def calibrate_imu(path: str, out: Path, op: ScriptedOperator) -> int:
    args = build_parser().parse_args(
        ["calibrate", "--port", path, "--robot-id", "0", "--only", "imu", "--out", str(out)]
    )
    return cli.main(args, operator=op)


@pytest.mark.parametrize("seed", [1, 7])
def test_imu_is_recovered_and_the_other_parts_kept(seed: int, tmp_path: Path) -> None:
    out = tmp_path / "cal.toml"
    servos = (ServoCalibration.from_firmware_row(DEFAULT_SERVO_CALIBRATION),) * 8
    feet = FeetCalibration(threshold=(0.1, 0.2, 0.3, 0.4))
    Calibration(robot_id=0, servos=servos, feet=feet).save(out)  # earlier calibrations
    with sitl_in_thread(miscalibrate=seed) as (sitl, path, events):
        op = ScriptedOperator(sitl.twin.servo_setpoints, sitl=sitl)
        assert calibrate_imu(path, out, op) == cli.EXIT_OK
        cal = load(out, robot_id=0)
        err = imu_errors(sitl, cal.imu)
    assert cal.servos == servos and cal.feet == feet  # kept
    assert op.placed == ["standing", *(f.name for f in FACES), "standing"]
    injected = ImuErrors.draw(seed)
    assert np.abs(injected.gyro_bias).max() > 0.01 and np.abs(injected.acc_bias).max() > 0.1
    assert injected.tilt_deg() > 1.0  # errors worth measuring were injected
    assert err["gyro_err"] <= GYRO_TOL, err
    assert err["acc_err"] <= ACC_TOL, err
    assert err["tilt_err_deg"] <= TILT_TOL_DEG, err
    assert err["acc_scale_err"] <= SCALE_TOL, err
    print(f"seed {seed}: {err}")


def test_declined_imu_step_moves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "cal.toml"
    with sitl_in_thread(miscalibrate=2) as (sitl, path, events):
        op = ScriptedOperator(sitl.twin.servo_setpoints, answers=[False], sitl=sitl)
        assert calibrate_imu(path, out, op) == cli.EXIT_ABORTED
        assert sitl.episodes == 0 and not out.exists() and not op.placed
        op = ScriptedOperator(sitl.twin.servo_setpoints, answers=[True, False], sitl=sitl)
        assert calibrate_imu(path, out, op) == cli.EXIT_ABORTED  # measured, not written
        assert not out.exists()


def test_a_face_placed_wrongly_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """An operator who holds the robot nose up when asked for nose down: refused, every
    try, with the face named; nothing written."""
    out = tmp_path / "cal.toml"
    nose_up = next(f for f in FACES if f.name == "nose_up")
    with sitl_in_thread(miscalibrate=4) as (sitl, path, events):
        op = ScriptedOperator(sitl.twin.servo_setpoints, sitl=sitl, misplace={"nose_down": nose_up})
        assert calibrate_imu(path, out, op) == cli.EXIT_ABORTED
    assert op.placed.count("nose_down") == 3 and not out.exists()
    err = capsys.readouterr().err
    assert "face nose_down failed 3 times" in err and "deg from the expected" in err
    assert "nothing was written" in err


def test_a_robot_left_standing_is_not_a_face(tmp_path: Path, capsys: pytest.CaptureFixture):
    """Not lifted for the upside-down face: gravity on the wrong axis, refused."""
    out = tmp_path / "cal.toml"
    with sitl_in_thread(miscalibrate=4) as (sitl, path, events):
        op = ScriptedOperator(
            sitl.twin.servo_setpoints, sitl=sitl, misplace={"upside_down": STANDING}
        )
        assert calibrate_imu(path, out, op) == cli.EXIT_ABORTED
    assert not out.exists() and "face upside_down failed" in capsys.readouterr().err


def _rot(rpy_deg: tuple[float, float, float]) -> np.ndarray:
    from mujoco_twin import ImuSpec

    return ImuSpec(mount_rpy_deg=rpy_deg).mount_matrix()


def test_six_faces_solve_exactly() -> None:
    """Noise-free readings of a known part: offset, scale and tilt come back exactly."""
    m = _rot((3.0, -2.0, 0.0))
    d = np.array([1.02, 0.97, 1.01])
    b = np.array([0.25, -0.1, 0.3])
    means = {f.name: d * (m.T @ (G * np.asarray(f.up))) + b for f in FACES}
    offset, scale, k = solve_six(means)
    np.testing.assert_allclose(offset, b, atol=1e-12)
    np.testing.assert_allclose(scale, d, atol=1e-12)
    np.testing.assert_allclose(k, np.diag(d) @ m.T, atol=1e-12)
    q, tilt = mounting_from_level(means["level"], offset, scale)
    np.testing.assert_allclose(quat_matrix(q)[2], m[2], atol=1e-12)  # trunk z, sensor axes
    assert tilt == pytest.approx(np.degrees(np.arccos(m[2, 2])), abs=1e-9)
    assert mounting_from_level([0, 0, G], [0, 0, 0], [1, 1, 1]) == ((1.0, 0.0, 0.0, 0.0), 0.0)
    broken = {**means, "level": means["level"] * 3.0}  # 3 g on a level face
    with pytest.raises(ValueError, match="outside"):
        solve_six(broken)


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
