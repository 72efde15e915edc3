"""The logical messages of the host link: what the host and the firmware tell each other.

One frozen dataclass per message the link carries, named for what it means. A codec
(rat_hil.link.codec.LinkCodec) turns them into bytes and back: MavlinkCodec (the rat_hil
dialect) and CanCodec (its DBC). LinkRobot speaks only these classes; nothing above the codec
sees a MAVLink type string.

GENERATED from firmware/protocol/rat_hil.xml by rat_hil/protocol/gen_messages.py (its rules:
docs/link.md): do not edit; change the XML and run `python -m rat_hil.protocol`
(tests/test_link_messages_gen.py fails while this file differs from a regeneration). Field
names and meanings are the dialect's (docs/protocol.md); arrays are tuples, fixed-size
strings str.

Not here: the simulator buses (RAT_HIL_SENSOR/SERVO/FRAME/CLOCK, rat_hil/sim/hitl.py) and the
board's diagnostics (RAT_BOARD_STATUS), which are not the host link, and the standard MAVLink
HEARTBEAT (for generic ground stations only).
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Heartbeat:
    """RAT_HEARTBEAT (44000). Liveness, both ways, 1 Hz. Any valid host frame feeds the firmware
    watchdog; the host treats a firmware silent for longer than its timeout as a fault."""

    #: Firmware: tick counter. Host: its own counter (informative). [uint32_t]
    tick: int = 0
    #: Firmware: current status flags. Host: 0. [uint16_t, RAT_FLAG]
    flags: int = 0
    #: Sender. [uint8_t, RAT_NODE]
    node: int = 0
    #: Firmware: state. Host: 0. [uint8_t, RAT_STATE]
    state: int = 0


@dataclass(frozen=True)
class Hello:
    """RAT_HELLO (44001). Host -> firmware: start of the handshake. The firmware answers
    RAT_INFO."""

    #: Arbitrary value, echoed in RAT_INFO. [uint32_t]
    nonce: int
    #: RAT_PROTOCOL_VERSION of the host. [uint16_t]
    protocol_version: int


@dataclass(frozen=True)
class Info:
    """RAT_INFO (44002). Firmware -> host: answer to RAT_HELLO."""

    #: Nonce of the RAT_HELLO answered. [uint32_t]
    nonce: int
    #: Firmware version, major << 16 | minor << 8 | patch. [uint32_t]
    firmware_version: int
    #: Robot identifier (0 = SITL / unknown). [uint32_t]
    robot_id: int
    #: Capabilities. [uint32_t, RAT_CAP]
    capabilities: int
    #: FNV-1a 32 hash of the servo calibration table (docs/protocol.md). [uint32_t]
    calibration_hash: int
    #: Tick (servo frame) rate. [float, Hz]
    tick_hz: float
    #: RAT_PROTOCOL_VERSION of the firmware. [uint16_t]
    protocol_version: int
    #: Watchdog timeout in ticks (0 = off). [uint16_t]
    watchdog_ticks: int
    #: Number of servos. [uint8_t]
    servo_count: int
    #: Ticks per cluster. [uint8_t]
    n_step: int
    #: Observation mode. [uint8_t, RAT_OBS_MODE]
    obs_mode: int
    #: Current state. [uint8_t, RAT_STATE]
    state: int
    #: Id of the on-board policy (16 hex digits, the first of its ONNX file's SHA-256; empty without
    #: RAT_CAP_POLICY). [char[16], extension]
    policy_id: str = ""
    #: Current status flags (LOCKSTEP: lockstep is on; HANDSHAKE, WATCHDOG, FAULT, AUTONOMOUS).
    #: [uint16_t, RAT_FLAG, extension]
    flags: int = 0
    #: Nonce of the RAT_HELLO that opened the current session (0: none). Equal to nonce: this hello
    #: opened it; a paired firmware opens none for an unsigned hello. [uint32_t, extension]
    session_nonce: int = 0
    #: The nonce the next RAT_HELLO must carry to open a session on a paired robot (signed); drawn
    #: by the firmware from its entropy at boot and again whenever a session opens, so a recorded
    #: hello never opens one (docs/protocol.md section 13). [uint32_t, extension]
    challenge: int = 0


@dataclass(frozen=True)
class Command:
    """RAT_COMMAND (44003). Host -> firmware: state machine and housekeeping commands. Answered
    by RAT_COMMAND_ACK."""

    #: Command. [uint8_t, RAT_CMD]
    command: int
    #: Command parameter (RAT_CMD_SITL_RESET: the seed); 0 for the other commands. [uint32_t,
    #: extension]
    param: int = 0


@dataclass(frozen=True)
class CommandAck:
    """RAT_COMMAND_ACK (44004). Firmware -> host: result of a RAT_COMMAND or RAT_CONFIG_SET."""

    #: Firmware tick counter. [uint32_t]
    tick: int
    #: Status flags after the command. [uint16_t, RAT_FLAG]
    flags: int
    #: RAT_CMD value, or 0 for RAT_CONFIG_SET. [uint8_t]
    command: int
    #: Result. [uint8_t, RAT_RESULT]
    result: int
    #: State after the command. [uint8_t, RAT_STATE]
    state: int


@dataclass(frozen=True)
class ConfigSet:
    """RAT_CONFIG_SET (44005). Host -> firmware: set the run configuration. Only while DISARMED;
    answered by RAT_COMMAND_ACK (command 0) and, if accepted, RAT_CONFIG."""

    #: Watchdog timeout in ticks (0 = off). [uint16_t]
    watchdog_ticks: int
    #: Ticks per cluster, 1..16. [uint8_t]
    n_step: int
    #: Observation mode. [uint8_t, RAT_OBS_MODE]
    obs_mode: int
    #: 1 = lockstep (wait for each action), 0 = free running (hold and flag). [uint8_t]
    lockstep: int
    #: 1 = send RAT_TICK_TELEMETRY every tick, 0 = off. [uint8_t]
    telemetry: int
    #: 1 = send RAT_HIL_SERVO every tick, 0 = off. [uint8_t]
    hil: int = 0
    #: Arm slew: after an arm the pulses move from where they were last commanded to neutral (and to
    #: the first actions) by at most this much per tick; 0 = jump (default). [uint16_t, us,
    #: extension]
    arm_slew_us: int = 0


@dataclass(frozen=True)
class Config:
    """RAT_CONFIG (44006). Firmware -> host: the effective run configuration."""

    #: Tick rate (fixed by the firmware). [float, Hz]
    tick_hz: float
    #: Watchdog timeout in ticks (0 = off). [uint16_t]
    watchdog_ticks: int
    #: Ticks per cluster. [uint8_t]
    n_step: int
    #: Observation mode. [uint8_t, RAT_OBS_MODE]
    obs_mode: int
    #: Lockstep on/off. [uint8_t]
    lockstep: int
    #: Per-tick telemetry on/off. [uint8_t]
    telemetry: int
    #: RAT_HIL_SERVO on/off. [uint8_t]
    hil: int
    #: Arm slew per tick (0 = jump). [uint16_t, us, extension]
    arm_slew_us: int = 0


@dataclass(frozen=True)
class Action:
    """RAT_ACTION (44010). Host -> firmware: the action of one cluster. Taken at the next cluster
    boundary; the newest one wins."""

    #: Cluster id chosen by the host (normally increasing by one). [uint32_t]
    cluster_id: int
    #: Normalised servo angles in [-1, 1]; q = a * pi/2 rad. Servo order. [float[8]]
    action: tuple[float, ...]


@dataclass(frozen=True)
class ClusterReport:
    """RAT_CLUSTER_STATE (44011). Firmware -> host: the product of one cluster, sent after its
    last tick."""

    #: Id of the action the cluster executed (the held action's id if RAT_FLAG_LATE). [uint32_t]
    cluster_id: int
    #: Firmware tick counter after the cluster's last tick. [uint32_t]
    tick: int
    #: Mean (or last) trunk velocity, body frame. [float[3], m/s]
    vel: tuple[float, ...]
    #: Mean (or last) angular velocity, body frame. [float[3], rad/s]
    gyro: tuple[float, ...]
    #: Mean (or last) orientation quaternion (w, x, y, z); not renormalised. [float[4]]
    quat: tuple[float, ...]
    #: Flags of this cluster. [uint16_t, RAT_FLAG]
    flags: int
    #: Consecutive clusters (this one included) with no foot contact. [uint16_t]
    n_air: int
    #: OR (or last) of the foot contacts over the cluster. [uint8_t, RAT_FOOT]
    contacts: int
    #: Ticks in the cluster. [uint8_t]
    n_ticks: int


@dataclass(frozen=True)
class TickTelemetry:
    """RAT_TICK_TELEMETRY (44012). Firmware -> host: one tick's raw sample and applied servo
    pulses, every tick while telemetry is on."""

    #: Firmware tick counter of this tick. [uint32_t]
    tick: int
    #: Id of the cluster this tick belongs to. [uint32_t]
    cluster_id: int
    #: Accelerometer, body frame. [float[3], m/s/s]
    acc: tuple[float, ...]
    #: Gyroscope, body frame. [float[3], rad/s]
    gyro: tuple[float, ...]
    #: Velocity, body frame. [float[3], m/s]
    vel: tuple[float, ...]
    #: Orientation quaternion (w, x, y, z). [float[4]]
    quat: tuple[float, ...]
    #: Foot force (N) or raw foot sensor value, foot order. [float[4]]
    foot_force: tuple[float, ...]
    #: Applied servo pulse widths (0 = off), servo order. [uint16_t[8], us]
    servo_us: tuple[int, ...]
    #: Flags. [uint16_t, RAT_FLAG]
    flags: int
    #: Foot contacts of this tick. [uint8_t, RAT_FOOT]
    contacts: int
    #: 1-based index of this tick in its cluster (0 outside RUNNING). [uint8_t]
    tick_in_cluster: int
    #: State. [uint8_t, RAT_STATE]
    state: int


@dataclass(frozen=True)
class OnboardAction:
    """RAT_AUTO_ACTION (44013). Firmware -> host, autonomous mode: the on-board policy's step
    after a cluster, sent right after its RAT_CLUSTER_STATE."""

    #: cluster_id of the RAT_CLUSTER_STATE whose state the policy used. [uint32_t]
    cluster_id: int
    #: tick of that RAT_CLUSTER_STATE. [uint32_t]
    tick: int
    #: Policy steps since RAT_CMD_AUTO_ENTER (this one included). [uint32_t]
    steps: int
    #: The state s_t built on board (a_t, r, V_vel, V_gyro, V_Q, c_F). [float[23]]
    state: tuple[float, ...]
    #: The policy's next action: the action of cluster cluster_id + 1 (the previous one if
    #: RAT_AUTO_NAN_ACTION). [float[8]]
    action: tuple[float, ...]
    #: Result bits. [uint8_t, RAT_AUTO]
    flags: int


@dataclass(frozen=True)
class StatusText:
    """RAT_STATUSTEXT (44030). Firmware -> host: human-readable event (state changes, faults,
    watchdog)."""

    #: Firmware tick counter. [uint32_t]
    tick: int
    #: Severity. [uint8_t, RAT_SEVERITY]
    severity: int
    #: Text, NUL-terminated if shorter than 50. [char[50]]
    text: str
    #: Sent by the SITL's twin (its scene announcement, component 200), not by the firmware: the
    #: sender's component id, not a payload field.
    from_sitl: bool = False


@dataclass(frozen=True)
class Status:
    """RAT_STATUS (44031). Firmware -> host: state and counters, 1 Hz with the heartbeat and on
    RAT_CMD_GET_STATUS."""

    #: Firmware tick counter. [uint32_t]
    tick: int
    #: Valid frames received. [uint32_t]
    rx_frames: int
    #: Frames dropped by the parser (CRC, length, unknown id). [uint32_t]
    rx_errors: int
    #: Host frames missing according to sequence numbers. [uint32_t]
    seq_skipped: int
    #: Host frames with a repeated sequence number. [uint32_t]
    seq_repeated: int
    #: Clusters that held the previous action. [uint32_t]
    late_clusters: int
    #: Actions rejected (non-finite). [uint32_t]
    rejected_actions: int
    #: Outgoing frames dropped (TX buffer full). [uint32_t]
    tx_dropped: int
    #: Status flags. [uint16_t, RAT_FLAG]
    flags: int
    #: Watchdog trips. [uint16_t]
    watchdog_trips: int
    #: State. [uint8_t, RAT_STATE]
    state: int
    #: Fault code (RAT_FAULT_NONE unless FAULT). [uint8_t, RAT_FAULT]
    fault: int
    #: Partial frames dropped because they did not complete within about one tick (also counted in
    #: rx_errors). [uint32_t, extension]
    rx_timeouts: int = 0
    #: Repeated RAT_ACTIONs dropped. [uint32_t, extension]
    repeated_actions: int = 0
    #: Frames refused because they were not signed while the firmware is paired. [uint32_t,
    #: extension]
    rx_unsigned: int = 0
    #: Signed frames refused because the signature was wrong (another key, altered). [uint32_t,
    #: extension]
    rx_bad_signature: int = 0
    #: Correctly signed frames refused because their timestamp was not newer than the last one of
    #: their stream (a replay). [uint32_t, extension]
    rx_replayed: int = 0
    #: Valid frames from a sender other than the session's host (ignored; they do not feed the
    #: watchdog). [uint32_t, extension]
    rx_foreign: int = 0
    #: Requests refused because no session was open (arm, actions, configuration, calibration).
    #: [uint32_t, extension]
    no_session: int = 0
    #: Clusters whose action the firmware's change limit limited. [uint32_t, extension]
    rate_limited: int = 0
    #: Sessions opened since boot. [uint32_t, extension]
    sessions: int = 0
    #: Unsigned or foreign DISARM / FAULT commands obeyed (a stop is always allowed: it fails safe).
    #: [uint32_t, extension]
    unsigned_stops: int = 0
    #: Correctly signed frames refused because their timestamp (CAN: counter) is too far ahead of
    #: the newest accepted (not adopted; docs/protocol.md section 13). [uint32_t, extension]
    rx_future: int = 0


@dataclass(frozen=True)
class CalibrationGet:
    """RAT_CALIB_GET (44040). Host -> firmware: request RAT_CALIB for one servo (255 = all
    servos, one RAT_CALIB each; 254 = the IMU calibration, one RAT_CALIB_IMU, with
    RAT_CAP_IMU_CALIBRATION; 253 = the foot calibration, one RAT_CALIB_FEET, with
    RAT_CAP_FOOT_CALIBRATION; 252 = the estimator's leg table, 12 RAT_EST_LEGS, row 0 first, with
    RAT_CAP_EST_LEGS; 251 = the estimator's servo model, one RAT_EST_SERVO, with
    RAT_CAP_EST_SERVO)."""

    #: Servo index 0..7, 255 (all servos), 254 (the IMU), 253 (the feet), 252 (the estimator's leg
    #: table) or 251 (its servo model). [uint8_t]
    servo: int


@dataclass(frozen=True)
class CalibrationSet:
    """RAT_CALIB_SET (44041). Host -> firmware: set one servo's calibration. Only while DISARMED;
    always answered by RAT_CALIB (the effective values and the result)."""

    #: Pulse width at angle 0. [float, us]
    centre_us: float
    #: Pulse width change per radian (us/rad), positive. [float]
    us_per_rad: float
    #: Lower angle limit. [float, rad]
    min_rad: float
    #: Upper angle limit. [float, rad]
    max_rad: float
    #: Lower pulse limit. [uint16_t, us]
    min_us: int
    #: Upper pulse limit. [uint16_t, us]
    max_us: int
    #: Servo index 0..7. [uint8_t]
    servo: int
    #: +1 or -1. [int8_t]
    direction: int


@dataclass(frozen=True)
class Calibration:
    """RAT_CALIB (44042). Firmware -> host: one servo's calibration (answer to RAT_CALIB_GET and
    RAT_CALIB_SET)."""

    #: Hash of the whole table after this change. [uint32_t]
    calibration_hash: int
    #: Pulse width at angle 0. [float, us]
    centre_us: float
    #: Pulse width change per radian (us/rad). [float]
    us_per_rad: float
    #: Lower angle limit. [float, rad]
    min_rad: float
    #: Upper angle limit. [float, rad]
    max_rad: float
    #: Lower pulse limit. [uint16_t, us]
    min_us: int
    #: Upper pulse limit. [uint16_t, us]
    max_us: int
    #: Servo index. [uint8_t]
    servo: int
    #: +1 or -1. [int8_t]
    direction: int
    #: RAT_RESULT_ACCEPTED, or why a RAT_CALIB_SET was refused (values unchanged). [uint8_t,
    #: RAT_RESULT]
    result: int = 0


@dataclass(frozen=True)
class ImuCalibrationSet:
    """RAT_CALIB_IMU_SET (44043). Host -> firmware: set the IMU calibration, applied to every IMU
    sample before the estimator: gyro - gyro_bias; (acc - acc_offset) / acc_scale; both then
    rotated by mounting (IMU frame -> trunk frame). Only while DISARMED; always answered by
    RAT_CALIB_IMU (the effective values and the result). Identity (zeros, ones, quaternion 1 0 0
    0) leaves the samples unchanged."""

    #: Gyro bias, IMU frame, subtracted. [float[3], rad/s]
    gyro_bias: tuple[float, ...]
    #: Accelerometer offset, IMU frame, subtracted. [float[3], m/s/s]
    acc_offset: tuple[float, ...]
    #: Accelerometer scale per IMU axis (divided by), 0.5..2. [float[3]]
    acc_scale: tuple[float, ...]
    #: Unit quaternion (w, x, y, z): IMU frame -> trunk frame. [float[4]]
    mounting: tuple[float, ...]


@dataclass(frozen=True)
class ImuCalibration:
    """RAT_CALIB_IMU (44044). Firmware -> host: the IMU calibration (answer to RAT_CALIB_IMU_SET
    and to RAT_CALIB_GET servo 254)."""

    #: FNV-1a 32 of the IMU calibration (13 float32 little-endian: gyro_bias, acc_offset, acc_scale,
    #: mounting). [uint32_t]
    imu_calibration_hash: int
    #: Gyro bias, IMU frame. [float[3], rad/s]
    gyro_bias: tuple[float, ...]
    #: Accelerometer offset, IMU frame. [float[3], m/s/s]
    acc_offset: tuple[float, ...]
    #: Accelerometer scale per IMU axis. [float[3]]
    acc_scale: tuple[float, ...]
    #: Unit quaternion (w, x, y, z): IMU frame -> trunk frame. [float[4]]
    mounting: tuple[float, ...]
    #: RAT_RESULT_ACCEPTED, or why a RAT_CALIB_IMU_SET was refused (values unchanged). [uint8_t,
    #: RAT_RESULT]
    result: int = 0


@dataclass(frozen=True)
class FootCalibrationSet:
    """RAT_CALIB_FEET_SET (44045). Host -> firmware: set the foot calibration, a contact
    threshold per foot: contact bit k = foot_force[k] > threshold[k] (the sample's reading, as
    RAT_TICK_TELEMETRY reports it) instead of the port's contact bit. NaN = no threshold for that
    foot (the port's bit, the default). Only while DISARMED; always answered by RAT_CALIB_FEET
    (the effective values and the result)."""

    #: Contact threshold per foot (FL, FR, RL, RR) in the sensor's reading, |threshold| at most
    #: 1000, or NaN. [float[4], N]
    threshold: tuple[float, ...]


@dataclass(frozen=True)
class FootCalibration:
    """RAT_CALIB_FEET (44046). Firmware -> host: the foot calibration (answer to
    RAT_CALIB_FEET_SET and to RAT_CALIB_GET servo 253)."""

    #: FNV-1a 32 of the foot calibration (4 float32 little-endian, thresholds FL, FR, RL, RR; a NaN
    #: as 0x7FC00000). [uint32_t]
    foot_calibration_hash: int
    #: Contact threshold per foot (FL, FR, RL, RR), NaN = the port's contact bit. [float[4], N]
    threshold: tuple[float, ...]
    #: RAT_RESULT_ACCEPTED, or why a RAT_CALIB_FEET_SET was refused (values unchanged). [uint8_t,
    #: RAT_RESULT]
    result: int = 0


@dataclass(frozen=True)
class EstLegsSet:
    """RAT_EST_LEGS_SET (44047). Host -> firmware: set one row of the on-board estimator's leg
    table: the foot tip of leg row / 3 (FL, FR, RL, RR), axis row % 3 (x, y, z; m, trunk frame)
    as a cubic polynomial in the leg's (hip, reel) servo angles (rad), coefficients of 1, h, r,
    h^2, hr, r^2, h^3, h^2 r, h r^2, r^3. The robot's legs (rat_hil.sim.fit_legs on its twin
    profile); the default is the twin's generated table. Only while DISARMED; always answered by
    RAT_EST_LEGS (the row as the firmware now holds it and the result). The firmware uses each
    row as it arrives: upload all 12, then check the hash."""

    #: The row's coefficients, each finite with magnitude at most 1. [float[10]]
    coef: tuple[float, ...]
    #: Row 0..11 = 3 * leg + axis. [uint8_t]
    row: int


@dataclass(frozen=True)
class EstLegs:
    """RAT_EST_LEGS (44048). Firmware -> host: one row of the estimator's leg table (answer to
    RAT_EST_LEGS_SET and, 12 of them, to RAT_CALIB_GET servo 252)."""

    #: FNV-1a 32 of the whole table after this change (120 float32 little-endian, rows 0..11,
    #: coefficients in order). [uint32_t]
    leg_table_hash: int
    #: The row's coefficients (all 0 for an invalid row). [float[10]]
    coef: tuple[float, ...]
    #: Row 0..11. [uint8_t]
    row: int
    #: RAT_RESULT_ACCEPTED, or why a RAT_EST_LEGS_SET was refused (table unchanged). [uint8_t,
    #: RAT_RESULT]
    result: int = 0


@dataclass(frozen=True)
class EstServoSet:
    """RAT_EST_SERVO_SET (44049). Host -> firmware: set the on-board estimator's servo model, the
    robot's servos as its leg odometry predicts them from the commands (hobby servos report no
    angle): each command acts latency_ticks later, its set point slews at speed_rad_s and the
    joint lags it by joint_tau_s (first order). The robot's servos (EstimatorParams.with_servo_of
    on its twin profile); the default is the legacy twin's (generated). Only while DISARMED;
    always answered by RAT_EST_SERVO (the model the firmware now holds and the result). Kept
    across episodes; the attitude filter is not reset."""

    #: Set point slew speed, finite, above 0 and at most 1000. [float, rad/s]
    speed_rad_s: float
    #: Joint lag time constant, finite, 0..1. [float, s]
    joint_tau_s: float
    #: Ticks between a command and the servo acting on it, 0..3. [uint8_t]
    latency_ticks: int


@dataclass(frozen=True)
class EstServo:
    """RAT_EST_SERVO (44051). Firmware -> host: the estimator's servo model (answer to
    RAT_EST_SERVO_SET and to RAT_CALIB_GET servo 251)."""

    #: FNV-1a 32 of the model after this change (speed_rad_s and joint_tau_s as float32
    #: little-endian, then latency_ticks as one byte). [uint32_t]
    servo_model_hash: int
    #: Set point slew speed in use. [float, rad/s]
    speed_rad_s: float
    #: Joint lag time constant in use. [float, s]
    joint_tau_s: float
    #: Command latency in use, ticks. [uint8_t]
    latency_ticks: int
    #: RAT_RESULT_ACCEPTED, or why a RAT_EST_SERVO_SET was refused (model unchanged). [uint8_t,
    #: RAT_RESULT]
    result: int = 0
    #: With RAT_RESULT_INVALID, the values out of range: bit 0 speed_rad_s, bit 1 joint_tau_s, bit 2
    #: latency_ticks; else 0. [uint8_t]
    refused: int = 0


@dataclass(frozen=True)
class SetupSigning:
    """RAT_SETUP_SIGNING (44060). Host -> firmware (rat-hil pair): set the MAVLink 2 signing key.
    Accepted while DISARMED from an unpaired firmware, or signed with the current key; answered
    by RAT_COMMAND_ACK (command RAT_CMD_SETUP_SIGNING). The port stores the key (SITL: a file,
    MCU: flash). An all-zero key unpairs (signed with the current key only)."""

    #: MAVLink signing timestamp (10 us units since 2015-01-01 UTC) the firmware starts from.
    #: [uint64_t]
    initial_timestamp: int
    #: The new secret key. [uint8_t[32]]
    secret_key: tuple[int, ...] = field(repr=False)


@dataclass(frozen=True)
class SitlTruth:
    """RAT_SITL_TRUTH (44050). SITL (component 200 of system 1) -> host: the twin's ground truth
    at the end of a cluster, sent right after its RAT_CLUSTER_STATE. A robot never sends it."""

    #: Trunk position, world frame. [double[3], m]
    position: tuple[float, ...]
    #: Trunk x displacement since the start of the episode. [double, m]
    forward_distance: float
    #: x of the scene's end mark (course end), world frame. [double, m]
    end_mark_x: float
    #: cluster_id of the RAT_CLUSTER_STATE this belongs to. [uint32_t]
    cluster_id: int
    #: tick of the RAT_CLUSTER_STATE this belongs to. [uint32_t]
    tick: int
    #: SITL episode (1 for the first arm, +1 per arm). [uint32_t]
    episode: int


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
    | EstLegsSet
    | EstLegs
    | EstServoSet
    | EstServo
    | SetupSigning
    | SitlTruth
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
    EstLegsSet,
    EstLegs,
    EstServoSet,
    EstServo,
    SetupSigning,
    SitlTruth,
)
#: logical message class <-> its message of the rat_hil dialect (same fields)
MAVLINK_NAMES: dict[type, str] = {
    Heartbeat: "RAT_HEARTBEAT",
    Hello: "RAT_HELLO",
    Info: "RAT_INFO",
    Command: "RAT_COMMAND",
    CommandAck: "RAT_COMMAND_ACK",
    ConfigSet: "RAT_CONFIG_SET",
    Config: "RAT_CONFIG",
    Action: "RAT_ACTION",
    ClusterReport: "RAT_CLUSTER_STATE",
    TickTelemetry: "RAT_TICK_TELEMETRY",
    OnboardAction: "RAT_AUTO_ACTION",
    StatusText: "RAT_STATUSTEXT",
    Status: "RAT_STATUS",
    CalibrationGet: "RAT_CALIB_GET",
    CalibrationSet: "RAT_CALIB_SET",
    Calibration: "RAT_CALIB",
    ImuCalibrationSet: "RAT_CALIB_IMU_SET",
    ImuCalibration: "RAT_CALIB_IMU",
    FootCalibrationSet: "RAT_CALIB_FEET_SET",
    FootCalibration: "RAT_CALIB_FEET",
    EstLegsSet: "RAT_EST_LEGS_SET",
    EstLegs: "RAT_EST_LEGS",
    EstServoSet: "RAT_EST_SERVO_SET",
    EstServo: "RAT_EST_SERVO",
    SetupSigning: "RAT_SETUP_SIGNING",
    SitlTruth: "RAT_SITL_TRUTH",
}
#: logical fields that no payload carries (EXTRA_FIELDS of the generator)
NOT_IN_PAYLOAD = frozenset({"from_sitl"})
