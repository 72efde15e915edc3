"""The paper's time cluster (section 4.2): the Python reference of state generation.

One action is held for N_step ticks. During those ticks the velocity, gyro and quaternion
readings are averaged with the incremental mean of eq. 5 and each foot contact is OR-ed
(c_F = 0 only if every reading in the cluster was 0). n_air (eq. 10) counts consecutive
clusters in which no foot touched the ground.

The arithmetic is float32 in exactly the operation order of the C filter in firmware/core,
so that the two agree to float32 rounding on the same tick trace:
    w_old = (k - 1) / k;  w_new = 1 / k;  m = w_old * m + w_new * x
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from rat_hil.core.config import N_FEET, OBS_MODES

_F32 = np.float32

#: Cluster-state flag bits, shared with the firmware (firmware/protocol/rat_hil.xml).
FLAG_LATE_ACTION = 1 << 0
FLAG_WATCHDOG = 1 << 1
FLAG_FAULT = 1 << 2
FLAG_NAN_ACTION = 1 << 3


class TickReading(Protocol):
    """What the filter needs from one tick's sensor sample (mujoco_twin.SensorSample fits)."""

    vel: np.ndarray
    gyro: np.ndarray
    quat: np.ndarray
    contact: np.ndarray


@dataclass(frozen=True)
class ClusterState:
    """The product of one time cluster: what the robot reports for one action."""

    cluster_id: int
    vel: np.ndarray  # (3,) mean trunk-frame velocity, m/s
    gyro: np.ndarray  # (3,) mean angular velocity, rad/s
    quat: np.ndarray  # (4,) mean orientation quaternion (w, x, y, z), not renormalised
    contact: np.ndarray  # (4,) bool, OR of each foot over the cluster (FL, FR, RL, RR)
    n_air: int  # consecutive clusters with no foot on the ground (eq. 10)
    n_ticks: int  # ticks that went into this cluster
    flags: int = 0
    #: Ground truth that only a simulator knows (trunk position, ...); empty on a robot.
    truth: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def contact_bits(self) -> int:
        return int(sum(1 << k for k in range(N_FEET) if self.contact[k]))


@functools.cache
def _weights(k: int) -> tuple[np.float32, np.float32]:
    """Eq. 5's weights of the k-th reading, as the C filter computes them in float32."""
    return _F32(k - 1) / _F32(k), _F32(1.0) / _F32(k)


class TimeCluster:
    """Incremental time-cluster filter; caller feeds ticks, then closes the cluster.

    mode "mean" is the paper's method; "last" keeps only the last tick (the ablation).
    """

    def __init__(self, mode: str = "mean") -> None:
        if mode not in OBS_MODES:
            raise ValueError(f"mode must be one of {OBS_MODES}, got {mode!r}")
        self.mode = mode
        self.n_air = 0
        self._begin()

    def _begin(self) -> None:
        self.k = 0
        # vel, gyro, quat in one float32 vector: one multiply-add per tick instead of three
        # (element-wise the same float32 operations, so the same numbers)
        self._mean = np.zeros(10, _F32)
        self._contact = np.zeros(N_FEET, bool)

    def reset(self) -> None:
        """Start a new episode: drop the open cluster and the n_air count."""
        self.n_air = 0
        self._begin()

    def add(self, reading: TickReading) -> None:
        """Feed one tick (eq. 5 for the means, OR for the contacts)."""
        self.k += 1
        x = np.concatenate((reading.vel, reading.gyro, reading.quat), dtype=_F32)
        if self.mode == "last":
            self._mean = x
            self._contact = np.array(reading.contact, bool)
            return
        w_old, w_new = _weights(self.k)
        mean = self._mean
        mean *= w_old
        x *= w_new
        mean += x
        self._contact |= np.asarray(reading.contact, bool)

    def add_ticks(
        self, vel: np.ndarray, gyro: np.ndarray, quat: np.ndarray, contact: np.ndarray
    ) -> None:
        """Feed k ticks at once, one row each: the same float32 operations as k add() calls
        (SimRobot's cluster of one mujoco.rollout call)."""
        xs = np.concatenate((vel, gyro, quat), axis=1, dtype=_F32)
        contact = np.asarray(contact, bool)
        if self.mode == "last":
            self.k += xs.shape[0]
            self._mean = xs[-1].copy()
            self._contact = contact[-1].copy()
            return
        mean = self._mean
        for x in xs:
            self.k += 1
            w_old, w_new = _weights(self.k)
            mean *= w_old
            x *= w_new
            mean += x
        self._contact |= np.logical_or.reduce(contact, axis=0)

    def close(self, cluster_id: int, flags: int = 0) -> ClusterState:
        """End the cluster: update n_air (eq. 10) and return its state."""
        if self.k == 0:
            raise RuntimeError("cannot close a time cluster that received no tick")
        self.n_air = 0 if self._contact.any() else self.n_air + 1
        state = ClusterState(
            cluster_id=cluster_id,
            vel=self._mean[0:3].copy(),
            gyro=self._mean[3:6].copy(),
            quat=self._mean[6:10].copy(),
            contact=self._contact.copy(),
            n_air=self.n_air,
            n_ticks=self.k,
            flags=flags,
        )
        self._begin()
        return state


def close_clusters(
    filters: list[TimeCluster],
    cluster_ids: list[int],
    vel: np.ndarray,
    gyro: np.ndarray,
    quat: np.ndarray,
    contact: np.ndarray,
) -> tuple[list[ClusterState], np.ndarray, np.ndarray]:
    """add_ticks then close on every filter of a batch, each fed its own row of k ticks
    (vel, gyro (g, k, 3), quat (g, k, 4), contact (g, k, 4)): the same float32 operations,
    element by element, vectorised over the filters (rat_hil.sim.batched). Every filter must
    have an empty cluster open and all the same mode. Returns the states and, for a caller
    that works on arrays, their values: (g, 10) float32 (vel, gyro, quat) and the contacts
    (g, 4); each state's arrays are views of these (new at every call)."""
    if not filters or any(f.k or f.mode != filters[0].mode for f in filters):
        raise ValueError("close_clusters: filters of one mode, each with an empty cluster")
    xs = np.concatenate((vel, gyro, quat), axis=2, dtype=_F32)  # (g, k, 10)
    contact = np.asarray(contact, bool)
    k = xs.shape[1]
    if filters[0].mode == "last":
        mean, ors = xs[:, -1].copy(), contact[:, -1].copy()
    else:
        mean = np.zeros((len(filters), 10), _F32)
        for i in range(k):
            w_old, w_new = _weights(i + 1)
            mean *= w_old
            x = xs[:, i]
            x *= w_new
            mean += x
        ors = np.logical_or.reduce(contact, axis=1)
    states = []
    airborne = (~ors.any(axis=1)).tolist()
    for f, cid, m, c, air in zip(filters, cluster_ids, mean, ors, airborne, strict=True):
        f.n_air = f.n_air + 1 if air else 0
        # ClusterState(cid, vel, gyro, quat, contact, n_air, k): the same instance, its
        # fields set directly instead of by the frozen dataclass's object.__setattr__ calls
        state = object.__new__(ClusterState)
        state.__dict__.update(
            cluster_id=cid,
            vel=m[0:3],
            gyro=m[3:6],
            quat=m[6:10],
            contact=c,
            n_air=f.n_air,
            n_ticks=k,
            flags=0,
            truth={},
        )
        states.append(state)
    return states, mean, ors
