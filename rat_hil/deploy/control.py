"""The control session's parts that do not depend on what drives it: the report,
the timing wrapper of the robot (rat_hil.deploy.session.DeploySession runs them;
rat_hil.deploy.pilot says where each cluster's action comes from)."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rat_hil.core.config import N_SERVOS
from rat_hil.core.exits import EXIT_ERROR
from rat_hil.robot.base import Robot, RobotInfo
from rat_hil.robot.capabilities import SoftStarting, WireTiming


class _ImmediateDisarm(BaseException):  # noqa: N818 - a control-flow signal, like KeyboardInterrupt
    """Second Ctrl-C: unwinds whatever is running; the DISARM frame is already sent."""


# ---- the robot wrapper that times the loop ------------------------------------------------
class _ObservedRobot(Robot):
    """The robot as the env sees it, keeping the last cluster and the step timing.

    transport: the robot's wire clock (WireTiming: the state bytes in -> action bytes out
    deadline); None for a robot without one (SimRobot, in-process): then the step call's own
    times."""

    def __init__(self, inner: Robot, transport: WireTiming | None) -> None:
        super().__init__()
        self.inner = inner
        self.transport = transport
        #: neutral clusters of reset() for a robot that cannot soft-start by itself
        self.soft_start_clusters = 1
        self.last_cluster: Any = None
        self.state_at = math.nan  # arrival of the cluster state the next action answers
        self.latency_s = math.nan  # state in -> action out of the last step
        self.roundtrip_s = math.nan  # action out -> its cluster state in
        #: steps the robot instead of inner.step (the on-board pilot: supervise, no action out)
        self.stepper: Callable[[np.ndarray], Any] | None = None

    @property
    def info(self) -> RobotInfo:
        return self.inner.info

    def reset(self, seed: int | None = None) -> Any:
        cluster = self.inner.reset(seed)
        if not isinstance(self.inner, SoftStarting):  # (a firmware holds neutral itself)
            for _ in range(self.soft_start_clusters - 1):
                cluster = self.inner.step(np.zeros(N_SERVOS))
        self.last_cluster = cluster
        self.state_at = time.perf_counter() if self.transport is None else self.transport.last_rx
        return cluster

    def step(self, action: np.ndarray) -> Any:
        if self.transport is None:
            sent = time.perf_counter()
            cluster = (self.stepper or self.inner.step)(action)
            arrived = time.perf_counter()
        else:
            self.transport.mark()
            cluster = (self.stepper or self.inner.step)(action)
            sent, arrived = self.transport.first_tx, self.transport.last_rx
        self.latency_s = sent - self.state_at
        self.roundtrip_s = arrived - sent
        self.state_at = arrived
        self.last_cluster = cluster
        return cluster

    def ticks(self) -> list[Any]:
        return self.inner.ticks()

    def _close(self) -> None:
        self.inner.close()


@dataclass
class DeployReport:
    exit_code: int = EXIT_ERROR
    termination: str = ""
    message: str = ""
    port: str = ""
    policy: str = ""
    dry_run: bool = False
    armed: bool = False
    clusters: int = 0  # control-loop clusters (policy actions) run
    ramp_clusters: int = 0  # exit-ramp clusters
    soft_start_clusters: int = 0
    robot: dict[str, Any] = field(default_factory=dict)
    safety: dict[str, int] = field(default_factory=dict)
    events: dict[str, int] = field(default_factory=dict)
    timing: dict[str, Any] = field(default_factory=dict)
    firmware: dict[str, Any] = field(default_factory=dict)
    forward_distance_m: float | None = None
    #: the env's reward summed over the control loop's clusters (the training reward)
    reward: float = 0.0
    max_tilt_deg: float | None = None
    warnings: list[str] = field(default_factory=list)
    #: the safety filter's per-servo limits (normalised): --servo-limit and the calibration's
    servo_limits: dict[str, list[float]] = field(default_factory=dict)
    #: {"file", "hash", "uploaded", "servo_hash", "imu_hash", "feet_hash"} when a calibration
    #: file was checked (--calibration); the *_hash are the firmware's (None: no such table)
    calibration: dict[str, Any] = field(default_factory=dict)
    #: {"source", "hash", "uploaded"} when a twin profile's estimator leg table was checked
    #: (--twin): the profile's name, the table's hash (the firmware's after the check)
    leg_table: dict[str, Any] = field(default_factory=dict)
    #: {"source", "hash", "uploaded", "speed_rad_s", "joint_tau_s", "latency_ticks"} when a
    #: twin profile's estimator servo model was checked (--twin): the firmware's after it
    servo_model: dict[str, Any] = field(default_factory=dict)
    #: the on-board policy's run (rat_hil.deploy.pilot.OnboardPilot): ids, shadow check, flags
    onboard: dict[str, Any] = field(default_factory=dict)
    log: str | None = None
    duration_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        from rat_hil.deploy.telemetry import jsonable

        return jsonable(dataclasses.asdict(self))


def _stats_ms(x: list[float]) -> dict[str, float | None]:
    a = np.asarray([v for v in x if math.isfinite(v)], np.float64) * 1e3
    if a.size == 0:
        return {"p50_ms": None, "p99_ms": None, "max_ms": None, "mean_ms": None, "n": 0}
    return {
        "p50_ms": round(float(np.percentile(a, 50)), 4),
        "p99_ms": round(float(np.percentile(a, 99)), 4),
        "max_ms": round(float(a.max()), 4),
        "mean_ms": round(float(a.mean()), 4),
        "n": int(a.size),
    }
