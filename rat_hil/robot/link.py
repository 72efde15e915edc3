"""LinkRobot: the Robot interface over a link to the firmware (a robot or the SITL).

Three layers (docs/link.md): a Transport moves bytes (serial today,
chosen by the port string: rat_hil.link.transport.transport_for), a LinkCodec turns them into
the logical messages of rat_hil.link.messages (MavlinkCodec today), and LinkRobot speaks only
those messages: it dispatches on their classes, never on a wire format's names.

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

import contextlib
import math
import re
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from rat_hil import firmware_lib as fwlib
from rat_hil.cluster import (
    FLAG_FAULT,
    FLAG_LATE_ACTION,
    FLAG_NAN_ACTION,
    FLAG_WATCHDOG,
    ClusterState,
)
from rat_hil.config import N_FEET, N_SERVOS, OBS_MODES
from rat_hil.link import messages as lm
from rat_hil.link.codec import LinkCodec
from rat_hil.link.errors import (
    FirmwareRefused,
    LinkClosed,
    LinkError,
    LinkTimeout,
    VersionMismatch,
)
from rat_hil.link.transport import DEFAULT_BAUD, Transport, codec_for, transport_for
from rat_hil.link.truth import SITL_COMPONENT_ID, TruthTracker, scene_of_text
from rat_hil.protocol import (  # noqa: F401 - AUTO_*, STATE_NAMES: re-exported for callers
    AUTO_FALLEN,
    AUTO_NAN_ACTION,
    AUTO_TRAPPED,
    CALIB_ALL_SERVOS,
    CALIB_FEET,
    CALIB_IMU,
    CAP_ARM_SLEW,
    CAP_CALIBRATION,
    CAP_FOOT_CALIBRATION,
    CAP_IMU_CALIBRATION,
    CAP_POLICY,
    CAP_RESEND_STATE,
    CAP_RX_TIMEOUT,
    CAP_SESSION,
    CAP_SITL,
    CAP_SITL_TRUTH,
    CAPABILITY_NAMES,
    CMD_ARM,
    CMD_AUTO_ENTER,
    CMD_AUTO_LEAVE,
    CMD_CLEAR_FAULT,
    CMD_DISARM,
    CMD_GET_STATUS,
    CMD_RESEND_STATE,
    CMD_SITL_RESET,
    DEFAULT_SERVO_CALIBRATION,
    FLAG_HANDSHAKE,
    FLAG_LATE,
    FLAG_PAIRED,
    NODE_HOST,
    PROTOCOL_VERSION,
    RESULT_NAMES,
    STATE_NAMES,
    calibration_hash,
)
from rat_hil.protocol import FLAG_ACTION_REJECTED as _FW_REJECTED
from rat_hil.protocol import FLAG_FAULT as _FW_FAULT
from rat_hil.protocol import FLAG_WATCHDOG as _FW_WATCHDOG
from rat_hil.protocol.limits import (
    WATCHDOG_TICKS_DEFAULT,
    WATCHDOG_TICKS_MAX,
    WATCHDOG_TICKS_MIN,
)
from rat_hil.robot.base import Robot, RobotInfo, TickRecord, check_action

#: RobotInfo.capabilities entry of a firmware configured for lockstep (RAT_CONFIG.lockstep)
LOCKSTEP_ACTIVE = "lockstep_active"
#: the messages that answer something the host waits for (the inbox of _wait)
_ANSWERS = (lm.Info, lm.CommandAck, lm.Config, lm.ClusterReport, lm.Calibration, lm.Status,
            lm.OnboardAction, lm.ImuCalibration, lm.FootCalibration)  # fmt: skip
#: how long to wait for the RAT_SITL_TRUTH that follows a cluster state (same write, normally)
TRUTH_WAIT_S = 0.25
#: firmware flag bit -> rat_hil.cluster flag (the bits that a ClusterState carries)
FLAG_MAP = {FLAG_LATE: FLAG_LATE_ACTION, _FW_WATCHDOG: FLAG_WATCHDOG, _FW_FAULT: FLAG_FAULT,
            _FW_REJECTED: FLAG_NAN_ACTION}  # fmt: skip
#: one servo's calibration as the protocol carries it and rat_hil.protocol.calibration_hash
#: hashes it: (centre_us, us_per_rad, min_rad, max_rad, min_us, max_us, direction)
CAL_FIELDS = ("centre_us", "us_per_rad", "min_rad", "max_rad", "min_us", "max_us", "direction")
CalRow = tuple[float, float, float, float, int, int, int]
_F32 = np.float32


@dataclass(frozen=True)
class OnboardStep:
    """One cluster of autonomous mode: what the firmware measured and what its policy did."""

    cluster: ClusterState  # the closed cluster (its action was the policy's, or the reset one)
    state: np.ndarray  # (23,) float32: s_t as the firmware built it
    action: np.ndarray  # (8,) float32: the policy's next action (cluster id + 1)
    flags: int  # RAT_AUTO bits: AUTO_TRAPPED / AUTO_FALLEN (the firmware disarmed), NAN_ACTION
    steps: int  # policy steps since enter_autonomous()


def _version_text(v: int) -> str:
    return f"{(v >> 16) & 0xFF}.{(v >> 8) & 0xFF}.{v & 0xFF}"


def map_flags(fw_flags: int) -> int:
    out = 0
    for bit, flag in FLAG_MAP.items():
        if fw_flags & bit:
            out |= flag
    return out


#: what a firmware may report in RAT_INFO / RAT_CONFIG (docs/protocol.md): field -> (lo, hi)
REPORTED_RANGES: dict[str, tuple[float, float]] = {
    "tick_hz": (1.0, 10000.0), "n_step": (1, 16), "obs_mode": (0, len(OBS_MODES) - 1),
    "state": (0, 3), "lockstep": (0, 1), "telemetry": (0, 1), "hil": (0, 1),
}  # fmt: skip


def check_reported(msg: lm.Info | lm.Config, port: str) -> None:
    """Refuse (LinkError, a handshake error) a RAT_INFO or RAT_CONFIG whose values are not
    finite or out of their documented range, before anything uses them."""
    bad = []
    for name, (lo, hi) in REPORTED_RANGES.items():
        if not hasattr(msg, name):
            continue
        v = float(getattr(msg, name))
        if not (math.isfinite(v) and lo <= v <= hi):
            bad.append(f"{name} {getattr(msg, name)!r} (valid {lo:g}..{hi:g})")
    if bad:
        raise LinkError(
            f"firmware on {port!r} reported invalid values in {type(msg).__name__}: "
            + ", ".join(bad) + "; it is not a rat-hil firmware of this protocol, or it is "
            "broken: reflash it"
        )


class LinkRobot(Robot):
    """The firmware over (transport, codec); construction does no I/O, connect() does.

    transport: a Transport, or a port string that names one (transport_for: a device path,
    a pty path, a pyserial URL, a CAN URL; baud applies to serial). codec: the transport's
    (Transport.default_codec: MavlinkCodec on serial) by default.
    `with LinkRobot(...) as robot:` connects on entry; otherwise call connect() (it returns
    the robot: `robot = LinkRobot(port).connect()`).
    """

    #: Protocol version this host speaks (tests patch it to provoke a mismatch).
    protocol_version: int = PROTOCOL_VERSION

    def __init__(
        self,
        transport: Transport | str,
        codec: LinkCodec | None = None,
        *,
        baud: int = DEFAULT_BAUD,
        timeout_s: float = 1.0,
        connect_timeout_s: float = 3.0,
        n_step: int | None = None,
        obs_mode: str | None = None,
        lockstep: bool = True,
        watchdog_ticks: int | None = None,
        arm_slew_us: int = 0,
        telemetry: bool = False,
        soft_start_clusters: int = 1,
        on_text: Callable[[str], None] | None = None,
        signing_key: bytes | None = None,
        clear_fault: bool = False,
    ) -> None:
        super().__init__()
        if soft_start_clusters < 1:
            raise ValueError("soft_start_clusters must be >= 1 (reset returns a neutral cluster)")
        if obs_mode is not None and obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {OBS_MODES}, got {obs_mode!r}")
        if isinstance(transport, str):
            transport = transport_for(transport, baud)  # (LinkError: an unknown scheme)
        self.transport: Transport = transport
        self.port = transport.name
        self.timeout_s = float(timeout_s)
        self.connect_timeout_s = float(connect_timeout_s)
        self.lockstep = bool(lockstep)
        self.telemetry = bool(telemetry)
        self.arm_slew_us = int(arm_slew_us)
        self.soft_start_clusters = int(soft_start_clusters)
        self.on_text = on_text
        # the codec of what the transport carries (MAVLink bytes, CAN frame records)
        self.codec: LinkCodec = codec if codec is not None else codec_for(transport)
        self.truth = TruthTracker()
        self.truth_missing = 0  # cluster states whose RAT_SITL_TRUTH did not come
        self.texts: deque[str] = deque(maxlen=50)  # firmware RAT_STATUSTEXT, newest last
        self.status: lm.Status | None = None  # last Status
        self.fw_state: int | None = None
        self.last_firmware_flags = 0
        self.stale_clusters = 0  # cluster states for an older action (held or replayed)
        self.late_clusters = 0  # of those, held because our action came late (free running)
        self.flushes = 0  # codec resyncs written (firmware without RAT_CAP_RX_TIMEOUT)
        self.stalls = 0  # waits that stalled (a heartbeat was sent)
        self.resent_actions = 0  # actions sent again after a stall (with RAT_CMD_RESEND_STATE)
        #: no answer for this long while armed: flush the firmware's parser (see _flush)
        self.stall_s = 0.05
        self._rtt: float | None = None  # smoothed step round trip (paced SITL, free running)
        # a partial frame older than this is garbage (3 maximum frames at the baud rate)
        self._partial_age_s = max(0.05, 3 * self.codec.max_frame_bytes * 10 / baud)
        self._fw_caps = 0  # RAT_INFO.capabilities
        self.is_sitl = False  # RAT_CAP_SITL: the firmware runs against the twin
        self._truth = False  # RAT_CAP_SITL_TRUTH: a RAT_SITL_TRUTH follows every cluster state
        self._inbox: deque[lm.Message] = deque()
        self._last_rx = time.monotonic()
        self._cluster_id = 0
        self._max_cluster_id = -1  # newest cluster id the firmware reported
        self._armed = False
        self.autonomous = False
        self.policy_id = ""  # RAT_INFO.policy_id of a firmware with an on-board policy
        self.sitl_scene = ""  # the SITL's scene (rat_hil.link.truth.SCENE_TEXT_PREFIX)
        #: the firmware's servo calibration (RAT_CALIB_GET after the handshake; refreshed by
        #: set_calibration and whenever RAT_INFO reports another hash): the telemetry decode
        self._cal: list[fwlib.ServoCal] = []
        self._cal_table: tuple[CalRow, ...] = ()
        self._info: RobotInfo | None = None
        self._fw_info: lm.Info | None = None  # Info of the handshake
        self._config: lm.Config | None = None
        self._signing_key = signing_key
        #: a FAULT found at the start of a session is cleared (RAT_CMD_CLEAR_FAULT, in our own
        #: signed session) instead of refused; cleared_fault then says which
        self.clear_fault = bool(clear_fault)
        self.cleared_fault = ""
        self._want = (n_step, obs_mode, watchdog_ticks)  # what every session configures
        self._session_fresh = False  # a session is open and nothing has armed in it yet
        self._challenge = 0  # RAT_INFO.challenge of the last session: the next hello's nonce
        self._pending_key: bytes | None = None  # signing.key.new being tried (pair interrupted)
        self._stale_hello: str | None = None  # "signing: hello too old, robot at N" seen
        self.clock_resyncs = 0  # times we signed from the robot's newest (our clock behind)

    # -- connect ----------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self._info is not None and not self._closed

    def connect(self) -> LinkRobot:
        """Open the transport, handshake, configure and read the calibration; returns self.

        Idempotent while connected. On failure the transport is closed again and the robot
        cannot be reused (make a new one)."""
        if self._closed:
            raise LinkClosed(f"LinkRobot on {self.port!r} is closed: make a new one")
        if self._info is not None:
            return self
        try:
            self.transport.open()
            self._open_session()
            info = self._fw_info
            assert info is not None
            self._fw_caps = int(info.capabilities)
            self.is_sitl = bool(self._fw_caps & CAP_SITL)
            self._truth = bool(self._fw_caps & CAP_SITL_TRUTH)
            if self._fw_caps & CAP_POLICY:
                self.policy_id = info.policy_id
            self._sync_calibration()
        except BaseException:
            self.transport.close()
            self._closed = True
            raise
        self._info = self._make_info()
        return self

    def __enter__(self) -> LinkRobot:
        return self.connect()

    # -- info -------------------------------------------------------------------------------
    @property
    def info(self) -> RobotInfo:
        if self._info is None:
            raise RuntimeError(f"LinkRobot on {self.port!r} is not connected: call connect()")
        return self._info

    @property
    def firmware_info(self) -> lm.Info:
        """The firmware's Info of the current session (after connect())."""
        if self._fw_info is None:
            raise RuntimeError(f"LinkRobot on {self.port!r} is not connected: call connect()")
        return self._fw_info

    def _make_info(self) -> RobotInfo:
        i, c = self.firmware_info, self._config
        assert c is not None
        caps = {name for bit, name in CAPABILITY_NAMES.items() if i.capabilities & bit}
        if int(c.lockstep):
            caps.add(LOCKSTEP_ACTIVE)
        return RobotInfo(
            backend="link",
            n_servos=int(i.servo_count),
            tick_hz=float(i.tick_hz),
            n_step=int(c.n_step),
            obs_mode=OBS_MODES[int(c.obs_mode)],
            version=f"ratfw/{_version_text(int(i.firmware_version))}",
            protocol_version=int(i.protocol_version),
            robot_id=f"{int(i.robot_id):08x}",
            capabilities=frozenset(caps),
            # the table we read (set_calibration changes it after the handshake's RAT_INFO)
            calibration_hash=f"{calibration_hash(self._cal_table):08x}",
            scene=self.sitl_scene,
        )

    # -- receive ----------------------------------------------------------------------------
    def _poll(self, timeout_s: float) -> None:
        data = self.transport.read(timeout_s)
        if data:
            self._last_rx = time.monotonic()
            msgs = self.codec.feed(data)
        else:
            msgs = self.codec.expire(self._partial_age_s)
        for msg in msgs:
            self._dispatch(msg)

    def _dispatch(self, msg: lm.Message) -> None:
        match msg:
            case lm.SitlTruth():
                self.truth.feed(msg)
                return
            case lm.StatusText(text=text):
                scene = scene_of_text(text, SITL_COMPONENT_ID if msg.from_sitl else 0)
                if scene is not None:  # the SITL's scene, sent after Info: not a firmware text
                    self.sitl_scene = scene
                    return
                if text.startswith("signing: hello too old"):  # (before its RAT_INFO)
                    self._stale_hello = text
                self.texts.append(text)
                if self.on_text is not None:
                    self.on_text(text)
                return
            case lm.TickTelemetry():
                # before our handshake it is an earlier session's telemetry still in flight
                if self._fw_info is not None:
                    self._telemetry(msg)
                return
            case lm.Heartbeat(state=state):
                self.fw_state = int(state)
                return
        if isinstance(msg, lm.CommandAck | lm.Status | lm.Info):
            self.fw_state = int(msg.state)
        if isinstance(msg, lm.Status):
            self.status = msg
        elif isinstance(msg, lm.ClusterReport):
            self._max_cluster_id = max(self._max_cluster_id, int(msg.cluster_id))
        if isinstance(msg, _ANSWERS):
            self._inbox.append(msg)

    def _wait(
        self,
        accept: Callable[[Any], bool],
        what: str,
        timeout_s: float | None = None,
        *,
        armed: bool = False,
        stall_s: float | None = None,
        on_stall: Callable[[], None] | None = None,
    ) -> Any:
        """The first inbox message that `accept`s, within a bounded time.

        armed=True: fail at once if the firmware reports that it left ARMED/RUNNING.
        """
        timeout = self.timeout_s if timeout_s is None else timeout_s
        start = time.monotonic()
        deadline = start + timeout
        stall = self.stall_s if stall_s is None else stall_s
        next_flush = start + stall
        while True:
            while self._inbox:
                msg = self._inbox.popleft()
                if accept(msg):
                    return msg
            if armed and self.fw_state not in (None, 1, 2):
                raise LinkError(self._disarmed_message(what))
            now = time.monotonic()
            if now >= next_flush:
                # the firmware may be stuck in a garbage frame, or a frame was lost
                (on_stall or self._flush)()
                next_flush = now + stall
            left = deadline - now
            if left <= 0:
                silent = time.monotonic() - self._last_rx
                raise LinkTimeout(
                    f"no {what} from the firmware on {self.port!r} within {timeout:g} s "
                    f"(last byte {silent:.2f} s ago; firmware state "
                    f"{STATE_NAMES.get(self.fw_state, '?') if self.fw_state is not None else '?'})"
                    ": is it powered and running, at the same baud rate, and is the cable in?"
                )
            self._poll(min(left, 0.05))

    def _disarmed_message(self, what: str) -> str:
        state = STATE_NAMES.get(self.fw_state or 0, str(self.fw_state))
        last = f": {self.texts[-1]!r}" if self.texts else ""
        return (
            f"firmware on {self.port!r} is {state} while waiting for {what}{last} "
            "(watchdog: the host was silent too long; fault: see the text); reset() re-arms"
        )

    def _flush(self) -> None:
        """A stalled wait: a heartbeat shows the host is alive. A firmware without
        RAT_CAP_RX_TIMEOUT also gets zeros first: they complete any half-parsed (bad) frame in
        its parser, which then re-parses the good frames it swallowed. A firmware with it drops
        such a frame by itself within about one tick."""
        self.stalls += 1
        resync = self.codec.resync_bytes()
        if resync and not self._fw_caps & CAP_RX_TIMEOUT:  # (unknown before the handshake)
            self.flushes += 1
            self.transport.write(resync)
        self.keepalive()

    def _require_link(self) -> None:
        if self.transport is None or not self.transport.is_open:
            raise LinkClosed(f"link to {self.port!r} is closed")

    def _send(self, msg: lm.Message) -> None:
        self._require_link()
        self.transport.write(self.codec.encode(msg))

    # -- connect ----------------------------------------------------------------------------
    def _open_session(self) -> None:
        """HELLO (signed if the firmware is paired) and the configuration: a new session.

        The firmware ends a session on every disarm, so reset() opens a new one each time;
        nothing of an earlier session (configuration, watchdog) carries over.
        """
        # signing already (a later session): the challenge the last RAT_INFO gave us
        self._fw_info = self._handshake(self._challenge if self.codec.signing else None)
        if int(self._fw_info.capabilities) & CAP_SESSION and not self._session_opened(
            self._fw_info
        ):
            self._fw_info = self._signed_handshake(self._fw_info)
        if int(self._fw_info.capabilities) & CAP_SESSION and not self._session_opened(
            self._fw_info
        ):
            raise LinkError(f"firmware on {self.port!r} opened no session for our RAT_HELLO")
        self._challenge = int(self._fw_info.challenge)  # what the next session's hello carries
        self._config = self._configure(*self._want)
        self._session_fresh = True
        if self._cal_table and calibration_hash(self._cal_table) != int(
            self._fw_info.calibration_hash
        ):
            self._sync_calibration()  # someone changed it between our sessions

    @staticmethod
    def _session_opened(info: lm.Info) -> bool:
        """Did this very hello open the session (not someone's earlier one)?"""
        return bool(info.flags & FLAG_HANDSHAKE) and info.session_nonce == info.nonce

    def _signed_handshake(self, info: lm.Info) -> lm.Info:
        """The firmware is paired (it identified itself but opened no session): sign."""
        from rat_hil.link.keys import commit_pending_key, key_path, load_key, load_pending_key

        robot = int(info.robot_id)
        if not int(info.flags) & FLAG_PAIRED:
            raise LinkError(
                f"firmware on {self.port!r} opened no session for our RAT_HELLO "
                f"(flags {int(info.flags):#06x})"
            )
        pending = load_pending_key(robot) if self._signing_key is None else None
        if not self.codec.signing:
            key = self._signing_key if self._signing_key is not None else load_key(robot)
            if key is None and pending is not None:  # a first pairing whose ack was lost
                key, pending = pending, None
                self._pending_key = key
            if key is None:
                raise LinkError(
                    f"firmware on {self.port!r} (robot {robot:08x}) is paired: it only obeys "
                    f"signed frames, and this host has no key for it ({key_path(robot)} is "
                    f"missing): run `rat-hil pair --port {self.port}` on the host that holds "
                    "the key, or copy that key here"
                )
            self.codec.setup_signing(key)
        # the hello carries the firmware's challenge (a recorded hello never opens a session);
        # a refusal for the freshness says where the robot is: sign from there, once
        for _ in range(4):
            self._stale_hello = None
            info = self._handshake(int(info.challenge))
            if self._session_opened(info):
                if self._pending_key is not None:  # the robot proved the pending key
                    commit_pending_key(robot)
                    self._pending_key = None
                    if self.on_text is not None:
                        self.on_text(f"host: robot {robot:08x} had the new key of an interrupted "
                                     f"`rat-hil pair`; it is now {key_path(robot)}")  # fmt: skip
                return info
            if self._stale_hello is not None and self._resync(robot, self._stale_hello):
                continue
            if pending is None:
                break
            # an interrupted re-keying: the robot may have the new key already
            self.codec.setup_signing(pending)
            self._pending_key, pending = pending, None
        raise LinkError(
            f"firmware on {self.port!r} (robot {robot:08x}) refused our signed RAT_HELLO: "
            f"it is paired with another key than {key_path(robot)}; pair it again "
            f"(`rat-hil pair --port {self.port}`, needs the current key or an unpaired "
            "robot)" + (f"; last text: {self.texts[-1]!r}" if self.texts else "")
        )

    #: how far ahead of this host's clock a robot's refusal may move our signing freshness
    #: (an unsigned text could lie; moving ahead is harmless, but bounded)
    MAX_RESYNC_S = 30 * 86400

    def _resync(self, robot: int, text: str) -> bool:
        """The firmware refused our hello as older than its newest (our clock is behind it:
        it jumped back, or another host's was ahead): sign from there. False if the claim is
        beyond MAX_RESYNC_S (then the error says so)."""
        from rat_hil.link.keys import signing_timestamp_now

        m = re.search(r"robot at (\d+)", text)
        if m is None:
            return False
        newest = int(m.group(1))
        if self.codec.name == "mavlink" and newest - signing_timestamp_now() // 100_000 > (
            self.MAX_RESYNC_S
        ):
            raise LinkError(
                f"robot {robot:08x} on {self.port!r} has accepted signing timestamps up to "
                f"{newest} s since 2015, more than {self.MAX_RESYNC_S // 86400} days ahead of "
                "this host's clock: is this host's clock right? (the robot refuses frames older "
                "than it has seen; re-pair it with `rat-hil pair` from a host whose clock is "
                "right, or clear its key at the robot)"
            )
        moved = self.codec.sign_above(newest)
        if moved and self.on_text is not None:
            self.on_text(f"host: the robot's signing clock is ahead of ours ({text!r}); "
                         "signing from there")  # fmt: skip
        self.clock_resyncs += 1
        return moved > 0

    def _handshake(self, nonce: int | None = None) -> lm.Info:
        if nonce is None:
            nonce = int(time.monotonic_ns() & 0xFFFFFFFF)
        deadline = time.monotonic() + self.connect_timeout_s
        while True:  # resend: the first HELLO may meet a parser still in someone's garbage
            self._send(lm.Hello(nonce=nonce, protocol_version=self.protocol_version))
            try:
                info = self._wait(
                    lambda m: isinstance(m, lm.Info) and m.nonce == nonce,
                    "RAT_INFO",
                    min(0.3, max(0.01, deadline - time.monotonic())),
                )
                break
            except LinkTimeout:
                if time.monotonic() >= deadline:
                    raise LinkTimeout(
                        f"no answer to RAT_HELLO on {self.port!r} within "
                        f"{self.connect_timeout_s:g} s: is the firmware running (for the SITL: "
                        "is `rat-hil sitl` still up?) and at the same baud rate?"
                    ) from None
        if int(info.protocol_version) != self.protocol_version:
            raise VersionMismatch(
                self.protocol_version,
                int(info.protocol_version),
                _version_text(int(info.firmware_version)),
            )
        if int(info.servo_count) != N_SERVOS:
            raise LinkError(
                f"firmware reports {info.servo_count} servos; this host drives {N_SERVOS}"
            )
        check_reported(info, self.port)
        return info

    def _command(
        self, command: int, name: str, timeout_s: float | None = None, param: int = 0
    ) -> Any:
        self._send(lm.Command(command=command, param=param & 0xFFFFFFFF))
        ack = self._wait(
            lambda m: isinstance(m, lm.CommandAck) and m.command == command,
            f"RAT_COMMAND_ACK for {name}",
            timeout_s,
        )
        if int(ack.result) != 0:
            raise FirmwareRefused(
                f"firmware refused {name}: {RESULT_NAMES.get(int(ack.result), ack.result)} in "
                f"state {STATE_NAMES.get(int(ack.state), ack.state)}"
                + (f" (last text: {self.texts[-1]!r})" if self.texts else "")
            )
        return ack

    def _configure(
        self, n_step: int | None, obs_mode: str | None, watchdog_ticks: int | None
    ) -> Any:
        info = self._fw_info
        if int(info.state) == 3:
            from rat_hil.protocol import dialect

            # which fault (RAT_STATUS.fault; the firmware's text may be long gone)
            code = int(self.request_status().fault)
            entry = dialect.enums["RAT_FAULT"].get(code)
            why = f" {entry.name if entry else code}: {entry.description if entry else '?'}"
            if self.texts:
                why += f" ({self.texts[-1]!r})"
            if not self.clear_fault:
                raise LinkError(
                    f"firmware on {self.port!r} is in FAULT{why}; clear it deliberately "
                    "after fixing the cause (`rat-hil deploy --clear-fault`, LinkRobot("
                    "clear_fault=True): RAT_CMD_CLEAR_FAULT in this host's session)"
                )
            self._command(CMD_CLEAR_FAULT, "CLEAR_FAULT")
            self.cleared_fault = f"cleared a FAULT,{why}"
            if self.on_text is not None:
                self.on_text(f"host: robot was in FAULT{why}; cleared it (--clear-fault)")
        if int(info.state) != 0 and not int(info.capabilities) & CAP_SESSION:
            self._command(CMD_DISARM, "DISARM")  # a previous session left it armed
        n = int(info.n_step) if n_step is None else int(n_step)
        # set explicitly in every session: never a value an earlier session left behind
        wd = WATCHDOG_TICKS_DEFAULT if watchdog_ticks is None else int(watchdog_ticks)
        # (lockstep ticks inside a cluster do not count towards the watchdog: any wd works)
        if self.arm_slew_us and not int(info.capabilities) & CAP_ARM_SLEW:
            raise FirmwareRefused(f"firmware on {self.port!r} cannot slew the arm "
                                  "(no RAT_CAP_ARM_SLEW); use arm_slew_us=0")  # fmt: skip
        mode = int(info.obs_mode) if obs_mode is None else OBS_MODES.index(obs_mode)
        self._send(lm.ConfigSet(
            watchdog_ticks=wd,
            n_step=n,
            obs_mode=mode,
            lockstep=int(self.lockstep),
            telemetry=int(self.telemetry),
            hil=0,
            arm_slew_us=self.arm_slew_us,
        ))  # fmt: skip
        ack = self._wait(
            lambda m: isinstance(m, lm.CommandAck) and m.command == 0,
            "RAT_COMMAND_ACK for RAT_CONFIG_SET",
        )
        if int(ack.result) != 0:
            raise FirmwareRefused(
                f"firmware refused the configuration n_step={n} "
                f"obs_mode={mode} watchdog_ticks={wd}: "
                f"{RESULT_NAMES.get(int(ack.result), ack.result)}"
            )
        config = self._wait(lambda m: isinstance(m, lm.Config), "RAT_CONFIG")
        check_reported(config, self.port)
        # what the firmware says it configured must be what we asked: never arm a robot
        # whose watchdog is off or longer than the protocol allows because it says so
        asked = {"watchdog_ticks": wd, "n_step": n, "obs_mode": mode}
        wrong = {k: int(getattr(config, k)) for k, v in asked.items()
                 if int(getattr(config, k)) != v}  # fmt: skip
        if wrong or (wd != 0 and not WATCHDOG_TICKS_MIN <= int(config.watchdog_ticks)
                     <= WATCHDOG_TICKS_MAX):  # fmt: skip
            raise FirmwareRefused(
                f"firmware on {self.port!r} reports another configuration than the one it "
                f"acknowledged: {wrong} (asked {asked}); not arming a robot whose watchdog or "
                "timing is not what this host set"
            )
        return config

    # -- calibration ----------------------------------------------------------------------
    @property
    def calibration(self) -> tuple[CalRow, ...]:
        """The firmware's servo calibration, servo 0..7 (CAL_FIELDS each), as last read."""
        return self._cal_table

    def read_calibration(self) -> tuple[CalRow, ...]:
        """RAT_CALIB_GET for all servos: the firmware's table, checked against its hash."""
        self._require_open()
        self._sync_calibration()
        return self._cal_table

    def set_calibration(self, servo: int, cal: CalRow) -> CalRow:
        """RAT_CALIB_SET one servo; returns the values the firmware now holds.

        The firmware takes it only while DISARMED and in our session (FirmwareRefused with its
        reason otherwise: DENIED while armed, INVALID for values it cannot use).
        """
        self._require_open()
        if not 0 <= int(servo) < N_SERVOS:
            raise ValueError(f"servo must be 0..{N_SERVOS - 1}, got {servo}")
        self._reopen_session_if_ended()
        values = dict(zip(CAL_FIELDS, cal, strict=True))
        self._send(lm.CalibrationSet(servo=int(servo), **values))
        msg = self._wait(lambda m: isinstance(m, lm.Calibration) and m.servo == int(servo),
                         f"RAT_CALIB for servo {servo}")  # fmt: skip
        if int(msg.result) != 0:
            raise self._calibration_refused(f"the calibration of servo {servo} {values}",
                                            int(msg.result), "calibration")  # fmt: skip
        self._sync_calibration()  # the whole table and its hash, as the firmware holds them
        return self._cal_table[int(servo)]

    def imu_calibration(self, values: lm.ImuCalibrationSet | None = None) -> lm.ImuCalibration:
        """The firmware's IMU calibration (RAT_CALIB_GET servo CALIB_IMU); with values, set it
        first (RAT_CALIB_IMU_SET: disarmed and in our session only, FirmwareRefused otherwise;
        a refused set changes nothing). Needs RAT_CAP_IMU_CALIBRATION."""
        return self._calibration_part(values, CAP_IMU_CALIBRATION, "IMU calibration",
                                      "RAT_CAP_IMU_CALIBRATION", CALIB_IMU, lm.ImuCalibration,
                                      "RAT_CALIB_IMU")  # fmt: skip

    def foot_calibration(
        self, values: lm.FootCalibrationSet | None = None
    ) -> lm.FootCalibration:
        """The firmware's foot calibration (RAT_CALIB_GET servo CALIB_FEET); with values, set
        it first (RAT_CALIB_FEET_SET: disarmed and in our session only, FirmwareRefused
        otherwise; a refused set changes nothing). Needs RAT_CAP_FOOT_CALIBRATION."""
        return self._calibration_part(values, CAP_FOOT_CALIBRATION, "foot calibration",
                                      "RAT_CAP_FOOT_CALIBRATION", CALIB_FEET, lm.FootCalibration,
                                      "RAT_CALIB_FEET")  # fmt: skip

    def _calibration_part(self, values: Any, cap: int, kind: str, cap_name: str, get: int,
                          reply: type, reply_name: str) -> Any:  # fmt: skip
        """Read (RAT_CALIB_GET servo `get`) or set (`values`) one calibration table the
        firmware announces with `cap`; its reply `reply`, FirmwareRefused if refused."""
        self._require_open()
        if not self._fw_caps & cap:
            raise FirmwareRefused(f"firmware on {self.port!r} takes no {kind} "
                                  f"(no {cap_name}): update it")  # fmt: skip
        if values is None:
            self._send(lm.CalibrationGet(servo=get))
        else:
            self._reopen_session_if_ended()
            self._send(values)
        msg = self._wait(lambda m: isinstance(m, reply), reply_name)
        if int(msg.result) != 0:
            raise self._calibration_refused(f"the {kind} {values}", int(msg.result), kind)
        return msg

    def _reopen_session_if_ended(self) -> None:
        if not self._armed and not self._session_fresh and self._fw_caps & CAP_SESSION:
            self._open_session()  # a disarm ended the last session; a new one never arms

    def _calibration_refused(self, what: str, result: int, kind: str) -> FirmwareRefused:
        """The error of a refused RAT_CALIB_SET / RAT_CALIB_IMU_SET / RAT_CALIB_FEET_SET
        (`kind` names the table)."""
        state = STATE_NAMES.get(self.fw_state, "?") if self.fw_state is not None else "?"
        why = {1: "the firmware changes its calibration only while DISARMED",
               2: f"the values are not a valid {kind} (docs/protocol.md section 8)",
               4: "no session: open one (a new LinkRobot) first"}  # fmt: skip
        return FirmwareRefused(
            f"firmware on {self.port!r} refused {what}: {RESULT_NAMES.get(result, result)} "
            f"in state {state} ({why.get(result, 'see the firmware text')}); nothing changed"
        )

    def _sync_calibration(self) -> None:
        """Read every servo's RAT_CALIB; refuse a table whose hash is not the one reported.

        A firmware without RAT_CAP_CALIBRATION drives its servos with the default table."""
        if not self._fw_caps & CAP_CALIBRATION:
            self._set_table((DEFAULT_SERVO_CALIBRATION,) * N_SERVOS)
            return
        self._send(lm.CalibrationGet(servo=CALIB_ALL_SERVOS))
        got: dict[int, lm.Calibration] = {}
        while len(got) < N_SERVOS:
            msg = self._wait(
                lambda m: isinstance(m, lm.Calibration) and 0 <= int(m.servo) < N_SERVOS
                and int(m.servo) not in got,
                f"RAT_CALIB (servo calibration, {len(got)} of {N_SERVOS} received)",
            )  # fmt: skip
            got[int(msg.servo)] = msg
        table = tuple(
            (float(m.centre_us), float(m.us_per_rad), float(m.min_rad), float(m.max_rad),
             int(m.min_us), int(m.max_us), int(m.direction))
            for m in (got[k] for k in range(N_SERVOS))
        )  # fmt: skip
        reported = {int(m.calibration_hash) for m in got.values()}
        mine = calibration_hash(table)
        if reported != {mine}:
            raise LinkError(
                f"firmware on {self.port!r} sent a servo calibration whose hash is "
                f"{mine:08x}, but it reports {', '.join(f'{h:08x}' for h in sorted(reported))}: "
                "it changed while being read, or the link corrupts frames; connect again"
            )
        self._set_table(table)

    def _set_table(self, table: tuple[CalRow, ...]) -> None:
        self._cal_table = table
        self._cal = [fwlib.servo_cal(*c) for c in table]
        if self._info is not None:
            self._info = self._make_info()  # RobotInfo.calibration_hash: what is loaded now

    # -- the Robot interface ----------------------------------------------------------------
    def reset(self, seed: int | None = None) -> ClusterState:
        """Disarm if running, arm (servos to neutral; SITL: new episode), soft start.

        seed: the SITL starts the episode from the start pose drawn with this seed (its
        --reset-noise, as SimRobot's reset_noise; RAT_CMD_SITL_RESET, the low 32 bits); None
        leaves it to the SITL (--seed). A robot cannot be seeded: ignored there.
        """
        self._require_open()
        self._ticks.clear()
        if self._armed or self.fw_state in (1, 2):
            self._command(CMD_DISARM, "DISARM")
            self._armed = False
        self.autonomous = False  # a disarm ends autonomous mode
        if not self._session_fresh and self._fw_caps & CAP_SESSION:
            self._open_session()  # the disarm (or the watchdog) ended the last session
        self._session_fresh = False
        self._inbox.clear()
        self.truth.clear()
        if seed is not None and self.is_sitl:
            self._command(CMD_SITL_RESET, "SITL_RESET", param=int(seed))
        self._command(CMD_ARM, "ARM")
        self._ticks.clear()  # telemetry of idle ticks before the arm is not this episode's
        self._armed = True
        self._cluster_id = 0
        self._max_cluster_id = -1
        state = None
        neutral = np.zeros(N_SERVOS)
        for _ in range(self.soft_start_clusters):
            state = self._exchange(neutral)
        assert state is not None
        return state

    def step(self, action: np.ndarray) -> ClusterState:
        self._require_open()
        if not self._armed:
            raise RuntimeError("LinkRobot.step() before reset(): the firmware is not armed")
        if self.autonomous:
            raise RuntimeError("LinkRobot.step() in autonomous mode: use supervise(), or "
                               "leave_autonomous() first")  # fmt: skip
        return self._exchange(check_action(action))

    # -- autonomous mode (on-board policy) ---------------------------------------------------
    def enter_autonomous(self) -> None:
        """Hand the actions to the firmware's on-board policy (RAT_CMD_AUTO_ENTER).

        Needs reset() first and free running (lockstep=False); the firmware refuses unless its
        policy's N_step, observation mode and tick rate equal the configuration (the
        FirmwareRefused message carries its reason). The next cluster is the policy's neutral
        reset cluster, then the policy's actions.
        """
        self._require_open()
        if not self._armed:
            raise RuntimeError("enter_autonomous() before reset(): the firmware is not armed")
        if not int(self._fw_info.capabilities) & CAP_POLICY:
            raise FirmwareRefused(f"firmware on {self.port!r} has no on-board policy "
                                  "(RAT_CAP_POLICY): build it with one (rat-hil sitl "
                                  "--policy-c DIR, CMake -DRATFW_WITH_POLICY=ON)")  # fmt: skip
        self._command(CMD_AUTO_ENTER, "AUTO_ENTER")
        self.autonomous = True

    def supervise(self) -> OnboardStep:
        """The next cluster of autonomous mode, with the firmware's state and action.

        Feeds the watchdog (a heartbeat per call); bounded by timeout_s; raises LinkError if
        the firmware left ARMED/RUNNING (e.g. its policy reported a fall) before a cluster.
        """
        self._require_open()
        if not self.autonomous:
            raise RuntimeError("supervise() outside autonomous mode: enter_autonomous() first")
        self.keepalive()
        msg = self._wait(lambda m: isinstance(m, lm.ClusterReport), "RAT_CLUSTER_STATE",
                         armed=True, stall_s=self.timeout_s)  # fmt: skip
        cid, tick = int(msg.cluster_id), int(msg.tick)
        auto = self._wait(
            lambda m: isinstance(m, lm.OnboardAction) and (m.cluster_id, m.tick) == (cid, tick),
            f"RAT_AUTO_ACTION for cluster {cid}", stall_s=self.timeout_s,
        )  # fmt: skip
        self.last_firmware_flags = int(msg.flags)
        flags = int(auto.flags)
        if flags & (AUTO_FALLEN | AUTO_TRAPPED):
            self._armed = False  # the firmware disarmed itself
            self.autonomous = False
        return OnboardStep(
            cluster=self._cluster_state(msg),
            state=np.asarray(auto.state, _F32),
            action=np.asarray(auto.action, _F32),
            flags=flags,
            steps=int(auto.steps),
        )

    def leave_autonomous(self) -> None:
        """Give the actions back to the host (RAT_CMD_AUTO_LEAVE); step() works again.

        Until the host's next action the firmware holds the last on-board action (flagged
        LATE): call step() right away (e.g. a ramp to rest from OnboardStep.action).
        """
        self._require_open()
        self._command(CMD_AUTO_LEAVE, "AUTO_LEAVE")
        self.autonomous = False
        # the firmware may already run cluster (newest seen + 1): never reuse an id
        self._cluster_id = (self._max_cluster_id + 2) & 0xFFFFFFFF

    def configure(self, *, n_step: int | None = None, obs_mode: str | None = None) -> RobotInfo:
        """Set N_step and/or the observation mode (disarmed), e.g. to a policy's contract;
        every later session of this robot configures the same. FirmwareRefused if the
        firmware cannot (an observation mode it lacks)."""
        self._require_open()
        want_n, want_mode, wd = self._want
        self._want = (want_n if n_step is None else n_step,
                      want_mode if obs_mode is None else obs_mode, wd)  # fmt: skip
        self._config = self._configure(*self._want)
        self._info = self._make_info()
        return self._info

    @property
    def watchdog_ticks(self) -> int:
        """The firmware's watchdog (ticks without a host frame before it disarms; 0 = off)."""
        return int(self._config.watchdog_ticks)

    def request_status(self) -> lm.Status:
        """Status now (state and link counters of the firmware)."""
        self._command(CMD_GET_STATUS, "GET_STATUS")
        return self._wait(lambda m: isinstance(m, lm.Status), "RAT_STATUS")

    def disarm(self) -> None:
        """DISARM now (servos off); ends the session: reset() or set_calibration() opens a
        new one."""
        self._require_open()
        self._command(CMD_DISARM, "DISARM")
        self._armed = False
        self.autonomous = False
        self._session_fresh = False

    def idle(self, seconds: float) -> None:
        """Wait this long without an action (a human at the keyboard): heartbeats feed the
        watchdog, and what the firmware sends is received (telemetry, texts, state)."""
        self._require_open()
        deadline = time.monotonic() + seconds
        while True:
            self.keepalive()
            left = deadline - time.monotonic()
            if left <= 0:
                return
            self._poll(min(left, self.stall_s))

    def keepalive(self) -> None:
        """A host heartbeat: feeds the firmware watchdog when no action is due for a while."""
        self._send(lm.Heartbeat(tick=self._cluster_id, flags=0, node=NODE_HOST, state=0))

    def _exchange(self, action: np.ndarray) -> ClusterState:
        cid = self._cluster_id

        def mine(m: Any) -> bool:
            if not isinstance(m, lm.ClusterReport):
                return False
            if m.cluster_id != cid:
                self.stale_clusters += 1  # free running: the previous action was held
                if int(m.flags) & 1:  # RAT_FLAG_LATE
                    self.late_clusters += 1
                return False
            return True

        act = lm.Action(cluster_id=cid, action=tuple(float(v) for v in action.astype(_F32)))
        frame = self.codec.encode(act)
        self._require_link()
        self.transport.write(frame)

        def recover() -> None:
            """A stall: our action or its cluster state was lost. Send the action again (the
            firmware drops it as repeated if it has it: same cluster id) and ask for the last
            cluster state again (RAT_CMD_RESEND_STATE), so a lost frame costs one stall, not
            the link timeout. Encoded anew, signed or not: the old frame's freshness is older
            than the heartbeat just sent (a replay), and its sequence number would count as
            255 skipped frames. Free running, a stall before the cluster can have closed only
            keeps the watchdog fed: the state of cluster k comes a whole cluster after its
            action (issue 26: every action was sent twice)."""
            self._flush()
            if time.monotonic() - t0 < expect:
                return
            self.resent_actions += 1
            self.transport.write(self.codec.encode(act))
            if self._fw_caps & CAP_RESEND_STATE:
                self._send(lm.Command(command=CMD_RESEND_STATE, param=0))

        t0 = time.monotonic()
        # a cluster state normally comes after one round trip; stalling past that by 30 ms
        # means a swallowed frame, and the flush must come well inside the watchdog period
        stall = self.stall_s if self._rtt is None else max(self.stall_s, self._rtt + 0.03)
        # ... and always well inside the watchdog period, which silence would trip
        wd = int(self._config.watchdog_ticks)
        if wd:
            stall = min(stall, 0.4 * wd / float(self._fw_info.tick_hz))
        # free running, the action waits for the next boundary (up to a tick) and its cluster
        # then runs n_step ticks: only later is its state overdue
        tick_s = 1.0 / float(self._fw_info.tick_hz)
        expect = 0.0 if self.lockstep else (int(self._config.n_step) + 1) * tick_s + stall
        resent = self.resent_actions
        msg = self._wait(mine, f"RAT_CLUSTER_STATE for cluster {cid}", armed=True, stall_s=stall,
                         on_stall=recover)  # fmt: skip
        rtt = time.monotonic() - t0
        if self.resent_actions == resent:  # a recovered step says nothing about the link
            self._rtt = (rtt if self._rtt is None
                         else 0.8 * self._rtt + 0.2 * min(rtt, 2 * self._rtt))  # fmt: skip
        self._cluster_id = (cid + 1) & 0xFFFFFFFF
        self.last_firmware_flags = int(msg.flags)
        return self._cluster_state(msg)

    def _cluster_state(self, msg: lm.ClusterReport) -> ClusterState:
        truth = self._truth_of(msg) if self._truth else {}
        bits = int(msg.contacts)
        return ClusterState(
            cluster_id=int(msg.cluster_id),
            vel=np.asarray(msg.vel, _F32),
            gyro=np.asarray(msg.gyro, _F32),
            quat=np.asarray(msg.quat, _F32),
            contact=np.array([bool(bits >> k & 1) for k in range(N_FEET)]),
            n_air=int(msg.n_air),
            n_ticks=int(msg.n_ticks),
            flags=map_flags(int(msg.flags)),
            truth=truth,
        )

    def _truth_of(self, state: lm.ClusterReport) -> dict[str, np.ndarray]:
        """The RAT_SITL_TRUTH that follows this cluster state (bounded wait; {} if none)."""
        deadline = time.monotonic() + min(TRUTH_WAIT_S, self.timeout_s)
        next_keepalive = time.monotonic() + self.stall_s
        while True:
            found = self.truth.take(int(state.cluster_id), int(state.tick))
            if found is not None:
                return found
            now = time.monotonic()
            left = deadline - now
            if left <= 0:
                self.truth_missing += 1
                return {}
            if now >= next_keepalive:  # a lost truth frame must not starve the watchdog
                self.keepalive()
                next_keepalive = now + self.stall_s
            self._poll(min(left, 0.02))

    def _telemetry(self, m: lm.TickTelemetry) -> None:
        if int(m.state) not in (1, 2) or not self._cal:
            return  # an idle tick while DISARMED/FAULT belongs to no episode (nor one before
            # the calibration is read: the connection is still being set up)
        # the servo angles the pulses stand for, with the firmware's calibration (0: output off)
        targets = np.array([fwlib.us_to_angle(float(us), cal) if us > 0 else 0.0
                            for us, cal in zip(m.servo_us, self._cal, strict=True)])  # fmt: skip
        bits = int(m.contacts)
        self._ticks.append(TickRecord(
            cluster_id=int(m.cluster_id), t=int(m.tick) / self._fw_info.tick_hz,
            acc=np.asarray(m.acc, _F32), gyro=np.asarray(m.gyro, _F32),
            vel=np.asarray(m.vel, _F32), quat=np.asarray(m.quat, _F32),
            foot_force=np.asarray(m.foot_force, _F32),
            contact=np.array([bool(bits >> k & 1) for k in range(N_FEET)]),
            servo_targets=targets,
        ))  # fmt: skip

    def _require_open(self) -> None:
        if self._closed:
            raise LinkClosed(f"LinkRobot on {self.port!r} is closed")
        if self._info is None:
            raise RuntimeError(f"LinkRobot on {self.port!r} is not connected: call connect()")

    def emergency_disarm(self) -> None:
        """DISARM now without waiting for the answer: one small message straight onto the
        transport (a signal handler's last word). Best effort, never raises: the firmware's
        watchdog covers a dead link."""
        with contextlib.suppress(Exception):
            self.transport.write(self.codec.encode(lm.Command(command=CMD_DISARM)))

    def _close(self) -> None:
        """Disarm (bounded, best effort: the firmware's watchdog covers a dead link)."""
        try:
            if self.transport.is_open:  # armed or not: the DISARM also ends our session
                self._command(CMD_DISARM, "DISARM", timeout_s=min(0.5, self.timeout_s))
        except LinkError:
            pass
        finally:
            self._armed = False
            self.transport.close()
