"""The RL state s_t (eq. 6): its layout, built from an action, a reward and a cluster.

One owner for the layout: the episode (rat_hil.robot.episode), the policy contract, the history
ring, the exporters and deploy's pilots all build or check s_t with these.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from rat_hil.core.cluster import ClusterState
from rat_hil.core.config import N_SERVOS, STATE_SIZE

#: Names of the 23 state entries, in order (eq. 6). The policy contract stores this list.
OBS_LAYOUT: tuple[str, ...] = (
    *(f"action_{i}" for i in range(N_SERVOS)),
    "reward",
    "vel_x",
    "vel_y",
    "vel_z",
    "gyro_x",
    "gyro_y",
    "gyro_z",
    "quat_w",
    "quat_x",
    "quat_y",
    "quat_z",
    "contact_fl",
    "contact_fr",
    "contact_rl",
    "contact_rr",
)
assert len(OBS_LAYOUT) == STATE_SIZE


def make_state(action: np.ndarray, reward: float, cluster: ClusterState) -> np.ndarray:
    """s_t = (a_t, r, V_vel, V_gyro, V_Q, c_F) as float32 (eq. 6)."""
    return np.concatenate(
        [
            np.asarray(action, np.float32),
            np.array([reward], np.float32),
            np.asarray(cluster.vel, np.float32),
            np.asarray(cluster.gyro, np.float32),
            np.asarray(cluster.quat, np.float32),
            np.asarray(cluster.contact, np.float32),
        ]
    )


def truth_view(cluster: ClusterState) -> ClusterState | None:
    """The cluster with the twin's true mean velocity, gyro and attitude in place of the
    estimate (observation mode "estimated" on SimRobot), or None without that truth."""
    t = cluster.truth
    if not all(k in t for k in ("vel", "gyro", "quat")):
        return None
    return dataclasses.replace(cluster, vel=t["vel"], gyro=t["gyro"], quat=t["quat"])
