"""What a robot offers beside the Robot interface, as typed protocols (docs/architecture.md).

Deploy, calibration, pair, supervise and `run --backend link` need more of a robot than
reset/step/ticks: a firmware session, its configuration, its calibration tables, its status
counters, an on-board policy. Each such part is a protocol here; a caller asks for one with
`isinstance(robot, Part)` (the runtime_checkable protocol is the check, like python-can's
BusABC methods a backend may or may not implement) or with a capability the robot declares
in RobotInfo.capabilities, never by probing attribute names. LinkRobot implements them all
(and says so by inheriting them); SimRobot none but Configurable's absence and the truth of
its cluster states.

The value types of the interface (the calibration sets, an on-board cluster) live here, or
are re-exported here from the link's messages, so that deploy and calibration name the
interface, never the link, a transport or a codec.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from rat_hil.core.cluster import ClusterState
from rat_hil.link.errors import (  # the interface's errors (a backend raises these)
    FirmwareRefused,
    LinkClosed,
    LinkError,
    LinkTimeout,
    VersionMismatch,
)
from rat_hil.link.keys import robot_dir  # where this host keeps a robot's files (key, calibration)
from rat_hil.link.messages import (  # the calibration parts' values, as the firmware holds them
    FootCalibration,
    FootCalibrationSet,
    ImuCalibration,
    ImuCalibrationSet,
    Status,
)
from rat_hil.link.pairing import PairResult  # what Pairing.pair() returns
from rat_hil.robot.base import RobotInfo, TickRecord

__all__ = [
    "TRUTH_CAPABILITIES",
    "Autonomous",
    "BoardMessages",
    "BoardStatus",
    "CalibrationRobot",
    "Configurable",
    "EstimatorLegTable",
    "FirmwareCalibration",
    "FirmwareRefused",
    "FirmwareSession",
    "FootCalibration",
    "FootCalibrationSet",
    "Idling",
    "ImuCalibration",
    "ImuCalibrationSet",
    "LinkClosed",
    "LinkError",
    "LinkTimeout",
    "OnboardStep",
    "PairResult",
    "Pairing",
    "ServoRow",
    "SoftStarting",
    "Status",
    "VersionMismatch",
    "WireTimed",
    "WireTiming",
    "offers_truth",
    "robot_dir",
]

#: one servo's calibration as the firmware holds it (rat_hil.protocol.calibration_hash hashes
#: it): (centre_us, us_per_rad, min_rad, max_rad, min_us, max_us, direction)
ServoRow = tuple[float, float, float, float, int, int, int]
#: RobotInfo.capabilities that say a robot's cluster states carry truth (ClusterState.truth):
#: the twin's own (SimRobot) and the SITL's RAT_SITL_TRUTH (a LinkRobot on the SITL)
TRUTH_CAPABILITIES = frozenset({"ground_truth", "sitl_truth"})


#: what a board-status listen heard: the newest message of each kind by its MAVLink name
#: (RAT_BOARD_STATUS, RAT_HEARTBEAT, RAT_STATUS), fields as rat_hil/protocol/rat_hil.xml names
#: them (the board's diagnostics are not logical link messages: only `rat-hil doctor` reads them)
BoardMessages = dict[str, Any]


def offers_truth(info: RobotInfo) -> bool:
    """Whether the robot's cluster states carry the twin's truth (rewards, tests, evaluation;
    never a deployable policy's input)."""
    return bool(info.capabilities & TRUTH_CAPABILITIES)


@dataclass(frozen=True)
class OnboardStep:
    """One cluster of autonomous mode: what the firmware measured and what its policy did."""

    cluster: ClusterState  # the closed cluster (its action was the policy's, or the reset one)
    state: np.ndarray  # (23,) float32: s_t as the firmware built it
    action: np.ndarray  # (8,) float32: the policy's next action (cluster id + 1)
    flags: int  # RAT_AUTO bits: AUTO_TRAPPED / AUTO_FALLEN (the firmware disarmed), NAN_ACTION
    steps: int  # policy steps since enter_autonomous()


@runtime_checkable
class Configurable(Protocol):
    """A robot whose timing and observation mode are set after construction (a firmware); a
    twin is built with its configuration and is not one."""

    def configure(self, *, n_step: int | None = None, obs_mode: str | None = None) -> RobotInfo:
        """Set N_step and/or the observation mode (disarmed); the RobotInfo after it."""
        ...


@runtime_checkable
class SoftStarting(Protocol):
    """A robot that holds the neutral pose for this many clusters within reset() itself (the
    firmware arms and soft-starts); for any other the session steps neutral clusters."""

    soft_start_clusters: int


@runtime_checkable
class FirmwareSession(Protocol):
    """The trust state of the session that connect() opened."""

    #: what a FAULT found at the handshake was, when it was cleared (clear_fault); else ""
    cleared_fault: str

    @property
    def is_signed(self) -> bool:
        """Whether this host signs its frames (the robot is paired)."""
        ...


@runtime_checkable
class Idling(Protocol):
    """A robot that waits for a human between actions without tripping its watchdog."""

    def idle(self, seconds: float) -> None: ...

    def keepalive(self) -> None: ...

    def disarm(self) -> None: ...


@runtime_checkable
class FirmwareCalibration(Protocol):
    """The calibration tables a firmware holds: read back, uploaded (disarmed, in our
    session; FirmwareRefused otherwise), each checked against the firmware's hash."""

    port: str

    @property
    def calibration(self) -> tuple[ServoRow, ...]:
        """The servo table as last read, servo 0..7."""
        ...

    def read_calibration(self) -> tuple[ServoRow, ...]: ...

    def set_calibration(self, servo: int, cal: ServoRow) -> ServoRow: ...

    def imu_calibration(self, values: ImuCalibrationSet | None = None) -> ImuCalibration: ...

    def foot_calibration(self, values: FootCalibrationSet | None = None) -> FootCalibration: ...


@runtime_checkable
class EstimatorLegTable(Protocol):
    """The on-board estimator's leg table (RAT_CAP_EST_LEGS): read back and uploaded
    (disarmed, in our session), checked against the firmware's hash."""

    port: str

    def leg_table(self) -> np.ndarray:
        """(4, 3, 10) float32: the table the firmware's leg odometry uses."""
        ...

    def set_leg_table(self, table: Any) -> np.ndarray: ...


#: the estimator's servo model: (set point slew rad/s, joint lag s, command latency ticks)
ServoModel = tuple[float, float, int]


@runtime_checkable
class EstimatorServoModel(Protocol):
    """The on-board estimator's servo model (RAT_CAP_EST_SERVO): read back and uploaded
    (disarmed, in our session), checked against the firmware's hash."""

    port: str

    def servo_model(self) -> ServoModel:
        """(speed rad/s, joint lag s, latency ticks) the firmware's leg odometry uses."""
        ...

    def set_servo_model(self, model: ServoModel) -> ServoModel: ...


@runtime_checkable
class CalibrationRobot(FirmwareCalibration, Idling, Protocol):
    """What a calibration procedure (calibration/*.py) drives: the Robot interface, the
    firmware's tables and the waits for the operator."""

    @property
    def info(self) -> RobotInfo: ...

    def reset(self, seed: int | None = None) -> ClusterState: ...

    def step(self, action: np.ndarray) -> ClusterState: ...

    def ticks(self) -> list[TickRecord]: ...


@runtime_checkable
class Autonomous(Protocol):
    """A firmware with an on-board policy (declared: "policy" in RobotInfo.capabilities):
    enter_autonomous() hands it the actions, supervise() returns each of its clusters,
    leave_autonomous() gives the actions back to the host."""

    policy_id: str  # the first 16 hex digits of the policy file's SHA-256 ("" if none)
    autonomous: bool

    def enter_autonomous(self) -> None: ...

    def supervise(self) -> OnboardStep: ...

    def leave_autonomous(self) -> None: ...


@runtime_checkable
class BoardStatus(Protocol):
    """A robot whose board layer (firmware/drivers) reports its devices once a second
    (RAT_BOARD_STATUS): heard before connect(), with no session, sending nothing."""

    def listen_board(self, timeout_s: float) -> BoardMessages:
        """The newest board status, heartbeat and status heard within timeout_s (the listen
        ends early once a board status and a heartbeat came); an empty board entry: the
        port has no board layer. LinkError on a link that cannot carry it."""
        ...


@runtime_checkable
class Pairing(Protocol):
    """A robot that takes a signing key from this host (rat_hil.link.pairing: the exchange,
    its transaction and the recovery of an interrupted one), before connect()."""

    def pair(self, *, unpair: bool = False, timeout_s: float = 3.0) -> PairResult:
        """Give the robot a new key (kept in rat_hil.link.keys' place) or remove its key;
        FirmwareRefused / LinkError say why not."""
        ...


class WireTiming(Protocol):
    """The link's clock at the wire: when the newest bytes came in and when the first write
    after mark() went out (the host's deadline: state bytes in -> action bytes out), and work
    run while the robot waits for the firmware (telemetry, off the critical path)."""

    last_rx: float
    first_tx: float
    pending: Any  # a deque of callables
    pending_error: Exception | None
    pending_s: list[float]

    def mark(self) -> None: ...

    def run_pending(self) -> None: ...


@runtime_checkable
class WireTimed(Protocol):
    """A robot built with its wire timed (robot_for(..., timed=True))."""

    @property
    def wire_timing(self) -> WireTiming | None: ...
