"""Twin traces for the estimator: what a robot measures per tick, next to the twin's truth.

The twin (with the IMU model) is driven cluster by cluster, either by a scene's shipped
policy on the paper's privileged observation (so that it walks as trained) or by the open-loop
trot with per-cluster noise; every tick records the IMU driver sample, the contacts, the servo
angles the firmware would command (its servo map of the action), the servo set points, the
foot tips in the trunk frame, and the true trunk-frame velocity, gyro and attitude. Episodes
restart after `episode_ticks` or a fall. Used by fit_legs, the parity test and the bench.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from rat_hil.core.config import DEFAULT_EPISODE_TICKS, N_SERVOS

if TYPE_CHECKING:
    from mujoco_twin.params import TwinParams


@dataclass
class Trace:
    scene: str
    driver: str
    acc: np.ndarray  # (T, 3) IMU driver sample, m/s^2
    gyro: np.ndarray  # (T, 3) rad/s
    contact: np.ndarray  # (T, 4) bool
    angles: np.ndarray  # (T, 8) float32, the firmware's commanded servo angles
    setpoints: np.ndarray  # (T, 8) the twin's slewed servo set points
    feet: np.ndarray  # (T, 4, 3) foot tips in the trunk frame
    vel: np.ndarray  # (T, 3) true trunk-frame velocity
    true_gyro: np.ndarray  # (T, 3)
    quat: np.ndarray  # (T, 4) true attitude
    episode_start: np.ndarray  # (T,) bool: the estimator resets before this tick
    x: np.ndarray  # (T,) trunk x (progress)

    @property
    def ticks(self) -> int:
        return int(self.acc.shape[0])


def record(
    scene: str,
    ticks: int,
    seed: int,
    driver: str = "policy",
    episode_ticks: int = DEFAULT_EPISODE_TICKS,
    reset_noise: float = 0.02,
    params: TwinParams | None = None,
) -> Trace:
    """`params`: the twin's physical parameters (mujoco_twin.params; None: legacy)."""
    import mujoco_twin
    from rat_hil.core.cluster import TimeCluster
    from rat_hil.core.config import RewardConfig, TimingConfig
    from rat_hil.core.reward import Reward
    from rat_hil.core.state import make_state
    from rat_hil.policies import shipped_policy
    from rat_hil.policy.gait import TrotGait
    from rat_hil.policy.runtime import OnnxPolicy
    from rat_hil.robot.sim import ACTION_TO_RAD, firmware_angles

    if driver not in ("policy", "gait"):
        raise ValueError(f"driver must be 'policy' or 'gait', got {driver!r}")
    rng = np.random.default_rng(seed)
    twin = mujoco_twin.Twin(scene, imu=mujoco_twin.ImuSpec(), params=params)
    path = shipped_policy(scene) if driver == "policy" else None
    policy = OnnxPolicy(path) if path is not None else None
    gait = TrotGait()
    timing = TimingConfig()
    reward = Reward(RewardConfig(), timing)
    cluster = TimeCluster()
    d = twin.data
    imu = twin.model.site("imu").id
    tips = twin._tips
    keys = (
        "acc",
        "gyro",
        "contact",
        "angles",
        "setpoints",
        "feet",
        "vel",
        "true_gyro",
        "quat",
        "episode_start",
        "x",
    )
    out: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    tick = 0
    episode_tick = 0
    obs: np.ndarray | None = None
    prev = np.zeros(N_SERVOS)
    start = True
    while tick < ticks:
        if start:
            twin.reset(seed=int(rng.integers(1 << 30)), noise=reset_noise)
            cluster.reset()
            prev, obs, episode_tick = np.zeros(N_SERVOS), None, 0
        if obs is None:
            action = np.zeros(N_SERVOS)  # every episode starts with the neutral reset cluster
        elif policy is not None:
            action = np.clip(policy.act(obs), -1, 1)
        else:
            t = episode_tick / timing.tick_hz
            action = np.clip(gait.at(t) + rng.normal(0, 0.15, N_SERVOS), -1, 1)
        twin.set_servo_targets(action * ACTION_TO_RAD)
        angles = firmware_angles(action)
        for _ in range(timing.n_step):
            twin.step_tick()
            s = twin.read_sample()
            cluster.add(s)
            xmat = d.site_xmat[imu].reshape(3, 3)
            out["acc"].append(s.imu_acc)
            out["gyro"].append(s.imu_gyro)
            out["contact"].append(s.contact)
            out["angles"].append(angles)
            out["setpoints"].append(twin.servo_setpoints())
            out["feet"].append((d.geom_xpos[tips] - d.site_xpos[imu]) @ xmat)
            out["vel"].append(s.vel)
            out["true_gyro"].append(s.gyro)
            out["quat"].append(s.quat)
            out["episode_start"].append(np.array(start))
            out["x"].append(np.array(twin.trunk_position()[0]))
            start = False
            tick += 1
            episode_tick += 1
        state = cluster.close(tick)
        terms = reward(state, action, prev)
        obs = make_state(action, terms.total, state)
        prev = action
        start = terms.fallen or terms.trapped or episode_tick >= episode_ticks
        start = start or float(twin.trunk_position()[0]) >= twin.end_mark_x
    arrays = {k: np.array(v[:ticks]) for k, v in out.items()}
    return Trace(scene=scene, driver=driver, **arrays)
