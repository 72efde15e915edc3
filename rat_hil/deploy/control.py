"""The control session's parts that do not depend on what drives it: exit codes, the report,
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
from rat_hil.robot.base import Robot, RobotInfo
from rat_hil.robot.capabilities import SoftStarting, WireTiming

# ---- exit codes (docs/deploy.md, `rat-hil deploy --help`) --------------------------------
EXIT_OK = 0
EXIT_ERROR = 1  # unexpected error (a bug or an unhandled condition; see the message)
EXIT_USAGE = 2  # bad arguments or bad input file (missing, not ONNX, wrong shape)
EXIT_PORT = 3  # the port cannot be opened: missing, permission, busy
EXIT_HANDSHAKE = 4  # no/failed handshake, protocol version mismatch, firmware refused
EXIT_CONTRACT = 5  # policy contract (or calibration) does not fit the robot
EXIT_LINK_LOST = 6  # the link failed while armed (closed, silent, firmware disarmed)
EXIT_SAFETY = 7  # safety stop: fall/tilt, repeated non-finite policy output
EXIT_INTERRUPTED = 130  # SIGINT (Ctrl-C), after the ramp and disarm
EXIT_TERMINATED = 143  # SIGTERM, after the ramp and disarm

EXIT_CODES: dict[int, str] = {
    EXIT_OK: "ran the requested clusters (or the dry run passed), ramped to rest, disarmed",
    EXIT_ERROR: "unexpected error",
    EXIT_USAGE: "usage error, bad policy file (missing, not ONNX, wrong shape), bad calibration "
    "file (missing, corrupt, outdated schema), dead SITL link",
    EXIT_PORT: "port error: missing device, no permission, busy",
    EXIT_HANDSHAKE: "handshake failed, protocol version mismatch or firmware refused",
    EXIT_CONTRACT: "policy contract or calibration mismatch (refused before arming)",
    EXIT_LINK_LOST: "link lost while armed (closed, silent, or the firmware disarmed)",
    EXIT_SAFETY: "safety stop (fall/tilt, repeated NaN actions); ramped to rest and disarmed",
    EXIT_INTERRUPTED: "interrupted by Ctrl-C (SIGINT); a second Ctrl-C disarms at once",
    EXIT_TERMINATED: "terminated by SIGTERM (handled like the first Ctrl-C)",
}


class DeployError(Exception):
    """A refusal or failure with its exit code; the message says what to do."""

    def __init__(self, code: int, message: str, reason: str = "") -> None:
        super().__init__(message)
        self.code = code
        self.reason = reason or EXIT_CODES.get(code, "error")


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
