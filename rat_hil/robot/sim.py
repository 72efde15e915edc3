"""SimRobot: the MuJoCo twin driven tick by tick, with the Python time cluster.

Observation mode "estimated" (docs/estimation.md): the twin gets an IMU model (BMI088-like
noise, bias, scale error; the driver's average of the 480 Hz samples) and every tick runs the
firmware's C estimator (libratfw through ctypes) on what a robot measures: the IMU sample, the
contacts and the servo angles the firmware would command for the action. The cluster means
that estimate; the twin's velocimeter and pose go to `truth` only (rewards, evaluation).
"""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING, Any

import numpy as np

from rat_hil.core.cluster import ClusterState, TimeCluster
from rat_hil.core.config import N_SERVOS, TimingConfig
from rat_hil.robot.base import Robot, RobotInfo, TickRecord, check_action

if TYPE_CHECKING:
    from mujoco_twin.params import TwinParams
    from rat_hil.estimation.params import EstimatorParams

#: Normalised action -> servo angle (paper eq. 1: a = 2q / pi).
ACTION_TO_RAD = np.pi / 2


class SimRobot(Robot):
    """The twin as a Robot. Cluster states carry ground truth (trunk position) in `truth`."""

    def __init__(
        self,
        scene: str = "plane",
        timing: TimingConfig | None = None,
        *,
        reset_noise: float = 0.0,
        twin_params: TwinParams | None = None,
        estimator_params: EstimatorParams | None = None,
    ) -> None:
        """`twin_params`: the twin's physical parameters (mujoco_twin.params; None: legacy).
        `estimator_params`: the robot's servo model for the estimated observation's leg
        odometry (its servo_* and joint_tau fields; None: the default, the legacy twin's
        servo; e.g. EstimatorParams().with_servo_of(twin_params) for a robot configured for
        the twin's own servos)."""
        super().__init__()
        import mujoco_twin  # imported here so that deploy never needs it

        self.timing = timing or TimingConfig()
        self.estimated = self.timing.obs_mode == "estimated"
        imu = mujoco_twin.ImuSpec() if self.estimated else None
        self.twin = mujoco_twin.Twin(
            scene, tick_hz=self.timing.tick_hz, imu=imu, params=twin_params
        )
        self.reset_noise = reset_noise
        self._cluster = TimeCluster(self.timing.obs_mode)
        self._truth_cluster = TimeCluster("mean") if self.estimated else None
        self._estimator = None
        caps = {"ground_truth", "render"}
        if self.estimated:
            from rat_hil.estimation.c_estimator import CEstimator

            self._estimator = CEstimator(self.timing.tick_hz, servo_model=estimator_params)
            caps.add("estimator")
        self._cluster_id = 0
        self._start = np.zeros(3)
        #: the tick history (Robot.ticks) as one entry per cluster, its TickRecords made
        #: only when asked for: (cluster id, times, acc, gyro, vel, quat, force, contact,
        #: servo targets), the arrays one row per tick
        self._tick_blocks: deque[tuple[Any, ...]] = deque(
            maxlen=-(-(self._ticks.maxlen or 1) // self.timing.n_step) + 1
        )
        #: the mujoco.rollout object the twin's clusters run on (None: the twin's own, on the
        #: calling thread); rat_hil.training.batch gives each stepping thread its own
        self.rollout_runner: Any = None
        self._info = RobotInfo(
            backend="sim",
            n_servos=N_SERVOS,
            tick_hz=self.timing.tick_hz,
            n_step=self.timing.n_step,
            obs_mode=self.timing.obs_mode,
            version=f"mujoco-twin/{mujoco_twin.__version__}",
            scene=scene,
            capabilities=frozenset(caps),
        )

    @property
    def info(self) -> RobotInfo:
        return self._info

    def reset(self, seed: int | None = None) -> ClusterState:
        self.twin.reset(seed=seed, noise=self.reset_noise)
        self._cluster.reset()
        if self._truth_cluster is not None:
            self._truth_cluster.reset()
        if self._estimator is not None:
            self._estimator.reset()  # as the firmware at the first action after arming
        self._tick_blocks.clear()
        self._cluster_id = 0
        self._start = self.twin.trunk_position().copy()
        return self._run_cluster(np.zeros(N_SERVOS))

    def step(self, action: np.ndarray) -> ClusterState:
        return self._run_cluster(check_action(action))

    def ticks(self) -> list[TickRecord]:
        """Recent per-tick samples, oldest first (Robot.ticks: the last tick_history)."""
        records = [
            TickRecord(cid, t, *rows, targets)
            for cid, ts, *arrays, targets in self._tick_blocks
            for t, *rows in zip(ts.tolist(), *arrays, strict=True)
        ]
        return records[-(self._ticks.maxlen or len(records)) :]

    def commanded_angles(self, action: np.ndarray) -> np.ndarray:
        """The servo angles the firmware commands for this action: the estimator's
        leg-odometry input (the SITL parity harness routes them through the firmware's own
        action limit, like the twin's targets)."""
        return firmware_angles(action)

    def _run_cluster(self, action: np.ndarray) -> ClusterState:
        twin = self.twin
        targets = action * ACTION_TO_RAD
        twin.set_servo_targets(targets)
        n = self.timing.n_step
        # the cluster's ticks in one mujoco.rollout call, bit for bit tick by tick (the SITL's
        # way: tests/test_batch.py holds that reference)
        ticks = twin.step_ticks(n, self.rollout_runner)
        acc, gyro, vel, quat = ticks.acc, ticks.gyro, ticks.vel, ticks.quat
        if self._estimator is not None:
            assert self._truth_cluster is not None
            assert ticks.imu_acc is not None and ticks.imu_gyro is not None
            self._truth_cluster.add_ticks(vel, gyro, quat, ticks.contact)
            acc, gyro = ticks.imu_acc, ticks.imu_gyro
            vel, est_gyro, quat = self._estimator.step_ticks(
                acc, gyro, ticks.contact, self.commanded_angles(action)
            )
            self._cluster.add_ticks(vel, est_gyro, quat, ticks.contact)
        else:
            self._cluster.add_ticks(vel, gyro, quat, ticks.contact)
        block = (acc, gyro, vel, quat, ticks.foot_force, ticks.contact)
        self._tick_blocks.append((self._cluster_id, ticks.t, *block, targets))
        state = self._cluster.close(self._cluster_id)
        if self._truth_cluster is not None:
            truth = self._truth_cluster.close(self._cluster_id)
            state.truth.update(vel=truth.vel, gyro=truth.gyro, quat=truth.quat)
        self._cluster_id += 1
        position = twin.trunk_position().copy()
        state.truth["position"] = position
        state.truth["forward_distance"] = np.array(position[0] - self._start[0])
        state.truth["end_mark_x"] = np.array(twin.end_mark_x)
        state.truth["foot_force"] = ticks.foot_force.mean(axis=0)  # N, the cluster's mean
        return state


def firmware_angles(action: np.ndarray) -> np.ndarray:
    """The servo angles (float32) the firmware commands for an action, default calibration:
    what its estimator gets as leg-kinematics input (ratfw_servo_map)."""
    from rat_hil.native.binding import servo_map

    cal = _default_cal()
    return np.array(
        [servo_map(float(a), cal)[0] for a in np.asarray(action, np.float32)], np.float32
    )


def firmware_angles_batch(actions: np.ndarray) -> np.ndarray:
    """firmware_angles of every row of actions (g, 8) in one C call (ratfw_servo_map per
    value, ratfw_host_servo_map_batch), float32 (g, 8)."""
    from rat_hil.native.binding import servo_map_batch

    return servo_map_batch(actions, _default_cal())


_CAL = None


def _default_cal() -> object:
    global _CAL
    if _CAL is None:
        from rat_hil.native.binding import servo_cal

        _CAL = servo_cal()
    return _CAL
