"""The one robot interface that the env, the runner and deploy talk to.

Backends: SimRobot (the MuJoCo twin with the Python time cluster) and LinkRobot (the
firmware over a serial or CAN link). Like python-can's BusABC: one interface, many backends.
"""

from __future__ import annotations

import abc
from collections import deque
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from rat_hil.core.cluster import ClusterState
from rat_hil.core.config import N_SERVOS


@dataclass(frozen=True)
class RobotInfo:
    """What a robot says about itself; a policy contract is checked against this."""

    backend: str  # "sim", "link"
    n_servos: int
    tick_hz: float
    n_step: int
    obs_mode: str
    version: str  # twin or firmware version
    protocol_version: int = 0
    robot_id: str = ""
    scene: str = ""
    capabilities: frozenset[str] = field(default_factory=frozenset)
    calibration_hash: str = ""


class TickRecord(NamedTuple):
    """One tick as seen by the robot: its sensor sample and the applied servo targets.
    (Immutable like a frozen dataclass, at a tenth of its construction cost: one per tick.)"""

    cluster_id: int
    t: float
    acc: np.ndarray
    gyro: np.ndarray
    vel: np.ndarray
    quat: np.ndarray
    foot_force: np.ndarray
    contact: np.ndarray
    servo_targets: np.ndarray  # servo angles, rad


class Robot(abc.ABC):
    """Hold one action for N_step ticks and report the cluster state."""

    def __init__(self, tick_history: int = 600) -> None:
        self._ticks: deque[TickRecord] = deque(maxlen=tick_history)
        self._closed = False

    @property
    @abc.abstractmethod
    def info(self) -> RobotInfo: ...

    @abc.abstractmethod
    def reset(self, seed: int | None = None) -> ClusterState:
        """Sim: place the robot at the start. Link: soft start to neutral and arm.

        Returns the state of one cluster at the neutral action.
        """

    @abc.abstractmethod
    def step(self, action: np.ndarray) -> ClusterState:
        """Hold `action` (8 values in [-1, 1]) for N_step ticks; return the cluster state."""

    def open(self) -> None:  # noqa: B027 - optional hook
        """Open the channel to the robot without talking to it yet (a link's port), so that a
        port that does not open is told apart from a robot that does not answer. Nothing to
        open for an in-process twin."""

    def connect(self) -> Robot:
        """Open if needed and start the session (a firmware's handshake); returns the robot.
        Apart from construction (lerobot): building a robot does no I/O. Idempotent."""
        return self

    def ticks(self) -> list[TickRecord]:
        """Recent per-tick samples, oldest first (telemetry, calibration, estimation)."""
        return list(self._ticks)

    def close(self) -> None:
        """Bring the robot to a safe pose and release it. Idempotent, safe after errors."""
        if self._closed:
            return
        self._closed = True
        self._close()

    def _close(self) -> None:  # noqa: B027 - optional hook
        pass

    def __enter__(self) -> Robot:
        return self.connect()

    def __exit__(self, *exc: object) -> None:
        self.close()


@runtime_checkable
class LinkHealth(Protocol):
    """What only a robot behind a link has, beside the Robot interface: the link's health
    counters and a disarm that does not wait. A control session uses it where the robot has
    it (link_health) and runs without it on a robot that has none (SimRobot)."""

    late_clusters: int  # cluster states held because the action came late (free running)
    stale_clusters: int  # cluster states for an older action

    @property
    def watchdog_ticks(self) -> int: ...

    def request_status(self) -> Any: ...

    def emergency_disarm(self) -> None: ...


def link_health(robot: Robot) -> LinkHealth | None:
    """The robot's LinkHealth if its backend is a link (RobotInfo.backend), else None."""
    if robot.info.backend == "link" and isinstance(robot, LinkHealth):
        return robot
    return None


def check_action(action: np.ndarray) -> np.ndarray:
    """Validate an action vector: shape (8,), finite; returns it clipped to [-1, 1]."""
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (N_SERVOS,):
        raise ValueError(f"action must have shape ({N_SERVOS},), got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"action contains NaN or inf: {a}")
    return np.minimum(np.maximum(a, -1.0), 1.0)  # np.clip, without its wrapper's cost
