"""IMU calibration (`rat-hil calibrate --only imu`): gyro bias, accelerometer offset and scale
from six orientations (PX4-style), mounting tilt from the level orientation.

One armed session (after the operator confirms), the robot holding its neutral pose:

1. gyro bias: the robot STANDING on level ground, left SETTLE_S to come to rest, then
   GYRO_WINDOW_S of per-tick telemetry averaged. The stillness check refuses a window in
   which the robot moved (someone touched it, it was still settling): per axis the gyro's
   standard deviation must stay under STILL_GYRO_STD (the BMI088-like model's tick noise is
   about 1.3 mrad/s, a slight touch is tens) and its drift between the window's halves under
   STILL_GYRO_DRIFT; a refused window is measured again, up to TRIES times.
2. accelerometer: the operator places the robot in each of the six FACES (a trunk axis
   straight up or down; held by hand or in a jig), FACE_SETTLE_S, then FACE_WINDOW_S averaged
   after the same stillness check on the gyro and one on the accelerometer (STILL_ACC_*); a
   face whose gravity is more than FACE_TOL_DEG off the expected axis is placed again. With
   the sensor model y = D M^T x + b (D = diag(scale), M the mounting, x = g * up),
   the six means give b = their mean (the +axis and -axis faces cancel the rest) and the
   columns K_i = (y(+i) - y(-i)) / 2g = D M^T e_i; row j of K is scale_j times a unit vector,
   so scale_j = |K row j| (free of the mounting's first-order effect).
3. mounting: the level face's mean, corrected, (y - b) / scale = M^T g e_z, is the trunk's
   up axis in the sensor frame; the mounting is the shortest rotation of it onto e_z (IMU
   frame -> trunk frame). Only the tilt (roll, pitch) is observable this way: the yaw about
   the vertical is left 0 (a mounting yaw would need a heading reference).

Accuracy on 20 miscalibrated SITLs: docs/results/calibration.md. Only the fixed part of a bias
survives a power cycle: a part's turn-on bias changes at every start (the SITL's IMU model
draws it at every arm, so the whole procedure is one armed session).

The SITL feeds the IMU model's readings to the firmware only in observation mode
"estimated" (the other modes are the paper's privileged observation), so the step asks for
that mode where the firmware has an estimator; a robot's telemetry is its IMU in any mode.
The firmware takes no IMU calibration yet: the result is the file's [imu] part.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from calibration.operator import STANDING, Aborted, Operator, Placement

if TYPE_CHECKING:  # the robot interface a procedure drives (any backend that has it)
    from rat_hil.robot.capabilities import CalibrationRobot

SETTLE_S = 1.5
GYRO_WINDOW_S = 2.0
STILL_GYRO_STD = 0.01  # rad/s per axis over the window
STILL_GYRO_DRIFT = 0.005  # rad/s between the means of the window's halves
TRIES = 3
#: a face: time to come to rest after the operator placed it, then the averaged window
FACE_SETTLE_S = 0.5
FACE_WINDOW_S = 1.0
#: accelerometer stillness: the model's tick noise is about 0.01 m/s^2 per axis
STILL_ACC_STD = 0.05  # m/s^2 per axis over the window
STILL_ACC_DRIFT = 0.02  # m/s^2 between the means of the window's halves
#: a face's gravity must be this close to the expected axis (mounting <= 5 deg + placing)
FACE_TOL_DEG = 20.0
#: standard gravity (m/s^2): what the accelerometer's scale is referred to (PX4 does the same)
G = 9.80665
#: an accelerometer scale outside this is a wrong placement or a broken part, not calibration
SCALE_RANGE = (0.8, 1.2)


@dataclass(frozen=True)
class GyroBias:
    bias: tuple[float, float, float]  # rad/s, the window's mean
    std: tuple[float, float, float]  # rad/s, per axis over the window
    ticks: int
    tries: int


@dataclass(frozen=True)
class AccelCalibration:
    offset: tuple[float, float, float]  # m/s^2, subtracted from the reading ...
    scale: tuple[float, float, float]  # ... then divided by this, per axis
    mounting: tuple[float, float, float, float]  # w, x, y, z: IMU frame -> trunk frame
    tilt_deg: float  # the mounting's tilt (angle of the sensor's z from the trunk's)
    faces: dict[str, tuple[float, float, float]]  # each face's mean reading, m/s^2


@dataclass(frozen=True)
class ImuResult:
    gyro: GyroBias
    accel: AccelCalibration


class NotStill(ValueError):
    """The window shows motion: the bias would be wrong."""


def gyro_bias(gyro: Sequence[Sequence[float]] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mean, std) per axis of a still window of gyro samples; NotStill if it moved."""
    return _still(gyro, STILL_GYRO_STD, STILL_GYRO_DRIFT, "gyro", "rad/s")


def _still(
    samples: Sequence[Sequence[float]] | np.ndarray,
    std_max: float,
    drift_max: float,
    what: str,
    unit: str,
) -> tuple[np.ndarray, np.ndarray]:
    g = np.asarray(samples, np.float64)
    if g.ndim != 2 or g.shape[1] != 3 or g.shape[0] < 20:
        raise ValueError(f"need at least 20 samples of 3 axes, got shape {g.shape}")
    mean, std = g.mean(axis=0), g.std(axis=0)
    half = g.shape[0] // 2
    drift = np.abs(g[:half].mean(axis=0) - g[half:].mean(axis=0))
    if std.max() > std_max or drift.max() > drift_max:
        raise NotStill(
            f"the robot moved: {what} std {np.round(std, 4).tolist()} {unit} (limit "
            f"{std_max}), drift {np.round(drift, 4).tolist()} {unit} (limit "
            f"{drift_max})"
        )
    return mean, std


# ---- the six faces ------------------------------------------------------------------------------
def _faces() -> tuple[Placement, ...]:
    return (
        Placement(
            "level",
            "place the robot LEVEL, on its feet (a level table or jig; the trunk level)",
            (0.0, 0.0, 1.0),
        ),
        Placement(
            "upside_down", "place the robot UPSIDE DOWN, on its back, level", (0.0, 0.0, -1.0)
        ),
        Placement(
            "nose_down",
            "hold the robot NOSE DOWN, the front pointing straight at the floor",
            (-1.0, 0.0, 0.0),
        ),
        Placement(
            "nose_up", "hold the robot NOSE UP, the front pointing straight up", (1.0, 0.0, 0.0)
        ),
        Placement(
            "left_down", "place the robot on its LEFT side, the back vertical", (0.0, -1.0, 0.0)
        ),
        Placement(
            "right_down", "place the robot on its RIGHT side, the back vertical", (0.0, 1.0, 0.0)
        ),
    )


FACES = _faces()


def solve_six(means: dict[str, Sequence[float]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(offset, scale, K) from the six faces' mean readings (m/s^2; keys: FACES' names).

    K = D M^T: column i is the reading of a unit gravity along trunk axis i, offset-free."""
    y = {f.name: np.asarray(means[f.name], np.float64) for f in FACES}
    offset = np.mean([y[f.name] for f in FACES], axis=0)
    plus = {int(np.argmax(np.abs(f.up))): f.name for f in FACES if max(f.up) > 0}
    minus = {int(np.argmax(np.abs(f.up))): f.name for f in FACES if min(f.up) < 0}
    k = np.column_stack([(y[plus[i]] - y[minus[i]]) / (2.0 * G) for i in range(3)])
    scale = np.linalg.norm(k, axis=1)
    if scale.min() < SCALE_RANGE[0] or scale.max() > SCALE_RANGE[1]:
        raise ValueError(
            f"accelerometer scale {np.round(scale, 3).tolist()} outside "
            f"{SCALE_RANGE}: a face was placed wrongly, or the part is broken"
        )
    return offset, scale, k


def mounting_from_level(
    level: Sequence[float], offset: Sequence[float], scale: Sequence[float]
) -> tuple[tuple[float, float, float, float], float]:
    """(quaternion w x y z IMU -> trunk, tilt in degrees) from the level face's mean: the
    shortest rotation of the measured up axis onto the trunk's z (its yaw is 0)."""
    c = (np.asarray(level, np.float64) - np.asarray(offset)) / np.asarray(scale)
    u = c / np.linalg.norm(c)
    z = np.array([0.0, 0.0, 1.0])
    cos = float(np.clip(u @ z, -1.0, 1.0))
    axis = np.cross(u, z)
    n = float(np.linalg.norm(axis))
    if n < 1e-12:
        return (1.0, 0.0, 0.0, 0.0), 0.0
    angle = float(np.arctan2(n, cos))
    axis /= n
    h = 0.5 * angle
    q = (float(np.cos(h)), *map(float, np.sin(h) * axis))
    return q, float(np.degrees(angle))  # type: ignore[return-value]


def quat_matrix(q: Sequence[float]) -> np.ndarray:
    """The rotation matrix of a unit quaternion w, x, y, z."""
    w, x, y, z = (float(v) for v in q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


# ---- the procedure -----------------------------------------------------------------------------
def record(robot: CalibrationRobot, seconds: float, action: Any = None) -> list[Any]:
    """Hold the neutral pose (or `action`) for `seconds`; the tick telemetry of those
    clusters."""
    from rat_hil.core.config import N_SERVOS

    info = robot.info
    neutral = np.zeros(N_SERVOS) if action is None else np.asarray(action, np.float64)
    first = None
    for _ in range(int(np.ceil(seconds * info.tick_hz / info.n_step))):
        state = robot.step(neutral)
        first = state.cluster_id if first is None else first
    robot.keepalive()
    robot.idle(0.05)  # the last tick's telemetry follows its cluster state
    return [t for t in robot.ticks() if first is not None and t.cluster_id >= first]


def _settle(robot: CalibrationRobot, seconds: float) -> None:
    record(robot, seconds)


def measure_gyro(robot: CalibrationRobot, operator: Operator) -> GyroBias:
    """The gyro bias of an armed robot standing still (step 1 of the module doc)."""
    operator.place(STANDING, robot.idle)
    _settle(robot, SETTLE_S)
    why = ""
    for attempt in range(1, TRIES + 1):
        window = record(robot, GYRO_WINDOW_S)
        try:
            mean, std = gyro_bias([t.gyro for t in window])
        except NotStill as exc:
            why = str(exc)
            operator.say(f"gyro bias, try {attempt} of {TRIES}: {why}; measuring again")
            continue
        return GyroBias(
            tuple(map(float, mean)),
            tuple(map(float, std)),  # type: ignore[arg-type]
            len(window),
            attempt,
        )
    raise Aborted(f"the robot was never still for {GYRO_WINDOW_S:g} s ({why})")


def measure_face(robot: CalibrationRobot, operator: Operator, face: Placement) -> np.ndarray:
    """The mean accelerometer reading of one face, placed, still and the right way up."""
    why = ""
    for attempt in range(1, TRIES + 1):
        operator.place(face, robot.idle)
        _settle(robot, FACE_SETTLE_S)
        window = record(robot, FACE_WINDOW_S)
        try:
            _still([t.gyro for t in window], STILL_GYRO_STD, 2 * STILL_GYRO_DRIFT, "gyro", "rad/s")
            mean, _ = _still(
                [t.acc for t in window], STILL_ACC_STD, STILL_ACC_DRIFT, "accelerometer", "m/s^2"
            )
        except NotStill as exc:
            why = str(exc)
            operator.say(f"{face.name}, try {attempt} of {TRIES}: {why}; hold it still")
            continue
        off = np.degrees(
            np.arccos(np.clip(mean @ np.asarray(face.up) / np.linalg.norm(mean), -1.0, 1.0))
        )
        if off > FACE_TOL_DEG:
            why = (
                f"gravity reads {np.round(mean, 2).tolist()} m/s^2, {off:.0f} deg from the "
                f"expected {face.name} axis (limit {FACE_TOL_DEG:g})"
            )
            operator.say(f"{face.name}, try {attempt} of {TRIES}: {why}; place it again")
            continue
        operator.say(f"{face.name}: {np.round(mean, 3).tolist()} m/s^2 over {len(window)} ticks")
        return mean
    raise Aborted(f"face {face.name} failed {TRIES} times ({why})")


def measure_accel(robot: CalibrationRobot, operator: Operator) -> AccelCalibration:
    """The six faces (step 2) and the mounting from the level one (step 3)."""
    means = {f.name: measure_face(robot, operator, f) for f in FACES}
    try:
        offset, scale, _ = solve_six(means)
    except ValueError as exc:
        raise Aborted(str(exc)) from None
    q, tilt = mounting_from_level(means["level"], offset, scale)
    return AccelCalibration(_t3(offset), _t3(scale), q, tilt, {k: _t3(v) for k, v in means.items()})


def measure_imu(robot: CalibrationRobot, operator: Operator) -> ImuResult:
    """Arm (after the operator confirms), gyro bias standing, six faces; disarms at the end.

    robot: a connected LinkRobot with tick telemetry on (and, on the SITL, observation mode
    "estimated": see the module doc). Raises Aborted if declined or never still.
    """
    if not operator.confirm(
        "The robot will be ARMED and hold its neutral pose: first standing still on level "
        "ground (about 4 s, do not touch it), then placed by you in 6 orientations (about 2 s "
        "each, held still). Go?",
        robot.idle,
    ):
        raise Aborted("not confirmed: nothing was armed")
    robot.reset()
    gyro = measure_gyro(robot, operator)
    accel = measure_accel(robot, operator)
    operator.place(STANDING, robot.idle)
    robot.disarm()
    return ImuResult(gyro, accel)


def _t3(v: Any) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))
