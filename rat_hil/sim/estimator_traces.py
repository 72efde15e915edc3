"""Twin traces for the estimator: what a robot measures per tick, next to the twin's truth.

The twin (with the IMU model) is driven cluster by cluster, either by a scene's shipped
policy on the paper's privileged observation (so that it walks as trained) or by the open-loop
trot with per-cluster noise; every tick records the IMU driver sample, the contacts, the servo
angles the firmware would command (its servo map of the action), the servo set points, the
foot tips in the trunk frame, and the true trunk-frame velocity, gyro and attitude. Episodes
restart after `episode_ticks` or a fall. Used by fit_legs, the parity test and the bench.

With `warmup_ticks`, every episode is preceded by that many ticks of the robot standing still
at its start pose (servos at neutral, the same IMU, its bias drawn once for the episode): what
an estimator that runs from power-up sees before the robot is armed (Trace.warmup marks them;
they count towards no metric).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from rat_hil.core.config import DEFAULT_EPISODE_TICKS, N_SERVOS

if TYPE_CHECKING:
    from mujoco_twin.params import TwinParams


#: a Trace's per-tick arrays (the recorder fills them, a slice keeps them)
_ARRAYS = (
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
    #: (T,) bool: a warm-up tick (standing before the episode; record(warmup_ticks=...))
    warmup: np.ndarray | None = None

    def episode_ticks(self) -> Trace:
        """The trace without its warm-up ticks (itself when it has none)."""
        if self.warmup is None or not self.warmup.any():
            return self
        keep = ~self.warmup
        fields = {k: getattr(self, k)[keep] for k in _ARRAYS}
        return Trace(scene=self.scene, driver=self.driver, warmup=None, **fields)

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
    warmup_ticks: int = 0,
) -> Trace:
    """`params`: the twin's physical parameters (mujoco_twin.params; None: legacy).
    `warmup_ticks` (a multiple of N_step): standing ticks before each episode, marked in
    Trace.warmup; `ticks` counts the episodes' ticks only."""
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
    if warmup_ticks % timing.n_step:
        raise ValueError(f"warmup_ticks must be a multiple of N_step {timing.n_step}")
    out: dict[str, list[np.ndarray]] = {k: [] for k in ("warmup", *_ARRAYS)}
    tick = 0
    episode_tick = 0
    obs: np.ndarray | None = None
    prev = np.zeros(N_SERVOS)
    start = need_reset = True
    warm = 0  # warm-up ticks left before the episode
    while tick < ticks:
        if need_reset:
            need_reset = False
            twin.reset(seed=int(rng.integers(1 << 30)), noise=reset_noise)
            cluster.reset()
            prev, obs, episode_tick = np.zeros(N_SERVOS), None, 0
            warm = warmup_ticks
        warming = warm > 0
        if obs is None or warming:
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
            if not warming:
                cluster.add(s)
            out["warmup"].append(np.array(warming))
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
            out["episode_start"].append(np.array(start and not warming))
            out["x"].append(np.array(twin.trunk_position()[0]))
            if warming:
                warm -= 1
                continue
            start = False
            tick += 1
            episode_tick += 1
        if warming:
            continue
        state = cluster.close(tick)
        terms = reward(state, action, prev)
        obs = make_state(action, terms.total, state)
        prev = action
        start = terms.fallen or terms.trapped or episode_tick >= episode_ticks
        start = start or float(twin.trunk_position()[0]) >= twin.end_mark_x
        need_reset = start
    # the last episode tick and the warm-up ticks before it (none after the last tick)
    n = int(np.flatnonzero(~np.array(out["warmup"]))[ticks - 1]) + 1 if ticks else 0
    arrays = {k: np.array(v[:n]) for k, v in out.items()}
    warmup = arrays.pop("warmup")
    return Trace(scene=scene, driver=driver, warmup=warmup if warmup_ticks else None, **arrays)
