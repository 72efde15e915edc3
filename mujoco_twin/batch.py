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
        for i, t in enumerate(twins):
            self.state0[i] = t._roll_state0
            t._roll_state0 = self.state0[i]
            t._block_bufs[n_ticks] = (self.states[i], self.sensors[i], self.inputs[i])
        self._ctrl = np.zeros((g, self.nu))
        self._slew = np.zeros((g, self.n, 1))
        self._deadband = np.zeros((g, 1))

    # -- begin ---------------------------------------------------------------------------------
    def begin(self, targets: np.ndarray) -> None:
        """Set every twin's servo targets (set_servo_targets, rad, (g, nu)) and fill the
        block's inputs: k ticks of set points from each twin's held target."""
        twins, n, nu = self.twins, self.n, self.nu
        q = np.asarray(targets, dtype=np.float64)
        if q.shape != (len(twins), nu) or not np.all(np.isfinite(q)):
            raise ValueError(f"expected finite servo targets of shape {(len(twins), nu)}")
        for i, t in enumerate(twins):
            t.set_servo_targets(q[i])
            m, d = t.model, t.data
            mujoco.mj_getState(m, d, self.state0[i, 0], _ROLLOUT_STATE)
            mujoco.mj_getState(m, d, self.inputs[i, 0, 0], _ROLLOUT_CONTROL)
            self._ctrl[i] = t._ctrl
            self._slew[i] = t._slew
            self._deadband[i, 0] = t.deadband_rad
        self.inputs[:, 0, 1:] = self.inputs[:, 0, :1]
        lagged = [i for i, t in enumerate(twins) if t._pending]
        dead = np.flatnonzero(self._deadband[:, 0] > 0.0)
        target = np.stack([t._target for t in twins])
        ctrl, slew = self._ctrl, self._slew
        neg_slew = -slew
        for k in range(self.k):
            # Twin._setpoints of every twin: this tick's target (latency: the queue's oldest)
            for i in lagged:
                pending = twins[i]._pending
                pending.append(twins[i]._target.copy())
                target[i] = pending.popleft()
            err = target - ctrl
            if dead.size:
                e = err[dead]
                e[np.abs(e) <= self._deadband[dead]] = 0.0
                err[dead] = e
            seq = np.maximum(err[:, None, :], neg_slew)
            np.minimum(seq, slew, out=seq)
            seq += ctrl[:, None, :]
            ctrl[:] = seq[:, -1]
            self.inputs[:, 0, k * n : (k + 1) * n, :nu] = seq
        for i, t in enumerate(twins):
            t._ctrl[:] = ctrl[i]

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
            samples = _imu_samples(twins, exact.reshape(len(twins), k, n, 6))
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


def _imu_samples(twins: list[Twin], exact: np.ndarray) -> np.ndarray:
    """ImuModel.sample_ticks of every twin's IMU, exact (g, k, n, 6) -> (g, k, n, 6): each
    model's own draws, in its order, and its arithmetic, vectorised over the twins."""
    imus = [t.imu for t in twins]
    assert all(m is not None for m in imus)
    g, k, n = exact.shape[:3]
    z = np.stack([m._rng.standard_normal((k, 2, n, 6)) for m in imus])  # type: ignore[union-attr]
    walk = np.stack([m._walk for m in imus])[:, None, None, :]  # type: ignore[union-attr]
    steps = np.cumsum(z[:, :, 0] * walk, axis=2)  # each tick's own running sum
    bias = np.empty((g, k, n, 6))
    prev = np.stack([m.bias for m in imus])  # type: ignore[union-attr]
    for i in range(k):  # each tick starts from the last substep's bias, as sample() does
        np.add(prev[:, None, :], steps[:, i], out=bias[:, i])
        prev = bias[:, i, -1]
    mount = np.stack([m._mount_t for m in imus])  # type: ignore[union-attr]
    y = np.matmul(exact.reshape(g, k * n, 6), mount.transpose(0, 2, 1)).reshape(g, k, n, 6)
    y *= (1.0 + np.stack([m.scale for m in imus]))[:, None, None, :]  # type: ignore[union-attr]
    y += bias
    y += z[:, :, 1] * np.stack([m._white for m in imus])[:, None, None, :]  # type: ignore[union-attr]
    np.maximum(y, np.stack([m._neg_range for m in imus])[:, None, None, :], out=y)  # type: ignore[union-attr]
    np.minimum(y, np.stack([m._range for m in imus])[:, None, None, :], out=y)  # type: ignore[union-attr]
    for i, (t, m) in enumerate(zip(twins, imus, strict=True)):
        m.bias = prev[i].copy()  # type: ignore[union-attr]
        t._imu_tick = y[i, -1]
    return y
