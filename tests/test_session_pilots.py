"""Supervise (an on-board policy) is a mode of the one control session, in-process.

OnboardSim is the twin (SimRobot) with an "on-board" policy of its own: the open-loop trot
computed inside the robot, reported with autonomous mode's API (enter_autonomous, supervise,
leave_autonomous; LinkRobot's). The session (rat_hil.deploy.session.DeploySession with
rat_hil.deploy.pilot.OnboardPilot) must run it through the same phases as a host policy: soft start,
the tilt stop, the exit ramp from the last on-board action to rest (through step(), after
leaving autonomous mode), and the same report.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rat_hil.core.exits import EXIT_CONTRACT, EXIT_OK, EXIT_SAFETY
from rat_hil.deploy.pilot import OnboardPilot
from rat_hil.deploy.safety import REST_POSE, SafetyConfig
from rat_hil.deploy.session import DeployOptions, deploy
from rat_hil.policy.runtime import GaitController
from rat_hil.protocol import AUTO_FALLEN
from rat_hil.robot.base import RobotInfo
from rat_hil.robot.link import OnboardStep
from rat_hil.robot.sim import SimRobot

pytestmark = pytest.mark.timeout(300)


class OnboardSim(SimRobot):
    """The twin with a policy that runs inside the robot (the trot), as a firmware's would."""

    def __init__(self, *, fall_at: int | None = None, **kw: object) -> None:
        super().__init__("plane", **kw)  # type: ignore[arg-type]
        self.autonomous = False
        self.policy_id = ""  # no policy file's id (rat_hil.robot.capabilities.Autonomous)
        self.fall_at = fall_at  # report AUTO_FALLEN (and disarm) at this on-board step
        self.disarmed = False
        self.gait = GaitController(self.info.n_step / self.info.tick_hz)
        self.onboard: list[np.ndarray] = []  # the actions the robot's own policy chose
        self.host: list[np.ndarray] = []  # the actions the host sent (step)
        self._next = np.zeros(8)

    @property
    def info(self) -> RobotInfo:
        return dataclasses.replace(super().info, capabilities=frozenset({"policy"}))

    def step(self, action: np.ndarray):  # type: ignore[no-untyped-def]
        if self.autonomous or self.disarmed:
            raise RuntimeError("host action while the on-board policy drives (or disarmed)")
        self.host.append(np.asarray(action, np.float64).copy())
        return super().step(action)

    def enter_autonomous(self) -> None:
        self.autonomous = True
        self.gait.reset()
        self._next = np.zeros(8)  # the reset cluster holds neutral, as the firmware's

    def supervise(self) -> OnboardStep:
        assert self.autonomous and not self.disarmed
        cluster = SimRobot.step(self, self._next)
        n = len(self.onboard) + 1
        flags = 0
        if self.fall_at is not None and n >= self.fall_at:
            flags = AUTO_FALLEN
            self.autonomous, self.disarmed = False, True  # the firmware disarms itself
        self._next = np.asarray(self.gait.act(np.zeros(23, np.float32)), np.float64)
        self.onboard.append(self._next.copy())
        return OnboardStep(
            cluster=cluster,
            state=np.zeros(23, np.float32),
            action=self._next.astype(np.float32),
            flags=flags,
            steps=n,
        )

    def leave_autonomous(self) -> None:
        self.autonomous = False


def options(**kw: object) -> DeployOptions:
    base: dict[str, object] = {
        "policy": None,
        "port": "sim:plane",
        "progress_s": 0.0,
        "engage_s": 0.0,
    }
    base.update(kw)
    return DeployOptions(**base)  # type: ignore[arg-type]


def quiet(_: str) -> None:
    pass


def test_onboard_mode_runs_the_sessions_phases_and_report() -> None:
    robot = OnboardSim()
    rep = deploy(
        options(clusters=30, settle_clusters=4, ramp_clusters=6),
        say=quiet,
        robot=robot,
        pilot=OnboardPilot(),
    )
    assert rep.exit_code == EXIT_OK and rep.termination == "clusters", rep.message
    assert rep.soft_start_clusters == 4 and rep.clusters == 30 and len(robot.onboard) == 30
    # the host sent only the soft start's neutral clusters and the exit ramp
    assert len(robot.host) == 3 + rep.ramp_clusters and rep.ramp_clusters >= 6
    assert all(not a.any() for a in robot.host[:3])
    ramp = robot.host[3:]
    step = SafetyConfig.for_timing(5, 60.0).max_delta_per_cluster
    # the ramp starts from the last on-board action (the one the robot held) and ends at rest
    assert np.abs(ramp[0] - robot.onboard[-1]).max() <= step + 1e-9
    np.testing.assert_allclose(ramp[-1], REST_POSE, atol=1e-9)
    assert rep.onboard["auto_flags"] == {"fallen": 0, "trapped": 0, "nan_action": 0}
    assert rep.onboard["onboard_vs_onnxruntime"] is None  # no policy file: no shadow
    assert rep.forward_distance_m is not None and robot._closed
    # the same report as a host policy's run through the session
    host = deploy(
        options(gait=True, clusters=30, settle_clusters=4, ramp_clusters=6),
        say=quiet,
        robot=SimRobot("plane"),
    )
    assert host.exit_code == EXIT_OK, host.message
    assert rep.as_dict().keys() == host.as_dict().keys()
    assert rep.timing.keys() == host.timing.keys()
    for kind in ("arming", "armed", "exit_ramp", "disarmed"):
        assert rep.events.get(kind) == host.events.get(kind) == 1, (rep.events, host.events)
    assert rep.soft_start_clusters == host.soft_start_clusters


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tilt_stop_in_onboard_mode_leaves_autonomous_and_ramps(seed: int) -> None:
    # a tilt limit far below what the trot tilts: the session's stop must come, early, and
    # the host must take the actions back to ramp to rest; start poses differ per seed
    robot = OnboardSim(reset_noise=0.02 * (seed + 1))
    rep = deploy(
        options(clusters=300, tilt_limit_deg=0.2, settle_clusters=2, seed=seed),
        say=quiet,
        robot=robot,
        pilot=OnboardPilot(),
    )
    assert rep.exit_code == EXIT_SAFETY and rep.termination == "fall", rep.message
    assert "tilt" in rep.message and 0 < rep.clusters < 300
    assert not robot.autonomous and rep.ramp_clusters >= 1
    assert len(robot.host) == 1 + rep.ramp_clusters  # soft start, then only the ramp
    np.testing.assert_allclose(robot.host[-1], REST_POSE, atol=1e-9)


def test_the_robot_disarming_itself_stops_without_a_ramp() -> None:
    robot = OnboardSim(fall_at=5)
    rep = deploy(
        options(clusters=50, settle_clusters=2), say=quiet, robot=robot, pilot=OnboardPilot()
    )
    assert rep.exit_code == EXIT_SAFETY and rep.termination == "fallen", rep.message
    assert rep.clusters == 5 and rep.ramp_clusters == 0 and len(robot.host) == 1
    assert rep.onboard["auto_flags"]["fallen"] == 1


def test_a_robot_without_an_onboard_policy_is_refused_before_arming() -> None:
    robot = SimRobot("plane")
    rep = deploy(options(clusters=5), say=quiet, robot=robot, pilot=OnboardPilot())
    assert rep.exit_code == EXIT_CONTRACT and not rep.armed, rep.message
    assert "no on-board policy" in rep.message and robot._closed


def test_rat_hil_run_on_a_link_robot_runs_the_session() -> None:
    """`rat-hil run --backend link`: each episode is one session run (soft start, loop, exit
    ramp, disarm) on the SITL; the summary is run's."""
    import json
    import subprocess
    import sys

    from rat_hil.sim.sitl import SitlProcess

    with SitlProcess("plane") as sitl:
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "rat_hil.cli.main",
                "run",
                "--backend",
                "link",
                "--port",
                sitl.path,
                "--gait",
                "--lockstep",
                "--episodes",
                "2",
                "--episode-ticks",
                "60",
                "--json",
            ],
            capture_output=True,
            text=True,
            timeout=180,
        )
        assert proc.returncode == 0, proc.stderr
        armed = [e for e in sitl.events if e["event"] == "state" and e["state"] == "ARMED"]
        disarmed = [e for e in sitl.events if e["event"] == "state" and e["state"] == "DISARMED"]
    report = json.loads(proc.stdout)
    assert report["backend"] == "link" and len(report["episodes"]) == 2
    for k, ep in enumerate(report["episodes"]):
        assert ep["seed"] == k and ep["clusters"] == 12 and ep["termination"] == "time_limit"
        assert np.isfinite(ep["forward_distance_m"]) and ep["episode_reward"] != 0.0
    assert len(armed) == 2 and len(disarmed) >= 2  # one armed session per episode
