"""What a deployment is asked to do (`rat-hil deploy`'s options: docs/deploy.md)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rat_hil.robot.factory import DEFAULT_BAUD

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
    #: the leg table the robot's on-board estimator must hold, (4, 3, 10) (`--twin`: its twin
    #: profile's, rat_hil.sim.profile.TwinProfile.leg_table); refused before arming if the
    #: firmware's hash differs, uploaded (RAT_EST_LEGS_SET) with upload_calibration
    leg_table: Any = None
    #: where it is from (the profile's name), and that profile's robot (another's is refused)
    leg_table_source: str = ""
    leg_table_robot_id: str | None = None
    #: the servo model the robot's on-board estimator must hold, (speed rad/s, joint lag s,
    #: latency ticks) (`--twin`: TwinProfile.servo_model); refused before arming if the
    #: firmware's hash differs, uploaded (RAT_EST_SERVO_SET) with upload_calibration
    servo_model: tuple[float, float, int] | None = None
    servo_model_source: str = ""
    #: what --twin named (the refusal's fix repeats it)
    twin: str | None = None
    max_delta_per_tick: float | None = None
    tilt_limit_deg: float | None = None
    servo_limit: tuple[float, float] | None = None
    deadline_ms: float | None = None
    progress_s: float = 2.0  # a status line to `say` every this many seconds (0: never)
    #: clear a FAULT found at the handshake (in our session) instead of refusing; reported
    clear_fault: bool = False
