"""The privileged teacher's extra observation: what the twin knows and a robot does not.

A teacher (`rat-hil train --method teacher`) observes s_t followed by these numbers; a
deployable student never does (it observes its own signals and their history, and learns
the teacher's actions by distillation, rat_hil.training.distill). A policy trained with them
is never exported to ONNX: only its checkpoint exists, as a teacher.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: how far ahead of the trunk (m, along its heading) the terrain's height is read
AHEAD_M = (0.05, 0.10, 0.15, 0.20, 0.25)

PRIVILEGED_LAYOUT: tuple[str, ...] = (
    "true_vel_x",
    "true_vel_y",
    "true_vel_z",  # trunk frame, the velocimeter's cluster mean
    "true_gyro_x",
    "true_gyro_y",
    "true_gyro_z",  # exact, no noise or bias
    "true_quat_w",
    "true_quat_x",
    "true_quat_y",
    "true_quat_z",  # absolute, heading included
    "trunk_height",  # trunk above the ground under it, m
    "force_fl",
    "force_fr",
    "force_rl",
    "force_rr",  # foot normal forces, cluster mean, N
    *(f"terrain_dz_{int(round(d * 100))}cm" for d in AHEAD_M),  # ground z ahead - trunk z, m
)
N_PRIVILEGED = len(PRIVILEGED_LAYOUT)


def privileged_features(env: Any) -> np.ndarray:
    """PRIVILEGED_LAYOUT (float32) for the cluster the env last produced (its SimRobot)."""
    cluster = env.last_cluster
    twin = getattr(env.robot, "twin", None)
    if cluster is None or twin is None:
        raise ValueError("privileged observations need a simulated robot after reset()")
    t = cluster.truth
    vel = t.get("vel", cluster.vel)  # "mean" mode: the state is the truth already
    gyro = t.get("gyro", cluster.gyro)
    quat = np.asarray(t.get("quat", cluster.quat), np.float64)
    pos = np.asarray(t["position"], np.float64)
    w, x, y, z = quat / max(float(np.linalg.norm(quat)), 1e-9)
    # the trunk's x axis in the world, flattened: where "ahead" is
    fx, fy = 1 - 2 * (y * y + z * z), 2 * (x * y + w * z)
    norm = max(float(np.hypot(fx, fy)), 1e-9)
    ahead = np.array([[pos[0] + d * fx / norm, pos[1] + d * fy / norm] for d in AHEAD_M])
    ground = twin.ground_heights(np.vstack([pos[:2], ahead]))
    out = np.concatenate(
        [
            np.asarray(vel, np.float64),
            np.asarray(gyro, np.float64),
            quat,
            [pos[2] - ground[0]],
            np.asarray(t["foot_force"], np.float64),
            ground[1:] - pos[2],
        ]
    )
    return out.astype(np.float32)
