"""The session's pre-arm checks (steps 1-4 of rat_hil.deploy.session): the calibration file, the
port (the robot factory), the handshake, the trust warnings, the policy's observation mode,
the firmware's calibration (verified or uploaded), the contract and the safety limits."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

from rat_hil.core.config import N_SERVOS
from rat_hil.core.exits import EXIT_CONTRACT, EXIT_HANDSHAKE, EXIT_USAGE, DeployError
from rat_hil.deploy.options import CALIBRATION_AUTO
from rat_hil.deploy.safety import (
    FallDetector,
    SafetyConfig,
    SafetyFilter,
)
from rat_hil.deploy.state import SessionState
from rat_hil.robot.base import Robot, RobotInfo, link_health
from rat_hil.robot.capabilities import (
    Configurable,
    EstimatorLegTable,
    EstimatorServoModel,
    FirmwareCalibration,
    FirmwareSession,
    LinkError,
    ServoModel,
    VersionMismatch,
    WireTimed,
)
from rat_hil.robot.ports import (
    open_robot,
)

_USB_SERIAL_SYSFS = Path("/sys/bus/usb-serial/devices")


# ---- port diagnostics (pure helpers, unit-tested; opening a port: rat_hil.robot.ports) ---------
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


class PreArmChecks(SessionState):
    """Everything before anything arms; a refusal is a DeployError with its exit code."""

    # -- 1. input files ------------------------------------------------------------------------
    def _load_calibration_file(self) -> None:
        """A --calibration PATH is read and checked before the port opens (a robot's own file,
        "auto", needs its robot id: read after the handshake)."""
        self._calibration: Any = None
        path = self.opt.calibration
        if self.opt.upload_calibration and path is None and self.opt.leg_table is None:
            raise DeployError(
                EXIT_USAGE,
                "--upload-calibration needs --calibration PATH|auto (the file whose servo "
                "table to upload) or --twin ROBOT_ID|FILE (the profile whose estimator leg "
                "table to upload)",
                "usage",
            )
        if path is None or path == CALIBRATION_AUTO:
            return
        from calibration.file import CalibrationError, load

        try:
            self._calibration = load(path)
        except CalibrationError as exc:
            raise DeployError(
                EXIT_USAGE, f"refused before arming: {exc}", "bad calibration"
            ) from exc

    # -- 2. the port --------------------------------------------------------------------------
    def _open_robot(self) -> None:
        """The robot behind options.port (the one factory: rat_hil.robot.factory), its port
        opened (missing / permission / busy explained: rat_hil.robot.ports), nothing said yet."""
        opt = self.opt
        telemetry = (opt.log is not None) if opt.tick_telemetry is None else opt.tick_telemetry
        self.link = open_robot(
            opt.port,
            baud=opt.baud,
            timed=True,
            timeout_s=opt.link_timeout_s,
            connect_timeout_s=opt.connect_timeout_s,
            lockstep=opt.lockstep,
            watchdog_ticks=opt.watchdog_ticks,
            telemetry=telemetry,
            soft_start_clusters=1,
            on_text=self._on_firmware_text,
            clear_fault=opt.clear_fault,
        )
        self.transport = self.link.wire_timing if isinstance(self.link, WireTimed) else None
        advice = usb_latency_advice(opt.port)
        if advice:
            self.report.warnings.append(advice)
            self.say(f"warning: {advice}")

    # -- 3. handshake -------------------------------------------------------------------------
    def _connect(self) -> None:
        assert self.link is not None
        self._handshake(self.link)

    def _use_robot(self, robot: Robot) -> None:
        """Step 3 with a robot given by the caller (already connected, or connected here)."""
        self.link = robot  # set first: the exit path closes it whatever fails below
        self._handshake(robot)

    def _handshake(self, robot: Robot) -> None:
        """connect() (idempotent) and info, their failures as exit 4, then the checks after."""
        try:
            robot.connect()
            robot.info  # noqa: B018 - a robot that cannot say what it is fails here
        except VersionMismatch as exc:
            raise DeployError(
                EXIT_HANDSHAKE, f"refused before arming: {exc}", "version mismatch"
            ) from exc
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
        self._check_estimator()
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
        session = link if isinstance(link, FirmwareSession) else None
        cleared = session.cleared_fault if session is not None else ""
        if cleared:
            self.report.warnings.append(f"the robot was in FAULT: {cleared} (--clear-fault)")
            self.say(f"warning: the robot was in FAULT; {cleared} (--clear-fault)")
        stops = int(self._status0.unsigned_stops or 0) if self._status0 is not None else 0
        if stops:  # (a stop from outside only disarms: it latches nothing)
            self.say(
                f"warning: since boot the firmware obeyed {stops} stop(s) (DISARM/FAULT) "
                "from outside a session: someone else on this port stopped it"
            )
        if session is None or session.is_signed or not link.info.capabilities & {"signing"}:
            return
        text = (
            f"robot {link.info.robot_id} on {self.opt.port} is NOT PAIRED: any program "
            "that can write to this port can open a session with this host's ids, arm it "
            "and drive its servos (a stranger's hello mid-run disarms this deploy and can "
            f"arm it again); pair it: `rat-hil pair --port {self.opt.port}`"
        )
        self.report.warnings.append(text)
        self.say(f"warning: {text}")

    def _configure_for_policy(self, info: RobotInfo) -> RobotInfo:
        """The firmware computes the cluster state the policy observes, where it can (an
        estimated-observation policy needs the on-board estimator). Only the observation
        mode: N_step is the robot's timing, and a policy of another N_step is refused in
        step 4, as is a mode the firmware lacks, with the reason."""
        contract = self.policy_contract
        if contract is None or info.obs_mode == contract.obs_mode:
            return info
        needs = {"estimated": "estimator", "last": "obs_last"}.get(contract.obs_mode)
        if needs is not None and needs not in info.capabilities:
            return info
        if not isinstance(self.link, Configurable):  # a robot built with its mode (SimRobot)
            return info
        try:
            return self.link.configure(obs_mode=contract.obs_mode)
        except LinkError as exc:
            raise DeployError(
                EXIT_HANDSHAKE,
                f"handshake failed: the firmware refused the policy's observation mode: {exc}",
                "handshake",
            ) from exc

    def _check_calibration(self) -> None:
        """Step 4: the firmware must hold the robot's calibration file's servo table, or get
        it uploaded (--upload-calibration; disarmed, before anything arms)."""
        opt = self.opt
        if opt.calibration is None:
            return
        if self.health is None or not isinstance(self.link, FirmwareCalibration):
            raise DeployError(
                EXIT_USAGE,
                "a calibration file applies to a robot's firmware "
                f"(a link robot), not to {self.link.info.backend}",
                "usage",
            )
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
                self.say(
                    f"deploy: uploading the calibration of {source} (servo table, and "
                    "its IMU and feet parts when it has them)"
                )
                digest = upload(self.link, cal, source)
                uploaded = True
        except CalibrationMismatch as exc:
            raise DeployError(
                EXIT_CONTRACT, f"refused before arming: {exc}", "calibration mismatch"
            ) from exc
        except CalibrationError as exc:
            raise DeployError(
                EXIT_USAGE, f"refused before arming: {exc}", "bad calibration"
            ) from exc
        # what the firmware reports for each table (None: it takes no such table); "hash" is
        # the servo table's, as before
        link = self.link
        hashes = {
            "servo_hash": str(link.info.calibration_hash),
            "imu_hash": (
                f"{int(link.imu_calibration().imu_calibration_hash):08x}"
                if takes_imu(link)
                else None
            ),
            "feet_hash": (
                f"{int(link.foot_calibration().foot_calibration_hash):08x}"
                if takes_feet(link)
                else None
            ),
        }
        self.report.calibration = {"file": source, "hash": digest, "uploaded": uploaded, **hashes}
        self.report.robot = dataclasses.asdict(link.info)  # the hash after an upload
        self.say(
            f"deploy: calibration of {source} "
            f"{'uploaded' if uploaded else 'matches the firmware'} (servo "
            f"{hashes['servo_hash']}, imu {hashes['imu_hash'] or '-'}, feet "
            f"{hashes['feet_hash'] or '-'})"
        )

    def _check_estimator(self) -> None:
        """Step 4: the robot's estimator must hold its twin profile's leg table and servo
        model (--twin), or get them uploaded (--upload-calibration; disarmed, before anything
        arms), as the servo table of a calibration file. One refusal names all that differs."""
        from rat_hil.protocol import leg_table_hash, servo_model_hash

        opt = self.opt
        legs, servo = self._leg_table_pair(), self._servo_model_pair()
        legs_differ = legs is not None and legs[0] != legs[1]
        servo_differ = servo is not None and servo_model_hash(*servo[0]) != servo_model_hash(
            *servo[1]
        )
        differs = []
        if legs is not None and legs_differ:
            source = opt.leg_table_source or "the twin profile"
            differs.append(f"leg table hashes to {legs[0]:08x}, {source}'s to {legs[1]:08x}")
        if servo is not None and servo_differ:
            source = opt.servo_model_source or "the twin profile"
            differs.append(f"servo model differs from {source}: {_model_diff(servo[0], servo[1])}")
        if differs and (not opt.upload_calibration or opt.dry_run):  # a dry run changes nothing
            raise DeployError(
                EXIT_CONTRACT,
                f"refused before arming: the robot's estimator {', and its '.join(differs)}; "
                f"upload {'them' if len(differs) > 1 else 'it'} (rat-hil deploy ... --twin "
                f"{opt.twin or self.link.info.robot_id} --upload-calibration), or check that "
                "this is the robot you meant",
                "leg table mismatch" if legs_differ else "servo model mismatch",
            )
        link: Any = self.link
        if legs is not None:
            source = opt.leg_table_source or "the twin profile"
            got = legs[0]
            if legs_differ:
                self.say(f"deploy: uploading the estimator leg table of {source}")
                got = leg_table_hash(link.set_leg_table(opt.leg_table))
            self.report.leg_table = {
                "source": source,
                "hash": f"{got:08x}",
                "uploaded": legs_differ,
            }
            self.say(
                f"deploy: estimator leg table of {source} "
                f"{'uploaded' if legs_differ else 'matches the firmware'} ({got:08x})"
            )
        if servo is not None:
            source = opt.servo_model_source or "the twin profile"
            model = servo[0]
            if servo_differ:
                self.say(f"deploy: uploading the estimator servo model of {source}")
                model = link.set_servo_model(servo[1])
            h = servo_model_hash(*model)
            self.report.servo_model = {
                "source": source,
                "hash": f"{h:08x}",
                "uploaded": servo_differ,
                "speed_rad_s": model[0],
                "joint_tau_s": model[1],
                "latency_ticks": model[2],
            }
            self.say(
                f"deploy: estimator servo model of {source} "
                f"{'uploaded' if servo_differ else 'matches the firmware'} "
                f"({_model_text(model)}, {h:08x})"
            )

    def _leg_table_pair(self) -> tuple[int, int] | None:
        """(the firmware's leg table hash, the profile's), after the refusals that no upload
        mends (not a link robot, no RAT_CAP_EST_LEGS, another robot's profile); None without
        --twin."""
        from rat_hil.protocol import leg_table_hash

        opt = self.opt
        if opt.leg_table is None:
            return None
        source = opt.leg_table_source or "the twin profile"
        link = self._estimator_part(EstimatorLegTable, "est_legs", "leg table", source)
        robot = int(link.info.robot_id, 16)
        if opt.leg_table_robot_id is not None and int(opt.leg_table_robot_id, 16) != robot:
            raise DeployError(
                EXIT_CONTRACT,
                f"refused before arming: {source} is robot {opt.leg_table_robot_id}'s, this is "
                f"robot {link.info.robot_id}: give this robot's profile (--twin "
                f"{link.info.robot_id})",
                "leg table mismatch",
            )
        return leg_table_hash(link.leg_table()), leg_table_hash(opt.leg_table)

    def _servo_model_pair(self) -> tuple[ServoModel, ServoModel] | None:
        """(the firmware's servo model, the profile's as float32), after the refusals that no
        upload mends (not a link robot, no RAT_CAP_EST_SERVO); None without --twin."""
        opt = self.opt
        if opt.servo_model is None:
            return None
        source = opt.servo_model_source or "the twin profile"
        link = self._estimator_part(EstimatorServoModel, "est_servo", "servo model", source)
        return link.servo_model(), _f32_model(opt.servo_model)

    def _estimator_part(self, part: type, capability: str, what: str, source: str) -> Any:
        """The link robot as `part` (EstimatorLegTable, EstimatorServoModel), refused before
        arming when it is not one or its firmware lacks RAT_CAP_<capability>."""
        link = self.link
        if not isinstance(link, part):
            raise DeployError(
                EXIT_USAGE,
                f"a twin profile's {what} ({source}) applies to a robot's firmware "
                f"(a link robot), not to {link.info.backend}",
                "usage",
            )
        if capability not in link.info.capabilities:
            raise DeployError(
                EXIT_CONTRACT,
                f"refused before arming: the firmware on {self.opt.port} takes no estimator "
                f"{what} (no RAT_CAP_{capability.upper()}), so it cannot use {source}'s: "
                "update it",
                f"{what} mismatch",
            )
        return link

    def _on_firmware_text(self, text: str) -> None:
        self.event("firmware_text", text)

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

        # the firmware's table; none in the twin
        if isinstance(self.link, FirmwareCalibration):
            table = self.link.calibration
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


def _f32_model(model: ServoModel) -> ServoModel:
    """A servo model as the firmware holds it (float32 speed and lag)."""
    import numpy as np

    return (float(np.float32(model[0])), float(np.float32(model[1])), int(model[2]))


def _model_text(m: ServoModel) -> str:
    return f"slew {m[0]:.4g} rad/s, joint lag {1e3 * m[1]:.4g} ms, latency {m[2]} ticks"


def _model_diff(got: ServoModel, want: ServoModel) -> str:
    """What differs, robot -> profile: 'latency 0 -> 1 ticks, slew 10.47 -> 8.727 rad/s'."""
    parts = [
        f"{name} {a:.4g} -> {b:.4g} {unit}"
        for name, a, b, unit in (
            ("latency", got[2], want[2], "ticks"),
            ("slew", got[0], want[0], "rad/s"),
            ("joint lag", 1e3 * got[1], 1e3 * want[1], "ms"),
        )
        if a != b
    ]
    return ", ".join(parts)
