"""The logical messages of the host link: what the host and the firmware tell each other.

One frozen dataclass per message the link carries, named for what it means. A codec
(rat_hil.link.codec.LinkCodec) turns them into bytes and back: MavlinkCodec today (the
rat_hil dialect, firmware/protocol/rat_hil.xml), a CAN codec next. LinkRobot speaks only
these classes; nothing above the codec sees a MAVLink type string.

Field names and meanings are the dialect's (docs/protocol.md); tests/test_link_messages.py
checks every class against its dialect message, so a field added to the XML and not here (or
the other way round) fails. Arrays are tuples; fixed-size strings are str.

Not here: the HITL simulator bus (RAT_HIL_SENSOR/SERVO/FRAME/CLOCK, rat_hil/sim/hitl.py), which is
not the host link, and the standard MAVLink HEARTBEAT (for generic ground stations only).
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Heartbeat:
    """Keepalive of either end; the host's feeds the firmware watchdog."""

    tick: int = 0
    flags: int = 0
    node: int = 0  # rat_hil.protocol.NODE_HOST / NODE_FIRMWARE
    state: int = 0  # firmware state (rat_hil.protocol.STATE_NAMES); 0 from the host


@dataclass(frozen=True)
class Hello:
    """Host -> firmware: open a session; answered by Info with the same nonce."""

    nonce: int
    protocol_version: int


@dataclass(frozen=True)
class Info:
    """Firmware -> host: who it is, what it can do (capability bits), its configuration."""

    nonce: int
    firmware_version: int
    robot_id: int
    capabilities: int
    calibration_hash: int
    tick_hz: float
    protocol_version: int
    watchdog_ticks: int
    servo_count: int
    n_step: int
    obs_mode: int
    state: int
    policy_id: str = ""  # the on-board policy (RAT_CAP_POLICY), else ""
    flags: int = 0
    session_nonce: int = 0  # the nonce of the hello that opened the current session
    challenge: int = 0  # the nonce the next signed hello must carry (a paired robot)


@dataclass(frozen=True)
class Command:
    """Host -> firmware: one command (rat_hil.protocol.CMD_*), answered by CommandAck."""

    command: int
    param: int = 0


@dataclass(frozen=True)
class CommandAck:
    """Firmware -> host: the result (rat_hil.protocol.RESULT_*) of a Command or ConfigSet
    (command 0)."""

    tick: int
    flags: int
    command: int
    result: int
    state: int


@dataclass(frozen=True)
class ConfigSet:
    """Host -> firmware: the session's configuration (disarmed only)."""

    watchdog_ticks: int
    n_step: int
    obs_mode: int
    lockstep: int
    telemetry: int
    hil: int = 0
    arm_slew_us: int = 0


@dataclass(frozen=True)
class Config:
    """Firmware -> host: the configuration now in force (after a ConfigSet)."""

    tick_hz: float
    watchdog_ticks: int
    n_step: int
    obs_mode: int
    lockstep: int
    telemetry: int
    hil: int
    arm_slew_us: int


@dataclass(frozen=True)
class Action:
    """Host -> firmware: the 8 normalised servo targets of one cluster."""

    cluster_id: int
    action: tuple[float, ...]


@dataclass(frozen=True)
class ClusterReport:
    """Firmware -> host: the state of a closed cluster (what the policy observes)."""

    cluster_id: int
    tick: int
    vel: tuple[float, ...]
    gyro: tuple[float, ...]
    quat: tuple[float, ...]
    flags: int
    n_air: int
    contacts: int
    n_ticks: int


@dataclass(frozen=True)
class TickTelemetry:
    """Firmware -> host: one tick's sensor sample and servo pulses (telemetry on)."""

    tick: int
    cluster_id: int
    acc: tuple[float, ...]
    gyro: tuple[float, ...]
    vel: tuple[float, ...]
    quat: tuple[float, ...]
    foot_force: tuple[float, ...]
    servo_us: tuple[int, ...]
    flags: int
    contacts: int
    tick_in_cluster: int
    state: int


@dataclass(frozen=True)
class OnboardAction:
    """Firmware -> host (autonomous mode): the state s_t its policy saw and the action."""

    cluster_id: int
    tick: int
    steps: int
    state: tuple[float, ...]
    action: tuple[float, ...]
    flags: int  # rat_hil.protocol.AUTO_*


@dataclass(frozen=True)
class StatusText:
    """Firmware -> host: a human-readable event. from_sitl: sent by the SITL's twin (its
    scene announcement), not by the firmware."""

    tick: int
    severity: int
    text: str
    from_sitl: bool = False


@dataclass(frozen=True)
class Status:
    """Firmware -> host: state and link counters (answer to CMD_GET_STATUS)."""

    tick: int
    rx_frames: int
    rx_errors: int
    seq_skipped: int
    seq_repeated: int
    late_clusters: int
    rejected_actions: int
    tx_dropped: int
    flags: int
    watchdog_trips: int
    state: int
    fault: int
    rx_timeouts: int = 0
    repeated_actions: int = 0
    rx_unsigned: int = 0
    rx_bad_signature: int = 0
    rx_replayed: int = 0
    rx_foreign: int = 0
    no_session: int = 0
    rate_limited: int = 0
    sessions: int = 0
    unsigned_stops: int = 0
    rx_future: int = 0


@dataclass(frozen=True)
class CalibrationGet:
    """Host -> firmware: ask for one servo's Calibration (rat_hil.protocol.CALIB_ALL_SERVOS:
    every servo's)."""

    servo: int


@dataclass(frozen=True)
class CalibrationSet:
    """Host -> firmware: one servo's calibration (disarmed only); answered by Calibration."""

    servo: int
    centre_us: float
    us_per_rad: float
    min_rad: float
    max_rad: float
    min_us: int
    max_us: int
    direction: int


@dataclass(frozen=True)
class Calibration:
    """Firmware -> host: one servo's calibration as it holds it, and the table's hash."""

    calibration_hash: int
    centre_us: float
    us_per_rad: float
    min_rad: float
    max_rad: float
    min_us: int
    max_us: int
    servo: int
    direction: int
    result: int = 0  # of the CalibrationSet it answers (0 for a CalibrationGet)


@dataclass(frozen=True)
class ImuCalibrationSet:
    """Host -> firmware: the IMU calibration (disarmed only); answered by ImuCalibration.
    Ask for it with CalibrationGet(servo=rat_hil.protocol.CALIB_IMU)."""

    gyro_bias: tuple[float, ...]
    acc_offset: tuple[float, ...]
    acc_scale: tuple[float, ...]
    mounting: tuple[float, ...]


@dataclass(frozen=True)
class ImuCalibration:
    """Firmware -> host: the IMU calibration it applies before its estimator, and its hash."""

    imu_calibration_hash: int
    gyro_bias: tuple[float, ...]
    acc_offset: tuple[float, ...]
    acc_scale: tuple[float, ...]
    mounting: tuple[float, ...]
    result: int = 0  # of the ImuCalibrationSet it answers (0 for a CalibrationGet)


@dataclass(frozen=True)
class FootCalibrationSet:
    """Host -> firmware: a contact threshold per foot (disarmed only; NaN = that foot's
    contact bit stays the port's); answered by FootCalibration. Ask for it with
    CalibrationGet(servo=rat_hil.protocol.CALIB_FEET)."""

    threshold: tuple[float, ...]


@dataclass(frozen=True)
class FootCalibration:
    """Firmware -> host: the contact thresholds it applies (NaN: none), and their hash."""

    foot_calibration_hash: int
    threshold: tuple[float, ...]
    result: int = 0  # of the FootCalibrationSet it answers (0 for a CalibrationGet)


@dataclass(frozen=True)
class SitlTruth:
    """SITL -> host: the twin's ground truth of the cluster (cluster_id, tick); rewards,
    evaluation and tests only, never the policy."""

    position: tuple[float, ...]
    forward_distance: float
    end_mark_x: float
    cluster_id: int
    tick: int
    episode: int


@dataclass(frozen=True)
class SetupSigning:
    """Host -> firmware (rat-hil pair): the new signing key (zeros: unpair)."""

    initial_timestamp: int
    secret_key: tuple[int, ...] = field(repr=False)


#: Every logical message of the host link.
Message = (
    Heartbeat
    | Hello
    | Info
    | Command
    | CommandAck
    | ConfigSet
    | Config
    | Action
    | ClusterReport
    | TickTelemetry
    | OnboardAction
    | StatusText
    | Status
    | CalibrationGet
    | CalibrationSet
    | Calibration
    | ImuCalibrationSet
    | ImuCalibration
    | FootCalibrationSet
    | FootCalibration
    | SitlTruth
    | SetupSigning
)
MESSAGE_TYPES: tuple[type, ...] = (
    Heartbeat,
    Hello,
    Info,
    Command,
    CommandAck,
    ConfigSet,
    Config,
    Action,
    ClusterReport,
    TickTelemetry,
    OnboardAction,
    StatusText,
    Status,
    CalibrationGet,
    CalibrationSet,
    Calibration,
    ImuCalibrationSet,
    ImuCalibration,
    FootCalibrationSet,
    FootCalibration,
    SitlTruth,
    SetupSigning,
)
