"""Reward (paper eq. 7-11) and termination, computed from a ClusterState alone.

Only what the robot itself reports goes in, so the same code runs in the twin and on the
real robot (where the reward is part of the policy's input, eq. 6).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rat_hil.core.cluster import ClusterState
from rat_hil.core.config import RewardConfig, TimingConfig


def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """Rotation matrix (body -> world) of a (w, x, y, z) quaternion; normalises first."""
    q = np.asarray(quat, dtype=np.float64)
    norm = float(np.linalg.norm(q))
    if not np.isfinite(norm) or norm < 1e-9:
        return np.eye(3)
    # Python floats: the same float64 arithmetic as numpy scalars, without their call cost
    w, x, y, z = (q / norm).tolist()
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def forward_velocity(
    state: ClusterState, u_dir: tuple[float, float, float], rot: np.ndarray | None = None
) -> float:
    """V_vel . u_dir with the trunk-frame mean velocity rotated into the world frame
    (rot: quat_to_matrix(state.quat), if the caller has it already)."""
    rot = quat_to_matrix(state.quat) if rot is None else rot
    v_world = rot @ np.asarray(state.vel, dtype=np.float64)
    return float(v_world @ np.asarray(u_dir, dtype=np.float64))


def tilt_deg(state: ClusterState, rot: np.ndarray | None = None) -> float:
    """Angle between the trunk's up axis and world vertical."""
    up_z = float((quat_to_matrix(state.quat) if rot is None else rot)[2, 2])
    return float(np.degrees(np.arccos(min(max(up_z, -1.0), 1.0))))


@dataclass(frozen=True)
class RewardTerms:
    forward: float
    trap: float
    energy: float
    forward_velocity_m_s: float
    trapped: bool
    fallen: bool

    @property
    def total(self) -> float:
        return self.forward + self.trap + self.energy


class Reward:
    """Eq. 7: r = r_forward + r_trap + r_energy, with thresholds converted once."""

    def __init__(self, config: RewardConfig, timing: TimingConfig) -> None:
        self.config = config
        self.trap_clusters = config.trap_clusters(timing)

    def __call__(
        self, state: ClusterState, action: np.ndarray, prev_action: np.ndarray
    ) -> RewardTerms:
        cfg = self.config
        rot = quat_to_matrix(state.quat)
        v_fwd = forward_velocity(state, cfg.u_dir, rot)
        # eq. 8: above T_vel the robot is tumbling, not walking, so it is punished.
        r_forward = cfg.w_vel * v_fwd if v_fwd < cfg.t_vel_m_s else -cfg.w_vel
        trapped = state.n_air >= self.trap_clusters  # eq. 9
        fallen = tilt_deg(state, rot) > cfg.fall_tilt_deg
        # r_trap "punishes overturning" too: a fall ends the episode with the same penalty.
        r_trap = -cfg.k_trap if (trapped or fallen) else 0.0
        change = np.abs(np.asarray(action, np.float64) - np.asarray(prev_action, np.float64))
        r_energy = -cfg.w_energy * float(change.sum())  # eq. 11, as a penalty
        return RewardTerms(
            forward=r_forward,
            trap=r_trap,
            energy=r_energy,
            forward_velocity_m_s=v_fwd,
            trapped=trapped,
            fallen=fallen,
        )


@dataclass(frozen=True)
class RewardBatch:
    """RewardTerms of a batch of clusters, one entry per row (Reward.batch)."""

    forward: np.ndarray
    trap: np.ndarray
    energy: np.ndarray
    forward_velocity_m_s: np.ndarray
    trapped: np.ndarray  # bool
    fallen: np.ndarray  # bool

    @property
    def total(self) -> np.ndarray:
        return self.forward + self.trap + self.energy


def reward_batch(
    reward: Reward,
    vel: np.ndarray,
    quat: np.ndarray,
    n_air: np.ndarray,
    action: np.ndarray,
    prev_action: np.ndarray,
) -> RewardBatch:
    """Reward.__call__ of g clusters at once (vel (g, 3), quat (g, 4), n_air (g,), actions
    (g, 8)): the same float64 operations on every row, in the same order (numpy's matmul and
    dot run the same BLAS call per row as on one matrix, its reductions sum a row as they
    sum a vector: tests/test_reward.py holds it to the scalar reward bit for bit)."""
    cfg = reward.config
    q = np.asarray(quat, np.float64)
    # quat_to_matrix: the norm as np.linalg.norm takes it (sqrt of the dot product)
    norm = np.sqrt(np.matmul(q[:, None, :], q[:, :, None])[:, 0, 0])
    ok = np.isfinite(norm) & (norm >= 1e-9)
    w, x, y, z = (q / np.where(ok, norm, 1.0)[:, None]).T
    rot = np.empty((len(q), 3, 3))
    rot[:, 0, 0] = 1 - 2 * (y * y + z * z)
    rot[:, 0, 1] = 2 * (x * y - w * z)
    rot[:, 0, 2] = 2 * (x * z + w * y)
    rot[:, 1, 0] = 2 * (x * y + w * z)
    rot[:, 1, 1] = 1 - 2 * (x * x + z * z)
    rot[:, 1, 2] = 2 * (y * z - w * x)
    rot[:, 2, 0] = 2 * (x * z - w * y)
    rot[:, 2, 1] = 2 * (y * z + w * x)
    rot[:, 2, 2] = 1 - 2 * (x * x + y * y)
    rot[~ok] = np.eye(3)
    v_world = np.matmul(rot, np.asarray(vel, np.float64)[:, :, None])[:, :, 0]
    u = np.asarray(cfg.u_dir, dtype=np.float64)
    v_fwd = np.matmul(v_world[:, None, :], u[:, None])[:, 0, 0]
    r_forward = np.where(v_fwd < cfg.t_vel_m_s, cfg.w_vel * v_fwd, -cfg.w_vel)
    trapped = np.asarray(n_air) >= reward.trap_clusters
    tilt = np.degrees(np.arccos(np.minimum(np.maximum(rot[:, 2, 2], -1.0), 1.0)))
    fallen = tilt > cfg.fall_tilt_deg
    r_trap = np.where(trapped | fallen, -cfg.k_trap, 0.0)
    change = np.abs(np.asarray(action, np.float64) - np.asarray(prev_action, np.float64))
    r_energy = -cfg.w_energy * change.sum(axis=1)
    return RewardBatch(r_forward, r_trap, r_energy, v_fwd, trapped, fallen)
