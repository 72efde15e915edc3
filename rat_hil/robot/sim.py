"""SimRobot: the MuJoCo twin driven tick by tick, with the Python time cluster."""

from __future__ import annotations

import numpy as np

from rat_hil.cluster import ClusterState, TimeCluster
from rat_hil.config import N_SERVOS, TimingConfig
from rat_hil.robot.base import Robot, RobotInfo, TickRecord, check_action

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
    ) -> None:
        super().__init__()
        import mujoco_twin  # imported here so that deploy never needs it

        self.timing = timing or TimingConfig()
        self.twin = mujoco_twin.Twin(scene, tick_hz=self.timing.tick_hz)
        self.reset_noise = reset_noise
        self._cluster = TimeCluster(self.timing.obs_mode)
        self._cluster_id = 0
        self._start = np.zeros(3)
        self._info = RobotInfo(
            backend="sim",
            n_servos=N_SERVOS,
            tick_hz=self.timing.tick_hz,
            n_step=self.timing.n_step,
            obs_mode=self.timing.obs_mode,
            version=f"mujoco-twin/{mujoco_twin.__version__}",
            scene=scene,
            capabilities=frozenset({"ground_truth", "render"}),
        )

    @property
    def info(self) -> RobotInfo:
        return self._info

    def reset(self, seed: int | None = None) -> ClusterState:
        self.twin.reset(seed=seed, noise=self.reset_noise)
        self._cluster.reset()
        self._ticks.clear()
        self._cluster_id = 0
        self._start = self.twin.trunk_position().copy()
        return self._run_cluster(np.zeros(N_SERVOS))

    def step(self, action: np.ndarray) -> ClusterState:
        return self._run_cluster(check_action(action))

    def _run_cluster(self, action: np.ndarray) -> ClusterState:
        twin = self.twin
        targets = action * ACTION_TO_RAD
        twin.set_servo_targets(targets)
        for _ in range(self.timing.n_step):
            twin.step_tick()
            sample = twin.read_sample()
            self._cluster.add(sample)
            self._ticks.append(
                TickRecord(
                    cluster_id=self._cluster_id,
                    t=sample.t,
                    acc=sample.acc,
                    gyro=sample.gyro,
                    vel=sample.vel,
                    quat=sample.quat,
                    foot_force=sample.foot_force,
                    contact=sample.contact,
                    servo_targets=targets,
                )
            )
        state = self._cluster.close(self._cluster_id)
        self._cluster_id += 1
        position = twin.trunk_position().copy()
        state.truth["position"] = position
        state.truth["forward_distance"] = np.array(position[0] - self._start[0])
        state.truth["end_mark_x"] = np.array(twin.end_mark_x)
        return state
