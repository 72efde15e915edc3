"""`rat-hil calibrate --only feet` on a miscalibrated SITL, and its margin check.

The SITL's foot sensors get a known offset (up to 0.1 N) and gain (up to 20 %) per foot
(`--miscalibrate SEED`); lifted, a foot reads its offset, standing its share of the robot's
weight through the gain. The scripted operator lifts the robot with the SITL's test stand.
The servos are calibrated first (the ideal table uploaded), as docs/calibration.md asks: on
its uncalibrated servos seed 7's robot stands on three feet and the margin check refuses.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import mujoco_twin
from calibration.feet import THRESHOLD_FRACTION, MarginTooSmall, thresholds
from calibration.file import Calibration, ImuCalibration, load
from calibration.operator import STANDING
from rat_hil.bench.calibration.in_sitl import upload_ideal_servos
from rat_hil.bench.calibration.operator import ScriptedOperator, sitl_in_thread
from rat_hil.cli import calibrate as cli
from rat_hil.cli.main import build_parser
from rat_hil.sim.sitl import FootErrors

pytestmark = pytest.mark.timeout(300)


def calibrate_feet(path: str, out: Path, op: ScriptedOperator) -> int:
    args = build_parser().parse_args(
        ["calibrate", "--port", path, "--robot-id", "0", "--only", "feet", "--out", str(out)]
    )
    return cli.main(args, operator=op)


@pytest.mark.parametrize("seed", [1, 7])
def test_thresholds_sit_between_lifted_and_standing(seed: int, tmp_path: Path) -> None:
    out = tmp_path / "cal.toml"
    imu = ImuCalibration(gyro_bias=(0.01, 0.0, 0.0))
    with sitl_in_thread(miscalibrate=seed) as (sitl, path, events):
        servos = upload_ideal_servos(path, seed).servos
        Calibration(robot_id=0, servos=servos, imu=imu).save(out)  # earlier calibrations
        op = ScriptedOperator(sitl.twin.servo_setpoints, sitl=sitl)
        assert calibrate_feet(path, out, op) == cli.EXIT_OK
    assert op.placed == ["lifted", "standing"]
    # each placement's mean readings, to the millinewton (float32 telemetry once printed as
    # 0.12300000339746475)
    reading = r"-?\d+\.\d{3}"
    said = [t for t in op.said if t.startswith(("lifted:", "standing:"))]
    assert len(said) == 2, op.said
    for text in said:
        assert re.fullmatch(
            rf"(lifted|standing): \[{reading}(, {reading}){{3}}\] N over \d+ ticks", text
        ), text
    cal = load(out, robot_id=0)
    assert cal.imu == imu and cal.servos == servos  # kept
    e = FootErrors.draw(seed)
    offset, gain = np.asarray(e.offset_n), np.asarray(e.gain)
    feet = cal.feet
    lifted, standing = np.array(feet.unloaded), np.array(feet.loaded)
    np.testing.assert_allclose(lifted, offset, atol=0.005)  # lifted: the sensor's offset
    # standing still on flat ground the four normal forces carry the robot's weight: the
    # readings turned back into newtons with the injected errors must add up to it
    m = mujoco_twin.Twin("plane").model
    weight = float(m.body_subtreemass[m.jnt_bodyid[0]] * -m.opt.gravity[2])
    forces = (standing - offset) / gain
    assert abs(forces.sum() - weight) < 0.03 * weight, (forces, weight)
    # and each foot carries about its share at the settled start pose (measured within 0.02 N)
    np.testing.assert_allclose(
        forces, mujoco_twin.Twin("plane").read_sample().foot_force, atol=0.05
    )
    th = np.array(feet.threshold)
    np.testing.assert_allclose(th, lifted + THRESHOLD_FRACTION * (standing - lifted))
    assert np.all((lifted < th) & (th < standing))
    print(
        f"seed {seed}: thresholds {np.round(th, 3)} (readings), standing forces "
        f"{np.round(forces, 3)} N (sum {forces.sum():.3f}, weight {weight:.3f})"
    )


def test_a_robot_not_lifted_is_refused_by_the_margin_check(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    out = tmp_path / "cal.toml"
    with sitl_in_thread(miscalibrate=2) as (sitl, path, events):
        upload_ideal_servos(path, 2)
        op = ScriptedOperator(sitl.twin.servo_setpoints, sitl=sitl, misplace={"lifted": STANDING})
        assert calibrate_feet(path, out, op) == cli.EXIT_ABORTED
    err = capsys.readouterr().err
    assert "too close loaded and unloaded" in err and "fl: lifted" in err
    assert "nothing was written" in err and not out.exists()


def test_declined_feet_step_moves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "cal.toml"
    with sitl_in_thread(miscalibrate=2) as (sitl, path, events):
        op = ScriptedOperator(sitl.twin.servo_setpoints, answers=[False], sitl=sitl)
        assert calibrate_feet(path, out, op) == cli.EXIT_ABORTED
        assert sitl.episodes == 0 and not op.placed and not out.exists()


def test_the_margin_check() -> None:
    rng = np.random.default_rng(0)
    lifted = rng.normal(0.05, 0.002, (60, 4))
    standing = rng.normal([0.6, 0.6, 0.5, 0.5], 0.002, (60, 4))
    res = thresholds(lifted, standing)
    np.testing.assert_allclose(
        res.threshold,
        0.05 + THRESHOLD_FRACTION * (np.array([0.6, 0.6, 0.5, 0.5]) - 0.05),
        atol=0.002,
    )
    reversed_rr = standing.copy()
    reversed_rr[:, 3] = -standing[:, 3]  # a sensor wired the other way round
    with pytest.raises(MarginTooSmall, match=r"rr: lifted .* separation of -"):
        thresholds(lifted, reversed_rr)
    noisy = standing + rng.normal(0.0, 0.1, standing.shape)  # 6 sigma of noise > 0.5 N
    with pytest.raises(MarginTooSmall, match="needs >="):
        thresholds(lifted, noisy)
    with pytest.raises(ValueError, match="at least 10"):
        thresholds(lifted[:3], standing)
