"""IMU calibration, the gyro-bias step: the robot stands still, the gyro's mean is its bias.

The robot is armed at its neutral pose (after the operator confirms), left SETTLE_S to come
to rest, then GYRO_WINDOW_S of per-tick telemetry is averaged. The stillness check refuses a
window in which the robot moved (someone touched it, it was still settling): per axis the
gyro's standard deviation must stay under STILL_GYRO_STD (the BMI088-like model's tick noise
is about 1.3 mrad/s, a slight touch is tens) and its drift between the window's halves under
STILL_GYRO_DRIFT; a refused window is measured again, up to GYRO_TRIES times.

Accuracy: the mean of 120 ticks of 8 samples each; the model's noise (about 4 mrad/s per
sample) alone leaves 0.1 mrad/s; measured at most 1.2 mrad/s on 20 miscalibrated SITLs
(docs/results/calibration.md), under the 0.005 rad/s goal. Only the fixed part of a bias
survives a power cycle: a part's turn-on bias changes at every start.

Not built yet: the accelerometer's 6-orientation offsets and scales and the mounting rotation
(the file keeps what it had, identity by default), and the firmware using any of it.

The SITL feeds the IMU model's readings to the firmware only in observation mode
"estimated" (the other modes are the paper's privileged observation), so the step asks for
that mode where the firmware has an estimator; a robot's telemetry is its IMU in any mode.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from calibration.servos import Aborted, Operator

SETTLE_S = 1.5
GYRO_WINDOW_S = 2.0
STILL_GYRO_STD = 0.01  # rad/s per axis over the window
STILL_GYRO_DRIFT = 0.005  # rad/s between the means of the window's halves
GYRO_TRIES = 3


@dataclass(frozen=True)
class GyroBias:
    bias: tuple[float, float, float]  # rad/s, the window's mean
    std: tuple[float, float, float]  # rad/s, per axis over the window
    ticks: int
    tries: int


class NotStill(ValueError):
    """The window shows motion: the bias would be wrong."""


def gyro_bias(gyro: Sequence[Sequence[float]] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mean, std) per axis of a still window of gyro samples; NotStill if it moved."""
    g = np.asarray(gyro, np.float64)
    if g.ndim != 2 or g.shape[1] != 3 or g.shape[0] < 20:
        raise ValueError(f"need at least 20 samples of 3 axes, got shape {g.shape}")
    mean, std = g.mean(axis=0), g.std(axis=0)
    half = g.shape[0] // 2
    drift = np.abs(g[:half].mean(axis=0) - g[half:].mean(axis=0))
    if std.max() > STILL_GYRO_STD or drift.max() > STILL_GYRO_DRIFT:
        raise NotStill(f"the robot moved: gyro std {np.round(std, 4).tolist()} rad/s (limit "
                       f"{STILL_GYRO_STD}), drift {np.round(drift, 4).tolist()} rad/s (limit "
                       f"{STILL_GYRO_DRIFT})")  # fmt: skip
    return mean, std


def measure_gyro_bias(robot: Any, operator: Operator) -> GyroBias:
    """Arm (after the operator confirms), hold neutral, measure; disarms at the end.

    robot: a connected LinkRobot with tick telemetry on (and, on the SITL, observation mode
    "estimated": see the module doc). Raises Aborted if declined or never still.
    """
    from rat_hil.config import N_SERVOS

    if not operator.confirm(
        "The robot will be ARMED and hold its neutral pose, standing still on level ground "
        "for about 4 s; do not touch it. Go?", robot.idle
    ):  # fmt: skip
        raise Aborted("not confirmed: nothing was armed")
    info = robot.info
    cluster_s = info.n_step / info.tick_hz
    neutral = np.zeros(N_SERVOS)
    robot.reset()
    for _ in range(int(np.ceil(SETTLE_S / cluster_s))):
        robot.step(neutral)
    why = ""
    for attempt in range(1, GYRO_TRIES + 1):
        first = None
        for _ in range(int(np.ceil(GYRO_WINDOW_S / cluster_s))):
            state = robot.step(neutral)
            first = state.cluster_id if first is None else first
        robot.keepalive()
        robot.idle(0.05)  # the last tick's telemetry follows its cluster state
        window = [t.gyro for t in robot.ticks() if first is not None and t.cluster_id >= first]
        try:
            mean, std = gyro_bias(window)
        except NotStill as exc:
            why = str(exc)
            operator.say(f"gyro bias, try {attempt} of {GYRO_TRIES}: {why}; measuring again")
            continue
        robot.disarm()
        return GyroBias(tuple(map(float, mean)), tuple(map(float, std)),  # type: ignore[arg-type]
                        len(window), attempt)  # fmt: skip
    raise Aborted(f"the robot was never still for {GYRO_WINDOW_S:g} s ({why})")
