"""LinkRobot: the Robot interface over a link to the firmware (a robot or the SITL).

Three layers (docs/link.md): a Transport moves bytes (a serial port, a pty or a CAN bus,
chosen by the port string: rat_hil.link.transport.transport_for), a LinkCodec turns them into
the logical messages of rat_hil.link.messages (MavlinkCodec over a byte stream, the CAN codec
over frames), and LinkRobot speaks only those messages: it dispatches on their classes, never
on a wire format's names.

Construction does no I/O (lerobot style); connect() handshakes and configures: Hello ->
Info (protocol version checked, a mismatch is refused naming both versions), disarm if a
previous session left it armed, ConfigSet (lockstep, N_step, ...), then CalibrationGet: the
firmware's servo calibration, checked against its hash, decodes the per-tick telemetry's
pulses into angles (read again when Info reports another hash; set_calibration() writes one
servo's, while disarmed). reset(seed) arms (the SITL starts a new episode on every arm, from
the start pose drawn with `seed`: CMD_SITL_RESET) and soft-starts at the neutral action;
step() sends an Action and returns the firmware's ClusterReport for it as a ClusterState.
Every wait is bounded (timeout_s); a silent, closed or disarmed link raises a LinkError
subclass that says what happened.

Autonomous mode (a firmware built with an on-board policy, RAT_CAP_POLICY): after reset(),
enter_autonomous() hands the actions to the firmware's policy; supervise() then returns each
cluster with the state s_t and the action the firmware computed (RAT_AUTO_ACTION) and feeds
the watchdog; leave_autonomous() gives the actions back to the host (step()).
"""

from __future__ import annotations

from rat_hil.protocol import (  # re-exported for callers: the on-board flags, the state names
    AUTO_FALLEN,
    AUTO_NAN_ACTION,
    AUTO_TRAPPED,
    STATE_NAMES,
)
from rat_hil.robot.capabilities import OnboardStep
from rat_hil.robot.link.board import LinkBoard
from rat_hil.robot.link.calibration import CAL_FIELDS, LinkCalibration
from rat_hil.robot.link.configuration import LinkConfiguration
from rat_hil.robot.link.connection import (
    LOCKSTEP_ACTIVE,
    REPORTED_RANGES,
    CalRow,
    LinkConnection,
    check_reported,
)
from rat_hil.robot.link.handshake import LinkHandshake
from rat_hil.robot.link.pairing import LinkPairing
from rat_hil.robot.link.stepping import LinkStepping
from rat_hil.robot.link.telemetry import FLAG_MAP, TRUTH_WAIT_S, LinkTelemetry, map_flags

__all__ = [
    "AUTO_FALLEN",
    "AUTO_NAN_ACTION",
    "AUTO_TRAPPED",
    "CAL_FIELDS",
    "FLAG_MAP",
    "LOCKSTEP_ACTIVE",
    "REPORTED_RANGES",
    "STATE_NAMES",
    "TRUTH_WAIT_S",
    "CalRow",
    "LinkBoard",
    "LinkCalibration",
    "LinkConfiguration",
    "LinkConnection",
    "LinkHandshake",
    "LinkPairing",
    "LinkRobot",
    "LinkStepping",
    "LinkTelemetry",
    "OnboardStep",
    "check_reported",
    "map_flags",
]


class LinkRobot(
    LinkStepping, LinkHandshake, LinkConfiguration, LinkCalibration, LinkBoard, LinkPairing
):
    """The firmware over (transport, codec); construction does no I/O, connect() does.

    transport: a Transport, or a port string that names one (transport_for: a device path,
    a pty path, a pyserial URL, a CAN URL; baud applies to serial). codec: the transport's
    (Transport.default_codec: MavlinkCodec on serial) by default.
    `with LinkRobot(...) as robot:` connects on entry; otherwise call connect() (it returns
    the robot: `robot = LinkRobot(port).connect()`). rat_hil.robot.factory.robot_for builds
    one from a port string (LinkRobot.from_port).

    The parts, one file each (rat_hil/robot/link/): connection (state, transport, receive,
    waits, commands, close), handshake (connect, sessions, signing), configuration,
    calibration, telemetry (cluster states, ticks, truth), stepping (reset, step, idle,
    autonomous mode); before a session: board (the board's status), pairing (the key).
    """
