"""LinkRobot's first part: the connection and the session handshake.

The state every part shares (the constructor), the transport and codec, receiving and the
bounded waits, commands, HELLO -> INFO (signed once the robot is paired; the freshness
resync), connect() and close(). The other parts (configuration, calibration, telemetry and
truth, stepping) are mixins over this class; rat_hil.robot.link puts them together.
"""

from __future__ import annotations

import abc
import contextlib
import math
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from rat_hil.core.config import OBS_MODES
from rat_hil.link import messages as lm
from rat_hil.link.codec import LinkCodec
from rat_hil.link.errors import (
    FirmwareRefused,
    LinkClosed,
    LinkError,
    LinkTimeout,
)
from rat_hil.link.transport import DEFAULT_BAUD, Transport, codec_for, transport_for
from rat_hil.link.truth import SITL_COMPONENT_ID, TruthTracker, scene_of_text
from rat_hil.native.structs import ServoCal
from rat_hil.protocol import (
    CAP_RX_TIMEOUT,
    CAPABILITY_NAMES,
    CMD_DISARM,
    NODE_HOST,
    PROTOCOL_VERSION,
    RESULT_NAMES,
    STATE_NAMES,
    calibration_hash,
)
from rat_hil.robot.base import Robot, RobotInfo
from rat_hil.robot.capabilities import ServoRow, WireTiming

#: RobotInfo.capabilities entry of a firmware configured for lockstep (RAT_CONFIG.lockstep)
LOCKSTEP_ACTIVE = "lockstep_active"
#: the messages that answer something the host waits for (the inbox of _wait)
_ANSWERS = (
    lm.Info,
    lm.CommandAck,
    lm.Config,
    lm.ClusterReport,
    lm.Calibration,
    lm.Status,
    lm.OnboardAction,
    lm.ImuCalibration,
    lm.FootCalibration,
    lm.EstLegs,
    lm.EstServo,
)
#: one servo's calibration as the protocol carries it (rat_hil.robot.capabilities.ServoRow)
CalRow = ServoRow
_F32 = np.float32


def _version_text(v: int) -> str:
    return f"{(v >> 16) & 0xFF}.{(v >> 8) & 0xFF}.{v & 0xFF}"


#: what a firmware may report in RAT_INFO / RAT_CONFIG (docs/protocol.md): field -> (lo, hi)
REPORTED_RANGES: dict[str, tuple[float, float]] = {
    "tick_hz": (1.0, 10000.0),
    "n_step": (1, 16),
    "obs_mode": (0, len(OBS_MODES) - 1),
    "state": (0, 3),
    "lockstep": (0, 1),
    "telemetry": (0, 1),
    "hil": (0, 1),
}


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
            + ", ".join(bad)
            + "; it is not a rat-hil firmware of this protocol, or it is "
            "broken: reflash it"
        )


class LinkConnection(Robot):
    """The firmware over (transport, codec): state, receive, wait, handshake, close. The
    parts that configure, calibrate, decode and step are mixins over it (LinkRobot)."""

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
        self._cal: list[ServoCal] = []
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

    @classmethod
    def from_port(
        cls, port: str, *, baud: int = DEFAULT_BAUD, timed: bool = False, **options: Any
    ) -> Any:
        """The robot behind a port string (rat_hil.robot.factory.robot_for). timed: its
        transport keeps the wire clock (wire_timing: deploy's deadline accounting)."""
        transport = transport_for(port, baud)  # (LinkError: an unknown scheme)
        if timed:
            from rat_hil.robot.link.timing import TimedTransport

            transport = TimedTransport(transport)
        return cls(transport, baud=baud, **options)

    def open(self) -> None:
        """Open the transport, not yet talking to the firmware (a port that does not open is
        told apart from a firmware that does not answer)."""
        self.transport.open()

    @property
    def wire_timing(self) -> WireTiming | None:
        """The transport's wire clock when the robot was built timed (from_port), else None."""
        from rat_hil.robot.link.timing import TimedTransport

        return self.transport if isinstance(self.transport, TimedTransport) else None

    @property
    def is_signed(self) -> bool:
        """Whether this host signs its frames (the robot is paired)."""
        return bool(self.codec.signing)

    @property
    def is_connected(self) -> bool:
        return self._info is not None and not self._closed

    # -- the parts' hooks (implemented by the mixins; LinkRobot has them all) ----------------
    @abc.abstractmethod
    def _configure(
        self, n_step: int | None, obs_mode: str | None, watchdog_ticks: int | None
    ) -> Any: ...

    @abc.abstractmethod
    def _open_session(self) -> None: ...

    @abc.abstractmethod
    def _sync_calibration(self) -> None: ...

    @abc.abstractmethod
    def _telemetry(self, m: lm.TickTelemetry) -> None: ...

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

    def keepalive(self) -> None:
        """A host heartbeat: feeds the firmware watchdog when no action is due for a while."""
        self._send(lm.Heartbeat(tick=self._cluster_id, flags=0, node=NODE_HOST, state=0))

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
            # armed or not: the DISARM also ends our session; without a handshake there is
            # none, and an unsigned DISARM would end someone else's (pair, doctor: opened only)
            if self.transport.is_open and self._fw_info is not None:
                self._command(CMD_DISARM, "DISARM", timeout_s=min(0.5, self.timeout_s))
        except LinkError:
            pass
        finally:
            self._armed = False
            self.transport.close()
