"""Foot-sensor calibration (`rat-hil calibrate --only feet`): a contact threshold per foot.

One armed session (after the operator confirms), the robot holding its neutral pose: the
operator LIFTS it by the trunk (the feet free), FEET_SETTLE_S, then FEET_WINDOW_S of tick
telemetry averaged per foot (the unloaded reading: the sensor's offset); then STANDS it on
level ground, the same again (the loaded reading: its share of the robot's weight). The
threshold of a foot is THRESHOLD_FRACTION of the way from unloaded to loaded: low enough for
a foot that carries less than at rest (walking), far enough above the unloaded noise.

Margin check: per foot the separation loaded - unloaded must be at least MIN_SEPARATION_N and
MARGIN_SIGMAS times the readings' noise (the sum of the two windows' standard deviations);
otherwise the foot is refused by name with its numbers (a sensor not connected or reversed,
a foot that did not touch, a robot that was not lifted), and nothing is written.

The threshold is the file's [feet] part, uploaded with RAT_CALIB_FEET_SET (rat_hil/cli/
calibrate.py, calibration/upload.py): the firmware then makes each foot's contact bit as
reading > threshold. The readings measured here are the raw ones (RAT_TICK_TELEMETRY's
foot_force), whatever thresholds the firmware holds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from calibration.imu import record
from calibration.operator import LIFTED, STANDING, Aborted, Operator
from mujoco_twin.names import FOOT_NAMES  # the telemetry's foot order

if TYPE_CHECKING:  # the robot interface a procedure drives (any backend that has it)
    from rat_hil.robot.capabilities import CalibrationRobot

FEET_SETTLE_S = 1.0
FEET_WINDOW_S = 1.0
#: the threshold sits this far from the unloaded to the loaded reading
THRESHOLD_FRACTION = 0.3
#: the least separation of loaded and unloaded (N), and in units of the readings' noise
MIN_SEPARATION_N = 0.1
MARGIN_SIGMAS = 6.0


class MarginTooSmall(ValueError):
    """A foot's loaded and unloaded readings are too close for a threshold."""


@dataclass(frozen=True)
class FeetResult:
    threshold: tuple[float, ...]  # N (in the sensor's reading), per foot
    unloaded: tuple[float, ...]  # N, mean reading lifted
    loaded: tuple[float, ...]  # N, mean reading standing
    noise: tuple[float, ...]  # N, std lifted + std standing


def thresholds(
    unloaded: Sequence[Sequence[float]] | np.ndarray, loaded: Sequence[Sequence[float]] | np.ndarray
) -> FeetResult:
    """The thresholds from windows of foot readings (ticks x 4); MarginTooSmall if a foot's
    readings do not separate."""
    u, w = np.asarray(unloaded, np.float64), np.asarray(loaded, np.float64)
    if u.ndim != 2 or w.ndim != 2 or u.shape[1] != 4 or w.shape[1] != 4 or min(len(u), len(w)) < 10:
        raise ValueError(f"need at least 10 samples of 4 feet each, got {u.shape} and {w.shape}")
    mu, ml = u.mean(axis=0), w.mean(axis=0)
    noise = u.std(axis=0) + w.std(axis=0)
    sep = ml - mu
    need = np.maximum(MIN_SEPARATION_N, MARGIN_SIGMAS * noise)
    bad = [
        f"{FOOT_NAMES[k]}: lifted {mu[k]:.3f} N, standing {ml[k]:.3f} N, a separation of "
        f"{sep[k]:+.3f} N (needs >= {need[k]:.3f})"
        for k in range(4)
        if not sep[k] >= need[k]
    ]
    if bad:
        raise MarginTooSmall(
            "foot sensors too close loaded and unloaded for a threshold: "
            + "; ".join(bad)
            + ": check that the robot was lifted clear and "
            "then stood on all four feet, and the sensors' wiring"
        )
    return FeetResult(
        tuple(map(float, mu + THRESHOLD_FRACTION * sep)),
        tuple(map(float, mu)),
        tuple(map(float, ml)),
        tuple(map(float, noise)),
    )


def measure_feet(robot: CalibrationRobot, operator: Operator) -> FeetResult:
    """Arm (after the operator confirms), lifted then standing; disarms at the end.

    robot: a connected LinkRobot with tick telemetry on. Raises Aborted if declined or if
    the margin check fails (its message names the feet)."""
    if not operator.confirm(
        "The robot will be ARMED and hold its neutral pose while you lift it by its trunk "
        "(feet free) and then stand it on level ground (about 2 s each). Go?",
        robot.idle,
    ):
        raise Aborted("not confirmed: nothing was armed")
    robot.reset()
    windows = []
    for placement in (LIFTED, STANDING):
        operator.place(placement, robot.idle)
        record(robot, FEET_SETTLE_S)
        window = record(robot, FEET_WINDOW_S)
        windows.append([t.foot_force for t in window])
        # formatted, not np.round: a float32 rounded still prints as 0.12300000339746475
        means = ", ".join(f"{v:.3f}" for v in np.mean(windows[-1], axis=0))
        operator.say(f"{placement.name}: [{means}] N over {len(window)} ticks")
    robot.disarm()
    try:
        return thresholds(windows[0], windows[1])
    except MarginTooSmall as exc:
        raise Aborted(str(exc)) from None
