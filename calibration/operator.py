"""The operator of a calibration procedure: who answers its prompts (a human at a terminal,
or a test's scripted operator), where the robot is placed, and the poses a servo is jogged to.

Shared by the servo, IMU and feet procedures (calibration/servos.py, imu.py, feet.py, refine.py),
so none of them imports another for these.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol


@dataclass(frozen=True)
class Pose:
    name: str
    angle_rad: float  # the joint angle the pose stands for
    text: str  # what the operator is asked to do
    #: a STOP pose: jog in this sense (-1, +1) until the leg stops following; 0: a reference
    stop: int = 0


@dataclass(frozen=True)
class Placement:
    """Where the operator puts the robot for a measurement (IMU faces, feet lifted)."""

    name: str
    text: str  # what the operator is asked to do
    #: the world's up direction in the trunk frame once placed (the trunk frame: x forward,
    #: y left, z up, as mujoco_twin's)
    up: tuple[float, float, float]
    #: held off the floor (by hand or a jig); False: standing on its feet
    lifted: bool = True


STANDING = Placement(
    "standing",
    "stand the robot on its feet on level ground, then let go",
    (0.0, 0.0, 1.0),
    lifted=False,
)
LIFTED = Placement(
    "lifted",
    "LIFT the robot by its trunk, all four feet free in the air, and hold it still",
    (0.0, 0.0, 1.0),
)


class Aborted(Exception):
    """The operator (or a limit) ended the procedure: nothing was written."""


class Operator(Protocol):
    """Who answers the procedure: a human at a terminal, or a test's scripted operator.

    idle(seconds) must be called while waiting (it feeds the firmware's watchdog)."""

    def say(self, text: str) -> None: ...

    def confirm(self, question: str, idle: Callable[[float], None]) -> bool: ...

    def key(self, servo: int, name: str, pose: Pose, idle: Callable[[float], None]) -> str: ...

    def place(self, placement: Placement, idle: Callable[[float], None]) -> None:
        """Return once the robot is placed so (raise Aborted to stop)."""
        ...
