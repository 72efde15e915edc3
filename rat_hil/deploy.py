"""`rat-hil deploy`: run an ONNX policy on the robot (or the SITL) over the link, safely.

The sequence (DeploySession.run, docs/deploy.md):

 1. load the policy file (shape, contract readable) and the
    calibration file (--calibration PATH: corrupt, outdated)    -> exit 2 on bad input
 2. open the port (missing / permission / busy explained)       -> exit 3
 3. handshake and version check (LinkRobot)                     -> exit 4
 4. contract check against the robot (load_policy_for_robot);
    the firmware's calibration hash against the file's (or an
    upload with --upload-calibration, disarmed)                 -> exit 5
    --dry-run stops here: nothing was armed
 5. arm and soft start: hold the neutral pose, then blend the policy in
 6. control loop: state s_t (ClusterEpisode: make_state and the training reward) -> policy ->
    safety filter (NaN guard, servo limits, change limit) -> step; tilt/fall stop, link-loss
    stop, deadline accounting (cluster state in -> next action out)
 7. on every exit (end, Ctrl-C/SIGTERM, safety stop, error): ramp to the rest pose, disarm;
    a lost link gets a disarm attempt (the firmware's watchdog disarms anyway); a second
    Ctrl-C disarms at once.

Every cluster goes to the telemetry log (RunRecorder) as it happens; events are fsync-ed.
Where each cluster's action comes from is the session's pilot (rat_hil.pilot): the host
policy through the safety filter (HostPilot, deploy) or the firmware's on-board policy
(OnboardPilot, rat_hil.link.supervise); everything else above is the same session.
Runtime code: no torch, no gymnasium (the state and reward come from rat_hil.episode).
"""

from __future__ import annotations

import dataclasses
import gc
import json
import math
import os
import signal
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from types import FrameType
from typing import Any

from rat_hil.config import N_SERVOS
from rat_hil.link.errors import FirmwareRefused, LinkError, VersionMismatch
from rat_hil.link.transport import DEFAULT_BAUD
from rat_hil.pilot import WARM_UP_INFERENCES, HostPilot, Pilot  # noqa: F401 - re-exported
from rat_hil.ports import (  # noqa: F401 - port_error, dead_link_error re-exported
    dead_link_error,
    open_port,
    port_error,
)
from rat_hil.robot.base import LinkHealth, Robot, RobotInfo, link_health
from rat_hil.safety import (
    NEUTRAL_POSE,
    REST_POSE,
    FallDetector,
    SafetyConfig,
    SafetyFilter,
    ramp,
)
from rat_hil.session import (  # noqa: F401 - the session's names, re-exported for callers
    EXIT_CODES,
    EXIT_CONTRACT,
    EXIT_ERROR,
    EXIT_HANDSHAKE,
    EXIT_INTERRUPTED,
    EXIT_LINK_LOST,
    EXIT_OK,
    EXIT_PORT,
    EXIT_SAFETY,
    EXIT_TERMINATED,
    EXIT_USAGE,
    DeployError,
    DeployReport,
    TimedTransport,
    _ImmediateDisarm,
    _ObservedRobot,
    _stats_ms,
)

_USB_SERIAL_SYSFS = Path("/sys/bus/usb-serial/devices")


# ---- port diagnostics (pure helpers, unit-tested; opening a port: rat_hil.ports) ---------
def usb_latency_advice(port: str, sysfs: Path = _USB_SERIAL_SYSFS) -> str:
    """Advice for USB-serial adapters whose latency timer delays every cluster state.

    FTDI adapters hold received bytes up to `latency_timer` ms (default 16 ms, one whole tick
    at 60 Hz) before sending them to the host; 1 ms is what a control loop wants.
    """
    try:
        name = os.path.basename(os.path.realpath(port))
    except OSError:
        return ""
    if not name.startswith("ttyUSB"):
        return ""
    timer = sysfs / name / "latency_timer"
    try:
        ms = int(timer.read_text().strip())
    except (OSError, ValueError):
        return (
            f"{port} is a USB-serial adapter ({name}) without a latency_timer in sysfs; if it "
            "buffers received bytes (many do, for up to 16 ms), try `setserial "
            f"{port} low_latency`"
        )
    if ms <= 1:
        return ""
    return (
        f"{port} ({name}): the USB-serial latency timer is {ms} ms, so every cluster state "
        f"can wait up to {ms} ms in the adapter (the tick is 16.7 ms). Set it to 1 ms: "
        f"`echo 1 | sudo tee {timer}` or `setserial {port} low_latency` (a udev rule makes it "
        "permanent; docs/deploy.md)"
    )


# ---- options and report --------------------------------------------------------------------
#: DeployOptions.calibration (--calibration auto): the robot's own file in the data directory
CALIBRATION_AUTO = "auto"


@dataclass
class DeployOptions:
    policy: Path | None
    port: str
    baud: int = DEFAULT_BAUD
    clusters: int | None = None  # None: until Ctrl-C or a stop
    dry_run: bool = False
    log: Path | None = None
    lockstep: bool = False  # a robot runs free; the SITL can wait for the host (tests)
    gait: bool = False  # the open-loop trot instead of a policy (bring-up)
    force: bool = False  # past a contract mismatch (warned, logged)
    connect_timeout_s: float = 3.0
    link_timeout_s: float = 0.5  # no cluster state for this long while armed: link lost
    settle_s: float = 0.5  # hold neutral after arming
    engage_s: float = 0.5  # blend neutral -> policy
    ramp_s: float = 0.5  # exit ramp to the rest pose (at least; the change limit may add)
    #: settle_s / ramp_s in clusters instead (supervise's --settle / --ramp), when given
    settle_clusters: int | None = None
    ramp_clusters: int | None = None
    #: seeds the run (the env draws the start pose's seed from it: SITL, SimRobot); None: random
    seed: int | None = None
    tick_telemetry: bool | None = None  # per-tick telemetry into the log (default: with --log)
    watchdog_ticks: int | None = None
    expect_calibration: str | None = None  # hex hash the firmware must report
    #: the robot's calibration file (calibration.file): a path, or "auto" for the robot's own
    #: file in the data directory (by RAT_INFO.robot_id); the firmware must hold its servo table
    calibration: str | None = None
    upload_calibration: bool = False  # upload the file's servo table if the firmware differs
    max_delta_per_tick: float | None = None
    tilt_limit_deg: float | None = None
    servo_limit: tuple[float, float] | None = None
    deadline_ms: float | None = None
    progress_s: float = 2.0  # a status line to `say` every this many seconds (0: never)
    #: clear a FAULT found at the handshake (in our session) instead of refusing; reported
    clear_fault: bool = False


# ---- the session ---------------------------------------------------------------------------
class DeploySession:
    """One deployment: run() goes through the whole sequence and returns the report.

    robot: run on this Robot instead of opening options.port (e.g. a SimRobot, in-process:
    the same checks, soft start, control loop, safety filter, stops, exit ramp and report).
    What only a link has (health counters, the emergency disarm) is used where the robot has
    it (rat_hil.robot.base.link_health). pilot: the source of the actions (rat_hil.pilot;
    default HostPilot, the policy of options.policy).
    """

    def __init__(
        self,
        options: DeployOptions,
        say: Callable[[str], None] | None = None,
        robot: Robot | None = None,
        pilot: Pilot | None = None,
    ) -> None:
        self.opt = options
        self.pilot: Pilot = pilot if pilot is not None else HostPilot()
        self._given = robot
        self.health: LinkHealth | None = None
        self.say = say or (lambda text: print(text, file=sys.stderr, flush=True))
        self.report = DeployReport(port=options.port, dry_run=options.dry_run)
        self.controller: Any = None
        self.transport: TimedTransport | None = None
        self.link: Any = None  # the robot (a LinkRobot unless one was given)
        self.robot: _ObservedRobot | None = None
        self.env: Any = None
        self.writer: Any = None
        self.recorder: Any = None
        self.safety: SafetyConfig | None = None
        self.filter: SafetyFilter | None = None
        self.fall: FallDetector | None = None
        self._signal: int = 0  # first SIGINT/SIGTERM received
        self._immediate = False
        self._cleanup = False
        self._policy_contract: Any = None  # the policy file's contract (step 1), if it has one
        self._obs: Any = None
        self._old_handlers: dict[int, Any] = {}
        self._last_applied = NEUTRAL_POSE.copy()
        self._k = 0  # clusters stepped since arming (control + ramp), the log's cluster index
        self._latency: list[float] = []
        self._inference: list[float] = []
        self._roundtrip: list[float] = []
        self._misses = 0
        #: where the host's time between a cluster state and the next action goes
        self._phases: dict[str, list[float]] = {
            "decode_state_reward": [], "checks_and_queue_log": [], "safety_filter": [],
        }  # fmt: skip
        self._events: dict[str, int] = {}
        self._status0: Any = None
        self._t0 = time.monotonic()

    # -- public -------------------------------------------------------------------------------
    def run(self) -> DeployReport:
        rep = self.report
        self._install_signals()
        try:
            self.pilot.load_file(self)  # step 1: the policy file
            self._load_calibration_file()
            if self._given is None:
                self._open_port()
                self._connect()
            else:
                self._use_robot(self._given)
            self._check_contract()
            self._open_log()
            if self.opt.dry_run:
                self.pilot.dry_run(self)
                self._check_interrupt_before_arming()
                self._finish(EXIT_OK, "dry_run", "all checks passed; nothing was armed")
            else:
                self.pilot.warm_up(self)
                self._check_interrupt_before_arming()
                self._soft_start()
                self._control_loop()
        except DeployError as exc:
            self._finish(exc.code, exc.reason, str(exc))
        except _ImmediateDisarm:
            self._finish(EXIT_INTERRUPTED, "immediate_disarm",
                         "second Ctrl-C: disarmed at once, no ramp")  # fmt: skip
        except FirmwareRefused as exc:
            self._finish(EXIT_HANDSHAKE, "firmware refused", str(exc))
        except LinkError as exc:
            wd = self.health.watchdog_ticks if self.health is not None else 0
            tail = (f"; the firmware's watchdog disarms after {wd} ticks without the host"
                    if wd else "")  # fmt: skip
            when = " while armed" if self.report.armed else ""
            self._finish(EXIT_LINK_LOST, "link_lost", f"link lost{when}: {exc}{tail}")
        except Exception as exc:  # noqa: BLE001 - reported with its type; the robot is made safe
            if os.environ.get("RAT_HIL_TRACEBACK"):  # for developers: where it came from
                traceback.print_exc()
            self._finish(EXIT_ERROR, "error", f"{type(exc).__name__}: {exc}")
        finally:
            self._shutdown()
            self._restore_signals()
        rep.duration_s = round(time.monotonic() - self._t0, 3)
        return rep

    # -- signals ------------------------------------------------------------------------------
    def _install_signals(self) -> None:
        try:
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old_handlers[sig] = signal.signal(sig, self._on_signal)
        except ValueError:  # not the main thread (embedded use): no handlers
            self._old_handlers.clear()

    def _restore_signals(self) -> None:
        for sig, handler in self._old_handlers.items():
            signal.signal(sig, handler)
        self._old_handlers.clear()

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        del frame
        if not self._signal:
            self._signal = signum  # graceful: the loop ramps to rest and disarms
            return
        if self._immediate:
            self._send_disarm()  # a third one: disarm again, do not unwind a second time
            return
        self._immediate = True
        self._send_disarm()
        if not self._cleanup:  # past the exit ramp there is nothing left to cut short
            raise _ImmediateDisarm

    def _send_disarm(self) -> None:
        """DISARM now, without waiting: one small frame straight onto the port (a robot
        without a link has nothing to cut short: the exit path closes it)."""
        if self.health is not None:
            self.health.emergency_disarm()  # best effort; the firmware's watchdog covers it

    def _interrupt_code(self) -> int:
        return EXIT_TERMINATED if self._signal == signal.SIGTERM else EXIT_INTERRUPTED

    def _check_interrupt_before_arming(self) -> None:
        if self._signal:
            raise DeployError(self._interrupt_code(), "interrupted before arming; nothing moved",
                              "interrupted")  # fmt: skip

    # -- 1. input files ------------------------------------------------------------------------
    def _load_calibration_file(self) -> None:
        """A --calibration PATH is read and checked before the port opens (a robot's own file,
        "auto", needs its robot id: read after the handshake)."""
        self._calibration: Any = None
        path = self.opt.calibration
        if self.opt.upload_calibration and path is None:
            raise DeployError(EXIT_USAGE, "--upload-calibration needs --calibration PATH|auto "
                              "(the file whose servo table to upload)", "usage")  # fmt: skip
        if path is None or path == CALIBRATION_AUTO:
            return
        from calibration.file import CalibrationError, load

        try:
            self._calibration = load(path)
        except CalibrationError as exc:
            raise DeployError(EXIT_USAGE, f"refused before arming: {exc}",
                              "bad calibration") from exc  # fmt: skip

    # -- 2. the port --------------------------------------------------------------------------
    def _open_port(self) -> None:
        port = self.opt.port
        self.transport = TimedTransport(open_port(port, self.opt.baud))  # pair's path too
        advice = usb_latency_advice(port)
        if advice:
            self.report.warnings.append(advice)
            self.say(f"warning: {advice}")

    # -- 3. handshake -------------------------------------------------------------------------
    def _connect(self) -> None:
        from rat_hil.robot.link import LinkRobot

        assert self.transport is not None
        opt = self.opt
        telemetry = (opt.log is not None) if opt.tick_telemetry is None else opt.tick_telemetry
        try:
            self.link = LinkRobot(
                self.transport, baud=opt.baud, timeout_s=opt.link_timeout_s,
                connect_timeout_s=opt.connect_timeout_s, lockstep=opt.lockstep,
                watchdog_ticks=opt.watchdog_ticks, telemetry=telemetry,
                soft_start_clusters=1, on_text=self._on_firmware_text,
                clear_fault=opt.clear_fault).connect()  # fmt: skip
        except VersionMismatch as exc:
            raise DeployError(EXIT_HANDSHAKE, f"refused before arming: {exc}",
                              "version mismatch") from exc  # fmt: skip
        except LinkError as exc:
            raise DeployError(EXIT_HANDSHAKE, f"handshake failed: {exc}", "handshake") from exc
        except ValueError as exc:
            raise DeployError(EXIT_USAGE, str(exc), "usage") from exc
        self._after_connect()

    def _use_robot(self, robot: Robot) -> None:
        """Step 3 with a robot given by the caller (already connected, or connected here)."""
        self.link = robot  # set first: the exit path closes it whatever fails below
        connect = getattr(robot, "connect", None)
        try:
            if callable(connect):
                connect()  # (idempotent on a LinkRobot)
            robot.info  # noqa: B018 - a robot that cannot say what it is fails here
        except VersionMismatch as exc:
            raise DeployError(EXIT_HANDSHAKE, f"refused before arming: {exc}",
                              "version mismatch") from exc  # fmt: skip
        except LinkError as exc:
            raise DeployError(EXIT_HANDSHAKE, f"handshake failed: {exc}", "handshake") from exc
        self._after_connect()

    def _after_connect(self) -> None:
        self.health = link_health(self.link)
        opt = self.opt
        info = self._configure_for_policy(self.link.info)
        self.report.robot = dataclasses.asdict(info)
        if opt.expect_calibration is not None:
            want = opt.expect_calibration.lower().removeprefix("0x").zfill(8)
            if info.calibration_hash != want:
                raise DeployError(
                    EXIT_CONTRACT,
                    f"refused before arming: the robot's calibration hash is "
                    f"{info.calibration_hash}, expected {want}: upload the calibration of this "
                    "robot, or check that this is the robot you meant",
                    "calibration mismatch",
                )
        self._check_calibration()
        try:
            self._status0 = self.health.request_status() if self.health is not None else None
        except LinkError:
            self._status0 = None
        self._trust_warnings()
        scene = f", scene {info.scene}" if info.scene else ""
        self.say(
            f"deploy: {info.version} on {opt.port}{scene} (protocol v{info.protocol_version}, "
            f"{info.tick_hz:g} Hz, N_step {info.n_step}, obs {info.obs_mode}, "
            f"{'lockstep' if opt.lockstep else 'free running'}, "
            f"robot id {info.robot_id}, calibration {info.calibration_hash})"
        )

    def _trust_warnings(self) -> None:
        """Say loudly what the handshake found about who else can command this robot."""
        link = self.link
        cleared = getattr(link, "cleared_fault", "")
        if cleared:
            self.report.warnings.append(f"the robot was in FAULT: {cleared} (--clear-fault)")
            self.say(f"warning: the robot was in FAULT; {cleared} (--clear-fault)")
        stops = int(getattr(self._status0, "unsigned_stops", 0) or 0)
        if stops:  # (a stop from outside only disarms: it latches nothing)
            self.say(f"warning: since boot the firmware obeyed {stops} stop(s) (DISARM/FAULT) "
                     "from outside a session: someone else on this port stopped it")  # fmt: skip
        codec = getattr(link, "codec", None)
        if codec is None or codec.signing or not link.info.capabilities & {"signing"}:
            return
        text = (f"robot {link.info.robot_id} on {self.opt.port} is NOT PAIRED: any program "
                "that can write to this port can open a session with this host's ids, arm it "
                "and drive its servos (a stranger's hello mid-run disarms this deploy and can "
                f"arm it again); pair it: `rat-hil pair --port {self.opt.port}`")  # fmt: skip
        self.report.warnings.append(text)
        self.say(f"warning: {text}")

    def _configure_for_policy(self, info: RobotInfo) -> RobotInfo:
        """The firmware computes the cluster state the policy observes, where it can (an
        estimated-observation policy needs the on-board estimator). Only the observation
        mode: N_step is the robot's timing, and a policy of another N_step is refused in
        step 4, as is a mode the firmware lacks, with the reason."""
        contract = self._policy_contract
        if contract is None or info.obs_mode == contract.obs_mode:
            return info
        needs = {"estimated": "estimator", "last": "obs_last"}.get(contract.obs_mode)
        if needs is not None and needs not in info.capabilities:
            return info
        if not hasattr(self.link, "configure"):  # a robot built with its mode (SimRobot)
            return info
        try:
            return self.link.configure(obs_mode=contract.obs_mode)
        except LinkError as exc:
            raise DeployError(EXIT_HANDSHAKE, "handshake failed: the firmware refused the "
                              f"policy's observation mode: {exc}", "handshake") from exc

    def _check_calibration(self) -> None:
        """Step 4: the firmware must hold the robot's calibration file's servo table, or get
        it uploaded (--upload-calibration; disarmed, before anything arms)."""
        opt = self.opt
        if opt.calibration is None:
            return
        if self.health is None:
            raise DeployError(EXIT_USAGE, "a calibration file applies to a robot's firmware "
                              f"(a link robot), not to {self.link.info.backend}", "usage")
        from calibration.file import (
            CalibrationError,
            CalibrationMismatch,
            calibration_path,
            load_for_robot,
        )
        from calibration.upload import takes_feet, takes_imu, upload, verify

        robot_id = int(self.link.info.robot_id, 16)
        try:
            if opt.calibration == CALIBRATION_AUTO:
                self._calibration = load_for_robot(robot_id)
                source = str(calibration_path(robot_id))
            else:
                source = str(opt.calibration)
            cal = self._calibration
            uploaded = False
            try:
                digest = verify(self.link, cal, source)
            except CalibrationMismatch:
                if not opt.upload_calibration or opt.dry_run:  # a dry run changes nothing
                    raise
                self.say(f"deploy: uploading the calibration of {source} (servo table, and "
                         "its IMU and feet parts when it has them)")
                digest = upload(self.link, cal, source)
                uploaded = True
        except CalibrationMismatch as exc:
            raise DeployError(EXIT_CONTRACT, f"refused before arming: {exc}",
                              "calibration mismatch") from exc  # fmt: skip
        except CalibrationError as exc:
            raise DeployError(EXIT_USAGE, f"refused before arming: {exc}",
                              "bad calibration") from exc  # fmt: skip
        # what the firmware reports for each table (None: it takes no such table); "hash" is
        # the servo table's, as before
        link = self.link
        hashes = {
            "servo_hash": str(link.info.calibration_hash),
            "imu_hash": (f"{int(link.imu_calibration().imu_calibration_hash):08x}"
                         if takes_imu(link) else None),
            "feet_hash": (f"{int(link.foot_calibration().foot_calibration_hash):08x}"
                          if takes_feet(link) else None),
        }  # fmt: skip
        self.report.calibration = {"file": source, "hash": digest, "uploaded": uploaded,
                                   **hashes}  # fmt: skip
        self.report.robot = dataclasses.asdict(link.info)  # the hash after an upload
        self.say(f"deploy: calibration of {source} "
                 f"{'uploaded' if uploaded else 'matches the firmware'} (servo "
                 f"{hashes['servo_hash']}, imu {hashes['imu_hash'] or '-'}, feet "
                 f"{hashes['feet_hash'] or '-'})")  # fmt: skip

    def _on_firmware_text(self, text: str) -> None:
        self._event("firmware_text", text)

    # -- 4. contract --------------------------------------------------------------------------
    def _check_contract(self) -> None:
        info = self.link.info
        self.pilot.check(self, info)
        opt = self.opt
        overrides: dict[str, Any] = {
            "max_delta_per_tick": opt.max_delta_per_tick,
            "tilt_limit_deg": opt.tilt_limit_deg,
            "deadline_s": None if opt.deadline_ms is None else opt.deadline_ms / 1e3,
        }
        lo, hi = opt.servo_limit if opt.servo_limit is not None else (-1.0, 1.0)
        # the firmware's calibration limits each servo too: the filter clamps to both
        from calibration.limits import action_limits

        table = getattr(self.link, "calibration", None)  # the firmware's; none in the twin
        if table is not None:
            cal_lo, cal_hi = action_limits(table)
        else:
            cal_lo, cal_hi = (-1.0,) * N_SERVOS, (1.0,) * N_SERVOS
        low = tuple(max(lo, c) for c in cal_lo)
        high = tuple(min(hi, c) for c in cal_hi)
        overrides["low"], overrides["high"] = low, high
        self.report.servo_limits = {"low": list(low), "high": list(high)}
        for k, (a, b) in enumerate(zip(cal_lo, cal_hi, strict=True)):
            if not a <= 0.0 <= b:  # (a --servo-limit without 0 is SafetyConfig's usage error)
                raise DeployError(
                    EXIT_CONTRACT,
                    f"refused before arming: the firmware's calibration lets servo {k} move "
                    f"only in [{a:g}, {b:g}] (normalised): the neutral pose 0 that soft start "
                    "and the exit ramp go to is outside it; fix the robot's calibration",
                    "calibration mismatch",
                )
        try:
            self.safety = SafetyConfig.for_timing(info.n_step, info.tick_hz, **overrides)
        except ValueError as exc:
            raise DeployError(EXIT_USAGE, f"safety limits: {exc}", "usage") from exc
        self.filter = SafetyFilter(self.safety)
        self.fall = FallDetector(self.safety)

    # -- log ----------------------------------------------------------------------------------
    def _open_log(self) -> None:
        from rat_hil.episode import ClusterEpisode

        assert self.link is not None
        # one "episode" as long as any run can be: deploy decides when to stop, not the env
        self.robot = _ObservedRobot(self.link, self.transport)
        self.env = ClusterEpisode(robot=self.robot, episode_ticks=2**62)
        if self.opt.log is None:
            return
        import platform

        from rat_hil import __version__
        from rat_hil.telemetry import RunRecorder, TelemetryWriter

        contract = getattr(self.controller, "contract", None)
        meta = {
            "argv": sys.argv, "host": platform.node(), "rat_hil_version": __version__,
            "verb": "deploy", "backend": "link", "port": self.opt.port,
            "policy": self.report.policy, "robot": self.report.robot,
            "timing": dataclasses.asdict(self.env.timing),
            "contract": contract.to_json() if contract is not None else "",
            "safety": dataclasses.asdict(self.safety) if self.safety else {},
            "options": {k: str(v) for k, v in dataclasses.asdict(self.opt).items()},
        }  # fmt: skip
        self.writer = TelemetryWriter(self.opt.log, metadata=meta, fsync_events=True)
        self.recorder = RunRecorder(self.writer, self.env, realtime=not self.opt.lockstep)
        self.report.log = str(self.opt.log)
        self.writer.event("deploy_start", f"{self.report.policy} on {self.opt.port}",
                          t=0.0, robot=self.report.robot)  # fmt: skip

    def _event(self, kind: str, message: str = "", *, sync: bool = False, **data: Any) -> None:
        """Count an event and log it; sync=True writes it now, flushed and fsync-ed (after
        the deferred log work, to keep the order), else with the next cluster's log work."""
        self._count(kind)
        if self.writer is None:
            return
        t = self._k * self.env.timing.cluster_s
        if sync:
            self._drain()
            self.writer.event(kind, message, t=t, **data)
        else:
            msg = {"kind": kind, "message": message, "data": data}
            self._log(partial(self.writer.write, "/event", msg, t))

    def _log(self, work: Callable[[], Any]) -> None:
        """Telemetry work, done while waiting for the next cluster state (TimedTransport)."""
        if self.writer is not None:
            self._defer(work)

    def _defer(self, work: Callable[[], Any]) -> None:
        """Work that is not on the way from a cluster state to the next action (telemetry,
        progress lines): done while waiting for the next cluster state."""
        if self.transport is None:
            work()
        else:
            self.transport.pending.append(work)

    def _drain(self) -> None:
        """Do the deferred telemetry work now (before phase events, at the end)."""
        if self.transport is not None:
            self.transport.run_pending()

    def _check_log(self) -> None:
        err = self.transport.pending_error if self.transport is not None else None
        if err is not None:
            self.transport.pending_error = None  # type: ignore[union-attr]
            raise DeployError(EXIT_ERROR, f"telemetry log failed: {type(err).__name__}: {err}",
                              "error")  # fmt: skip

    def _count(self, kind: str) -> None:
        self._events[kind] = self._events.get(kind, 0) + 1

    # -- 5. soft start ------------------------------------------------------------------------
    def _soft_start(self) -> None:
        assert self.safety is not None
        settle = self._clusters_of(self.opt.settle_s, self.opt.settle_clusters)
        if hasattr(self.link, "soft_start_clusters"):
            self.link.soft_start_clusters = settle  # LinkRobot: held within reset()
        else:
            self.robot.soft_start_clusters = settle  # type: ignore[union-attr]
        self.report.soft_start_clusters = settle
        self._event("arming", f"arm, hold neutral for {settle} clusters", sync=True)
        if self.recorder is not None:
            # before arming: its event is fsync-ed, which must not delay the first action
            self.recorder.episode_start()
        gc.collect()
        gc.freeze()  # what exists now is never collected: shorter GC pauses in the loop
        self.report.armed = True  # from here on the exit path must disarm
        obs, _ = self.env.reset(seed=self.opt.seed)
        self._obs = obs
        self._last_applied = NEUTRAL_POSE.copy()
        self._event("armed", "soft start done: neutral pose")
        self.pilot.begin(self)
        self.say(f"deploy: armed; neutral for {settle} clusters, then the policy")

    def _clusters_of(self, seconds: float, clusters: int | None) -> int:
        assert self.safety is not None
        if clusters is not None:
            return max(1, clusters)
        return self.safety.seconds_to_clusters(seconds) if seconds > 0 else 1

    # -- 6. control loop ----------------------------------------------------------------------
    def _control_loop(self) -> None:
        assert self.safety is not None and self.filter is not None and self.fall is not None
        opt = self.opt
        name = self.pilot.name
        next_progress = time.monotonic() + opt.progress_s if opt.progress_s > 0 else math.inf
        obs = self._obs
        while True:
            if opt.clusters is not None and self.report.clusters >= opt.clusters:
                self._finish(EXIT_OK, "clusters", f"ran {self.report.clusters} clusters")
                return
            if self._signal:
                name_sig = "SIGTERM" if self._signal == signal.SIGTERM else "SIGINT"
                self._finish(self._interrupt_code(), "interrupted",
                             f"{name_sig}: ramped to rest and disarmed")  # fmt: skip
                return
            action, inference_s = self.pilot.act(self, obs)
            self._inference.append(inference_s)
            if self.recorder is not None:
                self._log(partial(self.recorder.on_act, obs, action, inference_s, name))
            obs, reward, _, _, info = self.env.step(action)
            t_env = time.perf_counter()
            # state bytes in -> obs and reward built (LinkRobot decode, make_state, reward)
            self._phases["decode_state_reward"].append(t_env - self.robot.state_at)  # type: ignore[union-attr]
            self._obs = obs
            self._k += 1
            self.report.clusters += 1
            self.report.reward += float(reward)
            self._last_applied = action
            self._account(info)
            if self.recorder is not None:
                self._log(partial(self.recorder.on_cluster, 0, obs, reward, info))
            self._check_log()
            self.pilot.after_step(self)
            why = self.fall(self.robot.last_cluster)  # type: ignore[union-attr]
            self._phases["checks_and_queue_log"].append(time.perf_counter() - t_env)
            if why:
                raise DeployError(EXIT_SAFETY, f"safety stop: {why}", "fall")
            if time.monotonic() >= next_progress:
                next_progress += opt.progress_s
                self._defer(self._progress)  # not between this state and the next action

    def _account(self, info: dict[str, Any]) -> None:
        """Deadline accounting of the cluster just stepped."""
        assert self.robot is not None and self.safety is not None
        lat = self.robot.latency_s
        self._latency.append(lat)
        self._roundtrip.append(self.robot.roundtrip_s)
        if "forward_distance_m" in info:
            self.report.forward_distance_m = float(info["forward_distance_m"])
        if math.isfinite(lat) and lat > self.safety.deadline_s:
            self._misses += 1
            self._event("deadline_miss", f"state -> action {lat * 1e3:.2f} ms",
                        cluster=self._k, latency_s=lat)  # fmt: skip

    def _progress(self) -> None:
        lat = _stats_ms(self._latency[-200:])
        x = self.report.forward_distance_m
        total = f"/{self.opt.clusters}" if self.opt.clusters is not None else ""
        self.say(
            f"deploy: cluster {self.report.clusters}{total}"
            + (f"  x {x:+.3f} m" if x is not None else "")
            + f"  state->action p99 {lat['p99_ms']} ms  misses {self._misses}"
            + (f"  late {self.health.late_clusters}" if self.health is not None else "")
        )

    # -- 7. exit ------------------------------------------------------------------------------
    def _finish(self, code: int, termination: str, message: str) -> None:
        """Record the first termination (later ones, e.g. from the exit ramp, do not win)."""
        rep = self.report
        if rep.termination:
            return
        rep.exit_code, rep.termination, rep.message = code, termination, message

    def _shutdown(self) -> None:
        rep = self.report
        link_ok = rep.exit_code not in (EXIT_LINK_LOST,)
        try:
            if rep.armed and link_ok and not self._immediate and self.pilot.end(self):
                self._exit_ramp()
        except _ImmediateDisarm:
            self._event("immediate_disarm", "second Ctrl-C during the exit ramp", sync=False)
            if rep.termination in ("clusters", "interrupted"):
                rep.termination = "immediate_disarm"
                rep.exit_code = EXIT_INTERRUPTED
        except LinkError as exc:
            self._event("link_lost", f"during the exit ramp: {exc}")
            if rep.exit_code == EXIT_OK:
                rep.exit_code, rep.termination, rep.message = EXIT_LINK_LOST, "link_lost", str(exc)
        except Exception as exc:  # noqa: BLE001 - never skip the disarm below
            self._event("error", f"exit ramp: {type(exc).__name__}: {exc}")
        self._cleanup = True
        gc.unfreeze()
        self._drain()
        self._firmware_status(link_ok and not self._immediate)
        self._disarm_and_close()
        self._summarise()
        self._close_log()

    def _exit_ramp(self) -> None:
        assert self.safety is not None
        start = self._last_applied
        n = self._clusters_of(self.opt.ramp_s, self.opt.ramp_clusters)
        self._event("exit_ramp", f"{rep_reason(self.report)}: ramp to the rest pose",
                    sync=True, start=start, rest=REST_POSE)  # fmt: skip
        obs = self._obs
        for action in ramp(start, REST_POSE, n, self.safety.max_delta_per_cluster):
            if self.recorder is not None:
                self._log(partial(self.recorder.on_act, obs, action, 0.0, "exit-ramp"))
            obs, reward, _, _, info = self.env.step(action)
            self._k += 1
            self.report.ramp_clusters += 1
            self._last_applied = action
            self._account(info)
            if self.recorder is not None:
                self._log(partial(self.recorder.on_cluster, 0, obs, reward, info))

    def _firmware_status(self, ask: bool) -> None:
        if not ask or self.health is None or self._status0 is None:
            return
        try:
            s1 = self.health.request_status()
        except LinkError:
            return
        s0 = self._status0
        keys = ("rx_frames", "rx_errors", "seq_skipped", "seq_repeated", "late_clusters",
                "rejected_actions", "tx_dropped", "watchdog_trips", "repeated_actions",
                # what the firmware refused from anyone but this session's host
                "rx_unsigned", "rx_bad_signature", "rx_replayed", "rx_foreign", "no_session",
                "unsigned_stops", "rate_limited", "rx_future")  # fmt: skip
        self.report.firmware = {k: int(getattr(s1, k)) - int(getattr(s0, k)) for k in keys}

    def _disarm_and_close(self) -> None:
        link = self.link
        if link is None:
            if self.transport is not None:
                self.transport.close()
            return
        try:
            link.close()  # DISARM with a bounded ack wait (best effort), then close the port
            if self.report.armed:
                self._event("disarmed", "DISARM sent, port closed", sync=True)
        except Exception as exc:  # noqa: BLE001
            self._event("error", f"disarm: {type(exc).__name__}: {exc}")

    def _summarise(self) -> None:
        rep = self.report
        self.pilot.summarise(self)
        if self.filter is not None:
            rep.safety = dict(self.filter.counts)
        if self.fall is not None and rep.armed:
            rep.max_tilt_deg = round(self.fall.max_tilt_deg, 2)
        rep.events = dict(self._events)
        cfg = self.safety
        tick_s = (1.0 / cfg.tick_hz) if cfg else math.nan
        cluster_s = cfg.cluster_s if cfg else math.nan
        lat = [v for v in self._latency if math.isfinite(v)]
        rep.timing = {
            "state_to_action": _stats_ms(self._latency),
            "inference": _stats_ms(self._inference),
            "phases": {k: _stats_ms(v) for k, v in self._phases.items()},
            # the telemetry written while waiting for the next cluster state (not in latency)
            "telemetry_in_wait": _stats_ms(self.transport.pending_s if self.transport else []),
            "roundtrip": _stats_ms(self._roundtrip),
            "deadline_ms": round(cfg.deadline_s * 1e3, 3) if cfg else None,
            "deadline_misses": self._misses,
            "tick_budget_ms": round(tick_s * 1e3, 3),
            "cluster_budget_ms": round(cluster_s * 1e3, 3),
            "over_tick_budget": sum(v > tick_s for v in lat),
            "over_cluster_budget": sum(v > cluster_s for v in lat),
            "late_clusters": self.health.late_clusters if self.health is not None else 0,
            "stale_clusters": self.health.stale_clusters if self.health is not None else 0,
            "lockstep": self.opt.lockstep,
        }

    def _close_log(self) -> None:
        w = self.writer
        if w is None:
            return
        try:
            self._drain()
            t = self._k * self.env.timing.cluster_s
            rep = self.report
            if self.recorder is not None and rep.armed:
                self.recorder.episode_end({
                    "termination": rep.termination, "clusters": rep.clusters,
                    "ramp_clusters": rep.ramp_clusters, "exit_code": rep.exit_code,
                    "forward_distance_m": rep.forward_distance_m,
                })  # fmt: skip
            w.event("deploy_end", f"{self.report.termination}: {self.report.message}", t=t,
                    summary=self.report.as_dict())  # fmt: skip
            w.close()
        except Exception:  # noqa: BLE001 - the log must never hide the real outcome
            pass


def rep_reason(rep: DeployReport) -> str:
    return rep.termination or "end"


def deploy(
    options: DeployOptions,
    say: Callable[[str], None] | None = None,
    robot: Robot | None = None,
    pilot: Pilot | None = None,
) -> DeployReport:
    """Run one deployment; the report's exit_code is the process exit code. robot: run on
    it instead of opening options.port; pilot: where the actions come from (default the host
    policy of options.policy: HostPilot; rat_hil.pilot)."""
    return DeploySession(options, say, robot, pilot).run()


def report_json(report: DeployReport) -> str:
    return json.dumps(report.as_dict(), indent=2)
