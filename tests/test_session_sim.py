"""The deploy session over the Robot interface only, in-process on SimRobot.

The same session that drives a link robot (rat_hil/deploy/session.py) runs on the twin: checks,
soft start, the control loop through the safety filter, the tilt stop, the exit ramp and the
report. What only a link has (health counters, the emergency disarm) is absent, and the
session must not need it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rat_hil.core.exits import EXIT_OK, EXIT_SAFETY, EXIT_USAGE
from rat_hil.deploy.session import CALIBRATION_AUTO, DeployOptions, deploy
from rat_hil.robot.base import link_health
from rat_hil.robot.sim import SimRobot

pytestmark = pytest.mark.timeout(300)
POLICY = Path(__file__).resolve().parents[1] / "rat_hil" / "policies" / "plane.onnx"


class CountingSim(SimRobot):
    """SimRobot that counts what the session asked of it (the real twin underneath)."""

    def __init__(self) -> None:
        super().__init__("plane")
        self.resets = self.steps = 0
        self.actions: list[np.ndarray] = []

    def reset(self, seed: int | None = None):  # type: ignore[no-untyped-def]
        self.resets += 1
        return super().reset(seed)

    def step(self, action: np.ndarray):  # type: ignore[no-untyped-def]
        self.steps += 1
        self.actions.append(np.asarray(action, np.float64).copy())
        return super().step(action)


def options(**kw: object) -> DeployOptions:
    base: dict[str, object] = {"policy": None, "port": "sim:plane", "progress_s": 0.0}
    base.update(kw)
    return DeployOptions(**base)  # type: ignore[arg-type]


def test_a_sim_robot_has_no_link_health() -> None:
    robot = SimRobot("plane")
    assert link_health(robot) is None
    robot.close()


def test_policy_runs_on_the_twin_through_the_session() -> None:
    robot = CountingSim()
    rep = deploy(
        options(policy=POLICY, clusters=40, settle_s=0.25, ramp_s=0.25),
        say=lambda _: None,
        robot=robot,
    )
    assert rep.exit_code == EXIT_OK and rep.termination == "clusters", rep.message
    assert rep.armed and rep.clusters == 40 and rep.ramp_clusters >= 1
    # soft start: reset plus neutral clusters, settle_s of them, before the policy
    assert robot.resets == 1 and rep.soft_start_clusters >= 2
    neutral = robot.actions[: rep.soft_start_clusters - 1]
    assert all(np.array_equal(a, np.zeros(8)) for a in neutral)
    assert robot.steps == rep.soft_start_clusters - 1 + rep.clusters + rep.ramp_clusters
    # the exit ramp ends at the rest pose, and the safety filter limited every change
    from rat_hil.deploy.safety import REST_POSE

    np.testing.assert_allclose(robot.actions[-1], REST_POSE, atol=1e-9)
    assert rep.forward_distance_m is not None and rep.forward_distance_m > 0.0
    assert rep.firmware == {} and rep.timing["late_clusters"] == 0  # nothing link-only
    assert robot._closed  # the session closed it


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tilt_stop_on_the_twin_ramps_to_rest(seed: int) -> None:
    # a tilt limit far below what walking tilts (a few degrees): the stop must come, early,
    # and the session must still ramp to rest; the start pose noise differs per seed
    robot = SimRobot("plane", reset_noise=0.02 * (seed + 1))
    rep = deploy(
        options(gait=True, clusters=300, tilt_limit_deg=0.2, settle_s=0.1),
        say=lambda _: None,
        robot=robot,
    )
    assert rep.exit_code == EXIT_SAFETY and rep.termination == "fall", rep.message
    assert "tilt" in rep.message and rep.clusters < 300 and rep.ramp_clusters >= 1


def test_a_calibration_file_needs_a_link_robot() -> None:
    rep = deploy(
        options(gait=True, clusters=1, calibration=CALIBRATION_AUTO),
        say=lambda _: None,
        robot=SimRobot("plane"),
    )
    assert rep.exit_code == EXIT_USAGE and not rep.armed and "link robot" in rep.message


def test_a_given_link_robot_that_cannot_connect_is_a_handshake_error(tmp_path: Path) -> None:
    from rat_hil.core.exits import EXIT_HANDSHAKE
    from rat_hil.robot.link import LinkRobot

    robot = LinkRobot(str(tmp_path / "ttyUSB9"))
    rep = deploy(options(gait=True, clusters=1), say=lambda _: None, robot=robot)
    assert rep.exit_code == EXIT_HANDSHAKE and "no such port" in rep.message and not rep.armed
    assert robot._closed


def test_the_same_session_on_a_given_link_robot_uses_its_link_health() -> None:
    from rat_hil.robot.link import LinkRobot
    from rat_hil.sim.sitl import SitlProcess

    with SitlProcess("plane") as sitl:
        robot = LinkRobot(sitl.path)  # lockstep: the loaded test machine cannot miss a tick
        rep = deploy(
            options(gait=True, clusters=12, lockstep=True, port=sitl.path),
            say=lambda _: None,
            robot=robot,
        )
        assert rep.exit_code == EXIT_OK, rep.message
        assert link_health(robot) is robot and rep.clusters == 12 and rep.ramp_clusters >= 1
        # the firmware's counters over the run came through LinkHealth.request_status()
        assert rep.firmware["rx_frames"] > 12 and rep.firmware["watchdog_trips"] == 0
        sitl.wait_event(lambda e: e["event"] == "state" and e["state"] == "DISARMED", 5.0)


def test_deploy_has_no_episode_limit_and_runs_past_the_training_episode(tmp_path: Path) -> None:
    """The session's episode is "no episode limit" (ClusterEpisode episode_ticks=None): it
    runs past the training episode's E_ts (core.config.DEFAULT_EPISODE_TICKS) and stops
    where it is told; no logged cluster says time_limit (the one at E_ts would, with it)."""
    from rat_hil.core.config import TimingConfig
    from rat_hil.deploy.telemetry import read_log

    class StandingSim(CountingSim):
        """Holds the neutral pose whatever it is told: it neither reaches the course end nor
        falls, so only an episode limit could end its episode (and say so)."""

        def step(self, action: np.ndarray):  # type: ignore[no-untyped-def]
            return super().step(np.zeros_like(action))

    training_clusters = TimingConfig().episode_clusters
    assert training_clusters is not None
    clusters = training_clusters + 10
    robot = StandingSim()
    log = tmp_path / "run.mcap"
    rep = deploy(
        options(policy=POLICY, clusters=clusters, settle_s=0.25, ramp_s=0.25, log=log),
        say=lambda _: None,
        robot=robot,
    )
    assert rep.exit_code == EXIT_OK and rep.termination == "clusters", rep.message
    assert rep.clusters == clusters
    assert robot.steps == rep.soft_start_clusters - 1 + clusters + rep.ramp_clusters
    terminations = [m["termination"] for m in read_log(log)["/cluster"]]
    assert len(terminations) >= clusters
    assert set(terminations) == {""}, sorted(set(terminations))
