"""Twin.step_ticks for many twins at once: what numpy can do for all of them in one operation.

TwinBatch(twins, n_ticks) owns the block buffers of its twins (each twin's block_buffers are
views of them, so Twin.step_ticks on one of them, e.g. an episode's reset cluster, runs on the
same memory) and splits a block in three, like Twin.step_ticks:
  begin()     every twin's start state and user inputs (one mj_getState each), and the servo
              set points of every substep, the latency queue, dead band and slew applied as
              Twin._setpoints does, vectorised over the twins;
  run(i, r)   twin i's physics: its Twin.run_block (one mujoco.rollout call, without the GIL);
  end()       the readings (Twin.end_block's), the IMU model's draws from every twin's own
              generator and its arithmetic vectorised over the twins.
Every operation is element-wise the single twin's (the same numpy functions on the same
values; matmul, dot and the reductions over the same axes: tests/test_batch.py holds the
transitions bit for bit), so the batch changes nothing but the cost.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco import rollout

from mujoco_twin.imu import ImuModel
from mujoco_twin.names import SERVO_LIMIT_RAD
from mujoco_twin.twin import _ROLLOUT_CONTROL, _ROLLOUT_STATE, Twin


@dataclass
class Blocks:
    """A batch's readings, one row per twin (TickBlock's fields with a leading twin axis)."""

    t: np.ndarray  # (g, k)
    acc: np.ndarray  # (g, k, 3)
    gyro: np.ndarray
    vel: np.ndarray
    quat: np.ndarray  # (g, k, 4)
    foot_force: np.ndarray  # (g, k, 4)
    contact: np.ndarray  # (g, k, 4) bool
    imu_acc: np.ndarray | None = None  # (g, k, 3)
    imu_gyro: np.ndarray | None = None


def batchable(twins: list[Twin]) -> bool:
    """Whether TwinBatch can step these twins: plain Twins of one model size and rate."""
    if not twins or any(type(t) is not Twin for t in twins):
        return False
    t0 = twins[0]
    key = (t0.n_substeps, t0.model.nu, t0.model.nsensordata, t0._roll_inputs.shape[2])
    return all(
        (t.n_substeps, t.model.nu, t.model.nsensordata, t._roll_inputs.shape[2]) == key
        and t._roll_state0.shape == t0._roll_state0.shape
        for t in twins
    )


class TwinBatch:
    def __init__(self, twins: list[Twin], n_ticks: int) -> None:
        if not batchable(twins):
            raise ValueError("TwinBatch needs plain Twins of one model size and tick rate")
        self.twins, self.k = list(twins), n_ticks
        t0, g = twins[0], len(twins)
        self.n, self.nu = t0.n_substeps, t0.model.nu
        steps = n_ticks * self.n
        self.state0 = np.zeros((g, *t0._roll_state0.shape))
        self.states = np.zeros((g, 1, steps, t0._roll_states.shape[2]))
        self.sensors = np.zeros((g, 1, steps, t0.model.nsensordata))
        self.inputs = np.zeros((g, 1, steps, t0._roll_inputs.shape[2]))
        # each twin's servo target and set point become rows of the batch's: Twin only ever
        # writes them in place
        self.target = np.stack([t._target for t in twins])
        self.ctrl = np.stack([t._ctrl for t in twins])
        for i, t in enumerate(twins):
            self.state0[i] = t._roll_state0
            t._roll_state0 = self.state0[i]
            t._block_bufs[n_ticks] = (self.states[i], self.sensors[i], self.inputs[i])
            t._target, t._ctrl = self.target[i], self.ctrl[i]
        self._servo: tuple[list[object], np.ndarray, np.ndarray] | None = None
        self._imu: tuple[list[object], dict[str, np.ndarray]] | None = None

    def _servo_params(self) -> tuple[np.ndarray, np.ndarray]:
        """Every twin's per-substep slew limits (g, n, 1) and dead band (g, 1), stacked again
        only when a twin's changed (set_params)."""
        twins = self.twins
        keys = [t._slew for t in twins] + [t.deadband_rad for t in twins]
        cached = self._servo
        if cached is None or any(a is not b for a, b in zip(cached[0], keys, strict=True)):
            slew = np.stack([t._slew for t in twins])
            deadband = np.array([[t.deadband_rad] for t in twins])
            self._servo = cached = (keys, slew, deadband)
        return cached[1], cached[2]

    # -- begin ---------------------------------------------------------------------------------
    def begin(self, targets: np.ndarray) -> None:
        """Set every twin's servo targets (set_servo_targets, rad, (g, nu)) and fill the
        block's inputs: k ticks of set points from each twin's held target."""
        twins, n, nu = self.twins, self.n, self.nu
        q = np.asarray(targets, dtype=np.float64)
        if q.shape != (len(twins), nu):
            raise ValueError(f"expected {(len(twins), nu)} servo targets, got shape {q.shape}")
        if not np.all(np.isfinite(q)):
            raise ValueError("servo targets must be finite")
        np.maximum(q, -SERVO_LIMIT_RAD, out=self.target)  # set_servo_targets' clip
        np.minimum(self.target, SERVO_LIMIT_RAD, out=self.target)
        for i, t in enumerate(twins):
            m, d = t.model, t.data
            mujoco.mj_getState(m, d, self.state0[i, 0], _ROLLOUT_STATE)
            mujoco.mj_getState(m, d, self.inputs[i, 0, 0], _ROLLOUT_CONTROL)
        self.inputs[:, 0, 1:] = self.inputs[:, 0, :1]
        slew, deadband = self._servo_params()
        lagged = [i for i, t in enumerate(twins) if t._pending]
        dead = np.flatnonzero(deadband[:, 0] > 0.0)
        target = self.target.copy() if lagged else self.target
        ctrl = self.ctrl  # the twins' own set points (views): updated in place, tick by tick
        neg_slew = -slew
        for k in range(self.k):
            # Twin._setpoints of every twin: this tick's target (latency: the queue's oldest)
            for i in lagged:
                pending = twins[i]._pending
                pending.append(self.target[i].copy())
                target[i] = pending.popleft()
            err = target - ctrl
            if dead.size:
                e = err[dead]
                e[np.abs(e) <= deadband[dead]] = 0.0
                err[dead] = e
            seq = np.maximum(err[:, None, :], neg_slew)
            np.minimum(seq, slew, out=seq)
            seq += ctrl[:, None, :]
            ctrl[:] = seq[:, -1]
            self.inputs[:, 0, k * n : (k + 1) * n, :nu] = seq

    # -- physics -------------------------------------------------------------------------------
    def run(self, i: int, runner: rollout.Rollout | None = None) -> None:
        """Twin i's block (its run_block: an instance's own wrapper, e.g. a recorder, runs)."""
        self.twins[i].run_block(self.k, runner)

    # -- end -----------------------------------------------------------------------------------
    def end(self) -> Blocks:
        """The readings of the block every twin has run (Twin.end_block's, stacked)."""
        twins, n, k = self.twins, self.n, self.k
        t0 = twins[0]
        ends = self.sensors[:, 0, n - 1 :: n].copy()  # (g, k, nsensordata)
        imu_acc = imu_gyro = None
        if all(t.imu is not None for t in twins):
            exact = np.ascontiguousarray(self.sensors[:, 0, :, t0._s_imu6])
            samples = _imu_samples(self, exact.reshape(len(twins), k, n, 6))
            means = np.add.reduce(samples, axis=2) / n
            imu_acc, imu_gyro = means[..., :3], means[..., 3:]
        elif any(t.imu is not None for t in twins):
            raise ValueError("TwinBatch: some twins have an IMU model and some not")
        if all(t._s_touch == t0._s_touch for t in twins):
            force = ends[:, :, t0._s_touch]
        else:
            force = np.stack([ends[i, :, t._s_touch] for i, t in enumerate(twins)])
        threshold = np.array([t.contact_threshold_n for t in twins])[:, None, None]
        return Blocks(
            t=self.states[:, 0, n - 1 :: n, 0].copy(),
            acc=ends[:, :, t0._s_acc],
            gyro=ends[:, :, t0._s_gyro],
            vel=ends[:, :, t0._s_vel],
            quat=ends[:, :, t0._s_quat],
            foot_force=force,
            contact=force > threshold,
            imu_acc=imu_acc,
            imu_gyro=imu_gyro,
        )


def _imu_params(batch: TwinBatch, imus: list[ImuModel]) -> dict[str, np.ndarray]:
    """The IMU models' constants stacked over the twins (g, 1, 1, 6 and the mounts g, 6, 6),
    again only when a model or its turn-on scale changed (a new sample, a reset)."""
    keys: list[object] = [*imus, *(m.scale for m in imus)]
    cached = batch._imu
    if cached is None or any(a is not b for a, b in zip(cached[0], keys, strict=True)):

        def col(name: str) -> np.ndarray:
            return np.stack([getattr(m, name) for m in imus])[:, None, None, :]

        params = {
            "walk": col("_walk"),
            "white": col("_white"),
            "gain": (1.0 + np.stack([m.scale for m in imus]))[:, None, None, :],
            "neg_range": col("_neg_range"),
            "range": col("_range"),
            "mount_t": np.stack([m._mount_t for m in imus]).transpose(0, 2, 1),
        }
        batch._imu = cached = (keys, params)
    return cached[1]


def _imu_samples(batch: TwinBatch, exact: np.ndarray) -> np.ndarray:
    """ImuModel.sample_ticks of every twin's IMU, exact (g, k, n, 6) -> (g, k, n, 6): each
    model's own draws, in its order, and its arithmetic, vectorised over the twins."""
    twins = batch.twins
    imus: list[ImuModel] = [t.imu for t in twins]  # type: ignore[misc]
    p = _imu_params(batch, imus)
    g, k, n = exact.shape[:3]
    z = np.empty((g, k, 2, n, 6))
    for i, m in enumerate(imus):  # each model's own draws, written where they go
        m._rng.standard_normal((k, 2, n, 6), out=z[i])
    steps = z[:, :, 0] * p["walk"]
    for j in range(1, n):  # each tick's own running sum: np.cumsum's additions, in place
        steps[:, :, j] += steps[:, :, j - 1]
    bias = np.empty((g, k, n, 6))
    prev = np.stack([m.bias for m in imus])
    for i in range(k):  # each tick starts from the last substep's bias, as sample() does
        np.add(prev[:, None, :], steps[:, i], out=bias[:, i])
        prev = bias[:, i, -1]
    # y = (x @ mount.T) * (1 + scale) + bias + noise, as sample_ticks: the same matmul per
    # twin (a transposed view of its mount, the BLAS call sample_ticks makes)
    y = np.matmul(exact.reshape(g, k * n, 6), p["mount_t"]).reshape(g, k, n, 6)
    y *= p["gain"]
    y += bias
    y += z[:, :, 1] * p["white"]
    np.maximum(y, p["neg_range"], out=y)
    np.minimum(y, p["range"], out=y)
    for i, (t, m) in enumerate(zip(twins, imus, strict=True)):
        m.bias = prev[i].copy()
        t._imu_tick = y[i, -1]
    return y
