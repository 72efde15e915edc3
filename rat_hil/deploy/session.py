"""`rat-hil deploy`: run an ONNX policy on the robot (or the SITL) over the link, safely.

The sequence (DeploySession.run, docs/deploy.md):

 1. load the policy file (shape, contract readable) and the
    calibration file (--calibration PATH: corrupt, outdated)    -> exit 2 on bad input
 2. open the port (missing / permission / busy explained)       -> exit 3
 3. handshake and version check (Robot.connect)                 -> exit 4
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
Where each cluster's action comes from is the session's pilot (rat_hil.deploy.pilot): the host
policy through the safety filter (HostPilot, deploy) or the firmware's on-board policy
(OnboardPilot, rat_hil.deploy.supervise); everything else above is the same session.
Runtime code: no torch, no gymnasium (the state and reward come from rat_hil.robot.episode).
"""

from __future__ import annotations

import json
import os
import signal
import time
import traceback
from collections.abc import Callable
from types import FrameType

from rat_hil.core.exits import (
    EXIT_ERROR,
    EXIT_HANDSHAKE,
    EXIT_INTERRUPTED,
    EXIT_LINK_LOST,
    EXIT_OK,
    DeployError,
)
from rat_hil.deploy.checks import PreArmChecks, usb_latency_advice  # noqa: F401
from rat_hil.deploy.control import DeployReport, _ImmediateDisarm
from rat_hil.deploy.loop import ControlLoop
from rat_hil.deploy.options import CALIBRATION_AUTO, DeployOptions  # noqa: F401
from rat_hil.deploy.pilot import WARM_UP_INFERENCES, HostPilot, Pilot  # noqa: F401 - re-exported
from rat_hil.deploy.shutdown import Shutdown
from rat_hil.deploy.state import rep_reason  # noqa: F401 - re-exported
from rat_hil.robot.base import Robot
from rat_hil.robot.capabilities import (
    FirmwareRefused,
    LinkError,
)
from rat_hil.robot.factory import DEFAULT_BAUD  # noqa: F401 - re-exported
from rat_hil.robot.ports import (  # noqa: F401 - port_error, dead_link_error re-exported
    dead_link_error,
    open_robot,
    port_error,
)


# ---- the session ---------------------------------------------------------------------------
class DeploySession(PreArmChecks, ControlLoop, Shutdown):
    """One deployment: run() goes through the whole sequence and returns the report.

    robot: run on this Robot instead of opening options.port (e.g. a SimRobot, in-process:
    the same checks, soft start, control loop, safety filter, stops, exit ramp and report).
    What only a link has (health counters, the emergency disarm) is used where the robot has
    it (rat_hil.robot.base.link_health). pilot: the source of the actions (rat_hil.deploy.pilot;
    default HostPilot, the policy of options.policy).

    The parts, one file each (rat_hil/deploy/): state (shared), checks (steps 1-4),
    loop (5-6), shutdown (7).
    """

    # -- public -------------------------------------------------------------------------------
    def run(self) -> DeployReport:
        rep = self.report
        self._install_signals()
        try:
            self.pilot.load_file(self)  # step 1: the policy file
            self._load_calibration_file()
            if self._given is None:
                self._open_robot()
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
            self._finish(
                EXIT_INTERRUPTED, "immediate_disarm", "second Ctrl-C: disarmed at once, no ramp"
            )
        except FirmwareRefused as exc:
            self._finish(EXIT_HANDSHAKE, "firmware refused", str(exc))
        except LinkError as exc:
            wd = self.health.watchdog_ticks if self.health is not None else 0
            tail = (
                f"; the firmware's watchdog disarms after {wd} ticks without the host" if wd else ""
            )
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

    def _check_interrupt_before_arming(self) -> None:
        if self._signal:
            raise DeployError(
                self._interrupt_code(), "interrupted before arming; nothing moved", "interrupted"
            )


def deploy(
    options: DeployOptions,
    say: Callable[[str], None] | None = None,
    robot: Robot | None = None,
    pilot: Pilot | None = None,
) -> DeployReport:
    """Run one deployment; the report's exit_code is the process exit code. robot: run on
    it instead of opening options.port; pilot: where the actions come from (default the host
    policy of options.policy: HostPilot; rat_hil.deploy.pilot)."""
    return DeploySession(options, say, robot, pilot).run()


def report_json(report: DeployReport) -> str:
    return json.dumps(report.as_dict(), indent=2)
