"""Observation mode "estimated": one estimator on every path, heading zeroed at the start, no
truth in the state, and deploy's refusal of policies whose sources a robot lacks.

- SimRobot (the C estimator through ctypes) and LinkRobot over the SITL (the estimator inside
  the firmware) give the same cluster states for the same seed and actions;
- the estimated attitude does not depend on the heading the robot starts with (the twin's
  true quaternion does);
- the state's velocity is the estimate, the learner's reward the twin's truth;
- a privileged policy is refused on a link robot that is not the SITL, before arming.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import mujoco
import numpy as np
import pytest
from sitl_parity import sim_robot_with_servo_chain

from rat_hil.core.cluster import ClusterState
from rat_hil.core.config import TimingConfig
from rat_hil.core.contract import (
    ContractMismatch,
    PolicyContract,
    check_policy_contract,
    default_obs_sources,
    reward_constants,
)
from rat_hil.robot.base import RobotInfo
from rat_hil.robot.link import LinkRobot
from rat_hil.robot.sim import SimRobot
from rat_hil.sim.env import OBS_LAYOUT, RatEnv
from rat_hil.sim.sitl import SitlProcess

pytestmark = pytest.mark.timeout(180)

EST = TimingConfig(obs_mode="estimated")
#: SimRobot vs SITL: the same float32 estimator on the same float64 physics and the same
#: (rate-limited) servo commands: bit for bit
PARITY_ATOL = 0.0


@pytest.fixture(scope="module")
def sitl() -> Iterator[SitlProcess]:
    with SitlProcess("plane") as proc:
        yield proc


def actions(seed: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, (n, 8)).astype(np.float32).astype(np.float64)


def assert_same_estimates(pairs: list[tuple[ClusterState, ClusterState]], label: str = "") -> float:
    """Each (SimRobot, SITL) cluster state pair's estimated vel, gyro and quat agree within
    PARITY_ATOL; the largest difference."""
    worst = 0.0
    for k, (s, c) in enumerate(pairs):
        for name in ("vel", "gyro", "quat"):
            np.testing.assert_allclose(
                getattr(s, name),
                getattr(c, name),
                rtol=0,
                atol=PARITY_ATOL,
                err_msg=f"{label}cluster {k} {name}",
            )
            worst = max(worst, float(np.abs(getattr(s, name) - getattr(c, name)).max()))
    return worst


def test_simrobot_and_sitl_estimate_the_same_cluster_states(sitl: SitlProcess) -> None:
    seq = actions(3, 120)
    for seed in (7, 8):
        sim = sim_robot_with_servo_chain("plane", obs_mode="estimated")
        with LinkRobot(sitl.path, obs_mode="estimated") as link:
            assert link.info.obs_mode == "estimated" and "estimator" in link.info.capabilities
            pairs = [(sim.reset(seed=seed), link.reset(seed=seed))]
            pairs += [(sim.step(a), link.step(a)) for a in seq]
        worst = assert_same_estimates(pairs, f"seed {seed} ")
        assert all(np.array_equal(s.contact, c.contact) for s, c in pairs)
        # the estimate is not the truth the twin knows (noise, bias, model error)
        assert not np.allclose(pairs[-1][0].vel, pairs[-1][0].truth["vel"], atol=1e-3)
        print(f"seed {seed}: {len(pairs)} clusters, worst |sim - sitl| = {worst:g}")


def test_a_servo_model_is_the_same_on_both_paths() -> None:
    """The robot's servo model set in the firmware (rat-hil sitl --est-servo-latency, as a port
    sets it) and in SimRobot (estimator_params) gives the same estimated cluster states."""
    from dataclasses import replace

    from rat_hil.estimation.params import DEFAULT_PARAMS

    late = replace(DEFAULT_PARAMS, servo_latency_ticks=1)
    seq = actions(4, 40)
    with SitlProcess("plane", "--est-servo-latency", "1") as proc:
        sim = sim_robot_with_servo_chain("plane", obs_mode="estimated", estimator_params=late)
        default = sim_robot_with_servo_chain("plane", obs_mode="estimated")
        with LinkRobot(proc.path, obs_mode="estimated") as link:
            pairs = [(sim.reset(seed=5), link.reset(seed=5), default.reset(seed=5))]
            pairs += [(sim.step(a), link.step(a), default.step(a)) for a in seq]
    assert_same_estimates([(s, c) for s, c, _ in pairs])
    assert max(float(np.abs(s.vel - d.vel).max()) for s, _, d in pairs) > 1e-3  # it is used


def _yawed(sim: SimRobot, yaw_deg: float) -> SimRobot:
    """SimRobot whose twin starts turned by yaw_deg about the vertical."""
    twin = sim.twin
    reset = twin.reset

    def turned_reset(seed: int | None = None, *, noise: float = 0.0) -> None:
        reset(seed, noise=noise)
        q = np.empty(4)
        mujoco.mju_axisAngle2Quat(q, np.array([0.0, 0.0, 1.0]), math.radians(yaw_deg))
        out = np.empty(4)
        mujoco.mju_mulQuat(out, q, twin.data.qpos[3:7].copy())
        twin.data.qpos[3:7] = out
        mujoco.mj_forward(twin.model, twin.data)

    twin.reset = turned_reset  # type: ignore[method-assign]
    return sim


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_heading_is_zeroed_at_the_start(seed: int) -> None:
    seq = actions(10 + seed, 30)
    runs = {}
    for yaw in (0.0, 45.0):
        sim = _yawed(SimRobot("plane", EST), yaw)
        states = [sim.reset(seed=seed)] + [sim.step(a) for a in seq]
        runs[yaw] = states
    for a, b in zip(runs[0.0], runs[45.0], strict=True):
        # the estimated attitude: yaw relative to the start, the same for both headings
        np.testing.assert_allclose(a.quat, b.quat, atol=2e-3)
        np.testing.assert_allclose(a.vel, b.vel, atol=2e-3)
    # the twin's true attitude differs by the 45 deg turn
    tq0, tq45 = runs[0.0][0].truth["quat"], runs[45.0][0].truth["quat"]
    yaw = lambda q: math.degrees(2 * math.atan2(q[3], q[0]))  # noqa: E731
    assert abs(yaw(tq45) - yaw(tq0) - 45.0) < 1.0
    assert abs(yaw(runs[45.0][0].quat)) < 0.5


def test_env_state_is_the_estimate_reward_is_the_truth() -> None:
    env = RatEnv("plane", obs_mode="estimated")
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    diffs = []
    for _ in range(40):
        obs, reward, term, trunc, info = env.step(rng.uniform(-1, 1, 8))
        assert info["reward_source"] == "truth"
        # the observed velocity is the cluster's estimate, not the velocimeter's mean
        est = env.robot.ticks()[-1]
        assert np.all(np.isfinite(est.vel))
        diffs.append(abs(float(obs[8]) - reward))
        if term or trunc:
            break
    assert obs.shape == (23,) and np.all(np.isfinite(obs))
    assert max(diffs) > 0.0  # the state's reward entry is the estimate's, not the learner's
    env.close()


def test_the_simulated_robot_takes_its_servo_model() -> None:
    """estimator_params reaches the SimRobot's C estimator: one tick of command latency
    changes the estimated velocity, not the twin's truth; a robot passed in is refused it."""
    from dataclasses import replace

    from rat_hil.estimation.params import DEFAULT_PARAMS

    late = replace(DEFAULT_PARAMS, servo_latency_ticks=1)
    runs = {}
    for name, params in (("default", None), ("late", late)):
        env = RatEnv("plane", obs_mode="estimated", estimator_params=params)
        env.reset(seed=3)
        vel = np.array([env.step(a)[0][9:12] for a in actions(3, 20)])  # the state's vel
        runs[name] = (vel, env.robot.twin.trunk_position())
        env.close()
    assert np.abs(runs["default"][0] - runs["late"][0]).max() > 1e-3
    np.testing.assert_array_equal(runs["default"][1], runs["late"][1])  # the same physics
    with pytest.raises(ValueError, match="brings its own estimator"):
        RatEnv("plane", robot=SimRobot("plane", EST), estimator_params=late)


def test_default_observation_is_unchanged() -> None:
    """The paper's mode still observes the twin's exact sensors (no IMU model, no estimator)."""
    sim = SimRobot("plane")
    assert sim.twin.imu is None and sim._estimator is None
    state = sim.reset(seed=0)
    s = sim.twin.read_sample()
    assert s.imu_acc is None
    assert "vel" not in state.truth


def _contract(obs_mode: str) -> PolicyContract:
    return PolicyContract(
        obs_layout=OBS_LAYOUT,
        n_step=5,
        obs_mode=obs_mode,
        tick_hz=60.0,
        reward=reward_constants(),
        obs_sources=default_obs_sources(obs_mode),
    )


def _robot(obs_mode: str, *caps: str) -> RobotInfo:
    return RobotInfo(
        backend="link",
        n_servos=8,
        tick_hz=60.0,
        n_step=5,
        obs_mode=obs_mode,
        version="ratfw/0.1.0",
        capabilities=frozenset(caps),
    )


def test_contract_sources_on_each_kind_of_robot() -> None:
    privileged, estimated = _contract("mean"), _contract("estimated")
    with pytest.raises(ContractMismatch, match="obs_sources: the policy observes .*velocimeter"):
        check_policy_contract(privileged, _robot("mean"))  # a robot: no velocimeter
    check_policy_contract(privileged, _robot("mean", "sitl"))  # the SITL feeds the twin's
    check_policy_contract(estimated, _robot("estimated", "estimator"))
    with pytest.raises(ContractMismatch, match="RAT_CAP_ESTIMATOR"):
        check_policy_contract(estimated, _robot("estimated"))
    # a contract without obs_sources (the shipped policies) is read as privileged
    old = PolicyContract(obs_layout=OBS_LAYOUT, n_step=5, obs_mode="mean", tick_hz=60.0)
    assert old.sources()["vel"] == "twin:velocimeter"
    with pytest.raises(ContractMismatch, match="--obs-mode estimated"):
        check_policy_contract(old, _robot("mean", "estimator"))
    sim = SimRobot("plane", EST).info
    check_policy_contract(estimated, sim)


def test_deploy_refuses_a_privileged_policy_on_a_robot_before_arming() -> None:
    """Deploy on a link robot that is not the SITL: the shipped (privileged) plane policy is
    refused at the contract check (exit 5); the firmware is never armed."""
    import threading
    from pathlib import Path

    from rat_hil.deploy.session import DeployOptions, deploy
    from rat_hil.native.firmware import Firmware
    from rat_hil.policies import shipped_policy
    from rat_hil.sim.sitl import Sitl, SitlOptions

    sitl = Sitl(SitlOptions(terrain="plane", truth=False))
    # what a board's firmware announces: the core's capabilities only (no RAT_CAP_SITL)
    sitl.fw = Firmware(tick_hz=60.0, lockstep=1, port_caps=0)
    path = sitl.open_pty()
    thread = threading.Thread(target=sitl.run, daemon=True)
    thread.start()
    try:
        policy = shipped_policy("plane")
        assert policy is not None
        report = deploy(DeployOptions(policy=Path(policy), port=path, clusters=5, lockstep=True))
    finally:
        sitl.stop()
        thread.join(5)
        sitl.close()
    assert report.exit_code == 5, report.message
    assert "velocimeter" in report.message and "--obs-mode estimated" in report.message
    assert not report.armed and sitl.episodes == 0  # never armed
