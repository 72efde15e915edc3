"""The hips' zeros seen by the robot's own IMU: a check of the jog (calibration/servos.py).

Standing on level ground with every servo at its (jogged) zero, hip k is swung to +DELTA_RAD
and to -DELTA_RAD about its zero, and back, and the trunk's tilt is read from the
accelerometer's mean in each pose. A leg that stands vertical at its zero lifts the trunk by
L (1 - cos q): the same at +-DELTA_RAD when the zero is right, and by 2 L sin(DELTA_RAD) e
more on one side when the zero is off by e. So the difference of the two tilts is a measure
of e, the twin's physics (a rigid vertical leg it is not: knee spring, feet that roll and
slide, four feet on a plane) gives what it is at e = 0 and how fast it grows with e
(TWIN_TILT below, measured on the twin by `python -m rat_hil.bench.twin_tilt`: a quadratic in e,
the rear legs' is far from a line). The estimate of e is the e whose predicted difference is
nearest (least squares) the measured one. The difference of two
readings of one sensor within seconds does not see its mounting tilt or its bias, so this
runs before the IMU step (the mounting turns it by up to 5 deg and the accelerometer's scale
error stretches it by up to 3 %: part of the check's noise).

It is a CHECK, not a refinement: on the miscalibrated SITL its estimate is off the truth by
up to about 0.04 rad (docs/results/calibration.md; the four feet on the floor do not come
back to the same stance after every swing), ten to forty times the jog's own error, so it
flags a hip whose zero looks off by more than CHECK_RAD (a pose matched wrongly by eye, a horn
slipped) and changes nothing. Beyond the model's +-MODEL_ERROR_RAD the estimate falls short
(a rear-right hip 0.15 rad off was estimated 0.08), still beyond CHECK_RAD.

Only the hips: a reel's zero moves the leg's length to first order at its zero, and the tilt
it makes is the same for any zero error to first order (nothing to tell it by).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from calibration.file import ServoCalibration
from calibration.imu import record
from calibration.operator import STANDING, Operator
from rat_hil.core.config import N_SERVOS

if TYPE_CHECKING:  # the robot interface a procedure drives (any backend that has it)
    from rat_hil.robot.capabilities import CalibrationRobot

#: the hips, servo indices (mujoco_twin.ACTUATOR_NAMES: fl_hip fl_reel fr_hip fr_reel ...)
HIPS = (0, 2, 4, 6)
#: each hip is swung this far (rad) either side of its zero
DELTA_RAD = 0.3
#: per pose: settle, then average the accelerometer
SETTLE_S = 1.0
WINDOW_S = 1.0
#: the zero error (rad) the twin model is measured with, either side
MODEL_ERROR_RAD = 0.05
#: the estimate is looked for within this (rad) of the jogged zero
SEARCH_RAD = 0.2
Model = dict[int, tuple[tuple[float, float], ...]]
#: per hip: the tilt difference (roll, pitch; rad) at zero error, its change per rad of zero
#: error and half its second derivative (d0, s, c: d0 + s e + c e^2), on the twin (legacy
#: legs, plane). Measured with `python -m rat_hil.bench.twin_tilt` (an error-free SITL, the
#: default table; tests/test_servo_tilt_check.py measures it again)
TWIN_TILT: Model = {
    0: ((0.00995, -0.00968), (-0.32250, 0.15390), (0.53738, 0.59330)),
    2: ((-0.00813, -0.00998), (0.26887, 0.13844), (-1.20038, 0.40907)),
    4: ((-0.05971, -0.05147), (-0.51741, -0.23239), (-0.57645, -1.51069)),
    6: ((0.05669, -0.05011), (0.50526, -0.23971), (1.79601, -2.02376)),
}
#: a hip whose estimated zero error exceeds this (rad) is flagged (module doc): the estimate's
#: error on good zeros was up to 0.041 rad over seeds 1..8 of the miscalibrated SITL
CHECK_RAD = 0.05


@dataclass(frozen=True)
class HipTilt:
    servo: int
    #: the trunk's tilt (rad, about the sensor's x and y: roll, pitch) at +DELTA minus at -DELTA
    diff: tuple[float, float]


def calibrated_action(q_rad: float, fit: ServoCalibration, table_row: Sequence[float]) -> float:
    """The normalised action that makes the robot's current table (table_row) send the pulse
    the fitted calibration `fit` sends for the angle q_rad (the jog's result is not uploaded
    yet: the refinement moves through the robot's table)."""
    from rat_hil.native.binding import servo_cal, us_to_angle

    us = fit.neutral_us + fit.direction * fit.us_per_rad * q_rad
    q = us_to_angle(float(us), servo_cal(*table_row))
    return float(np.clip(q / (math.pi / 2), -1.0, 1.0))


def tilt_of(acc: np.ndarray) -> np.ndarray:
    """Roll and pitch (rad) of the gravity the accelerometer's mean reads (sensor axes)."""
    g = np.asarray(acc, np.float64) / np.linalg.norm(acc)
    return np.array([math.atan2(g[1], g[2]), math.atan2(-g[0], math.hypot(g[1], g[2]))])


def measure_hip_tilts(
    robot: CalibrationRobot,
    operator: Operator,
    fits: Sequence[ServoCalibration],
    hips: Sequence[int] = HIPS,
) -> list[HipTilt]:
    """Armed, standing: for each hip the tilt at +DELTA minus the tilt at -DELTA (about the
    jogged zeros `fits`, all servos). robot: a LinkRobot with tick telemetry (the IMU's
    readings: observation mode "estimated" on the SITL). Leaves it armed."""
    table = robot.calibration
    zero = np.array([calibrated_action(0.0, f, table[k]) for k, f in enumerate(fits)])
    operator.place(STANDING, robot.idle)
    out = []
    for i, k in enumerate(hips):
        operator.say(
            f"[tilt {i + 1}/{len(hips)}] servo {k}: swinging the hip "
            f"+-{DELTA_RAD} rad about its zero, the robot standing: keep it still"
        )
        tilts = []
        for q in (DELTA_RAD, -DELTA_RAD):
            a = zero.copy()
            a[k] = calibrated_action(q, fits[k], table[k])
            record(robot, SETTLE_S, a)
            window = record(robot, WINDOW_S, a)
            tilts.append(tilt_of(np.mean([t.acc for t in window], axis=0)))
        record(robot, SETTLE_S, zero)
        d = tilts[0] - tilts[1]
        out.append(HipTilt(k, (float(d[0]), float(d[1]))))
        operator.say(
            f"servo {k}: tilt at +{DELTA_RAD} minus at -{DELTA_RAD}: roll "
            f"{math.degrees(d[0]):+.3f} deg, pitch {math.degrees(d[1]):+.3f} deg"
        )
    return out


@dataclass(frozen=True)
class HipCheck:
    servo: int
    diff: tuple[float, float]  # measured (rad)
    zero_error_rad: float  # the estimate: the jogged zero minus the true one
    flagged: bool


def estimate(tilts: Sequence[HipTilt], model: Model | None = None) -> list[HipCheck]:
    """Per hip, the zero error whose predicted tilt difference is nearest the measured one."""
    model = TWIN_TILT if model is None else model
    e = np.linspace(-SEARCH_RAD, SEARCH_RAD, 4001)  # 0.1 mrad apart
    out = []
    for t in tilts:
        d0, s, c = (np.asarray(v, np.float64) for v in model[t.servo])
        pred = d0[None, :] + e[:, None] * s[None, :] + (e * e)[:, None] * c[None, :]
        best = float(e[np.argmin(((pred - np.asarray(t.diff)) ** 2).sum(axis=1))])
        out.append(HipCheck(t.servo, t.diff, best, abs(best) > CHECK_RAD))
    return out


def check_hips(
    robot: CalibrationRobot, operator: Operator, fits: Sequence[ServoCalibration]
) -> list[HipCheck]:
    """measure_hip_tilts + estimate, with what the operator is told."""
    checks = estimate(measure_hip_tilts(robot, operator, fits))
    for c in checks:
        verdict = (
            f"LOOKS OFF: jog servo {c.servo}'s ZERO again"
            if c.flagged
            else f"ok (within {CHECK_RAD} rad)"
        )
        operator.say(
            f"servo {c.servo} tilt check: zero error {c.zero_error_rad:+.3f} rad "
            f"(+-{CHECK_RAD}): {verdict}"
        )
    return checks


def measure_model(
    robot: CalibrationRobot,
    operator: Operator,
    fits: Sequence[ServoCalibration],
    error_rad: float = MODEL_ERROR_RAD,
) -> Model:
    """TWIN_TILT from a robot whose calibration `fits` is right (an error-free SITL with the
    default table): each hip measured with its zero moved by -error_rad, 0, +error_rad."""
    import dataclasses

    out = {}
    for k in HIPS:
        diffs = []
        for e in (-error_rad, 0.0, error_rad):
            f = list(fits)
            # a jogged zero e rad from the true one: the pulse the true angle e has
            f[k] = dataclasses.replace(
                fits[k], neutral_us=fits[k].neutral_us + e * fits[k].direction * fits[k].us_per_rad
            )
            diffs.append(np.asarray(measure_hip_tilts(robot, operator, f, [k])[0].diff))
        sens = (diffs[2] - diffs[0]) / (2 * error_rad)
        curv = (diffs[2] + diffs[0] - 2 * diffs[1]) / (2 * error_rad**2)
        out[k] = tuple(tuple(map(float, v)) for v in (diffs[1], sens, curv))
    return out


class _Unattended:
    """The operator of measure_model on the SITL: it starts standing, nobody places it."""

    def say(self, text: str) -> None:
        pass

    def place(self, placement: Any, idle: Any) -> None:
        pass


def twin_model(path: str) -> Model:
    """TWIN_TILT measured on the error-free SITL (default table) on the pty `path`
    (`python -m rat_hil.bench.twin_tilt` prints it)."""
    from rat_hil.protocol import DEFAULT_SERVO_CALIBRATION
    from rat_hil.robot.factory import robot_for

    fits = [ServoCalibration.from_firmware_row(DEFAULT_SERVO_CALIBRATION)] * N_SERVOS
    with robot_for(path, telemetry=True, obs_mode="estimated") as robot:
        robot.reset()
        return measure_model(robot, _Unattended(), fits)  # type: ignore[arg-type]
