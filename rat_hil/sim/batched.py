"""RatEnv.step of many twin envs at once: the single env's arithmetic, vectorised over the envs.

rat_hil.training.batch steps its envs in groups (one per thread). A group whose envs are all
plain RatEnvs on a SimRobot (`batchable`) goes through BatchedEnvs, which splits a step in
three like mujoco_twin.batch.TwinBatch:
  begin(actions)   check_action, the servo targets and the block inputs of every twin;
  run(i, runner)   env i's physics (one mujoco.rollout call, without the GIL);
  end()            the readings and IMU model (TwinBatch.end), the C estimator of every env in
                   one call (ratfw_host_est_step_batch, without the GIL), the commanded angles
                   (ratfw_host_servo_map_batch), the time clusters (close_clusters), the reward
                   of every cluster (reward_batch), termination and the state s_t.
Each is the single env's code path element by element (the same numpy operations on the same
values, the same C functions), and every env object is left as its own step would leave it
(twin, estimator, filters, cluster id, tick history, last_cluster, the episode's counters):
resets, the history ring and the privileged features run the single env's code on it. The
transitions are the single env's bit for bit (tests/test_batch.py).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mujoco_twin.batch import TwinBatch
from mujoco_twin.batch import batchable as twins_batchable
from rat_hil.core.cluster import close_clusters
from rat_hil.core.config import N_SERVOS
from rat_hil.core.reward import reward_batch
from rat_hil.robot.sim import ACTION_TO_RAD, SimRobot, firmware_angles_batch
from rat_hil.sim.env import RatEnv

#: what one env's step gives back: (obs, reward, terminated, truncated, info); info only for
#: an episode's last step (what the runner's episode record reads), else None
EnvStep = tuple[np.ndarray, float, bool, bool, "dict[str, Any] | None"]


def batchable(envs: list[Any]) -> bool:
    """Whether BatchedEnvs computes these envs' steps as their own step() would: plain
    RatEnvs on plain SimRobots (nothing overridden on them), one timing and reward."""
    if not envs or any(type(e) is not RatEnv for e in envs):
        return False
    robots = [e.robot for e in envs]
    if any(
        type(r) is not SimRobot or {"commanded_angles", "_run_cluster"} & vars(r).keys()
        for r in robots
    ):
        return False
    if any({"step", "reset"} & vars(e).keys() for e in envs):
        return False
    twins = [r.twin for r in robots]
    if not twins_batchable(twins) or any("step_ticks" in vars(t) for t in twins):
        return False
    e0 = envs[0]
    return all(
        e.timing == e0.timing
        and e.reward_config == e0.reward_config
        and e.reward.trap_clusters == e0.reward.trap_clusters
        and r.estimated == robots[0].estimated
        for e, r in zip(envs, robots, strict=True)
    )


class BatchedEnvs:
    """The steps of a group of envs (batchable) as one computation."""

    def __init__(self, envs: list[RatEnv]) -> None:
        if not batchable(envs):
            raise ValueError("BatchedEnvs needs plain RatEnvs on SimRobots of one timing")
        self.envs = list(envs)
        self.robots: list[SimRobot] = [e.robot for e in envs]  # type: ignore[misc]
        self.timing = envs[0].timing
        self.k = self.timing.n_step
        self.estimated = self.robots[0].estimated
        self.twins = TwinBatch([r.twin for r in self.robots], self.k)
        self._actions: np.ndarray | None = None

    def begin(self, actions: np.ndarray) -> None:
        """check_action of every env's action (g, 8) and its twin's block inputs."""
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (len(self.envs), N_SERVOS):
            raise ValueError(f"actions must be ({len(self.envs)}, {N_SERVOS}), got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"action contains NaN or inf: {a[~np.isfinite(a).all(axis=1)][0]}")
        a = np.minimum(np.maximum(a, -1.0), 1.0)
        self._actions = a
        self._targets = a * ACTION_TO_RAD
        self.twins.begin(self._targets)

    def run(self, i: int, runner: Any = None) -> None:
        """Env i's physics (its twin's run_block)."""
        self.twins.run(i, runner)

    def end(self) -> list[EnvStep]:
        """Every env's step result, its objects updated as its own step() leaves them."""
        assert self._actions is not None, "begin() first"
        a, targets, self._actions = self._actions, self._targets, None
        robots = self.robots
        b = self.twins.end()
        ids = [r._cluster_id for r in robots]
        truth: list[Any] | None = None
        if self.estimated:
            assert b.imu_acc is not None and b.imu_gyro is not None
            truth, truth_mean, _ = close_clusters(
                [r._truth_cluster for r in robots],  # type: ignore[misc]
                ids,
                b.vel,
                b.gyro,
                b.quat,
                b.contact,
            )
            from rat_hil.estimation.c_estimator import step_ticks_batch

            acc, gyro = b.imu_acc, b.imu_gyro
            vel, est_gyro, quat = step_ticks_batch(
                [r._estimator for r in robots],  # type: ignore[misc]
                acc,
                gyro,
                b.contact,
                firmware_angles_batch(a),
            )
        else:
            acc, gyro, vel, quat = b.acc, b.gyro, b.vel, b.quat
            est_gyro = gyro
        states, mean, ors = close_clusters(
            [r._cluster for r in robots], ids, vel, est_gyro, quat, b.contact
        )
        force = b.foot_force.mean(axis=1)
        start = np.stack([r._start for r in robots])
        position = np.stack([r.twin.data.site_xpos[r.twin._imu] for r in robots])  # trunk_position
        distance = position[:, 0] - start[:, 0]
        for i, (r, state) in enumerate(zip(robots, states, strict=True)):
            block = (acc[i], gyro[i], vel[i], quat[i], b.foot_force[i], b.contact[i])
            r._tick_blocks.append((ids[i], b.t[i], *block, targets[i]))  # its tick history
            r._cluster_id += 1
            t = state.truth
            if truth is not None:
                tr = truth[i]
                t["vel"], t["gyro"], t["quat"] = tr.vel, tr.gyro, tr.quat
            t["position"] = position[i]
            t["forward_distance"] = distance[i, ...]  # a 0-d array, as np.array(x - x0)
            t["end_mark_x"] = np.array(r.twin.end_mark_x)
            t["foot_force"] = force[i]
        # ClusterEpisode.step: the reward entry of s_t from the robot's state, the learner's
        # reward and termination from the twin's truth (estimated), in one reward batch
        envs, g = self.envs, len(self.envs)
        prev = np.stack([e._prev_action for e in envs])
        n_air = np.array([s.n_air for s in states])
        values = mean if truth is None else np.concatenate([mean, truth_mean])
        rows = 1 if truth is None else 2
        terms = reward_batch(
            envs[0].reward,
            values[:, 0:3],
            values[:, 6:10],
            np.tile(n_air, rows),
            np.tile(a, (rows, 1)),
            np.tile(prev, (rows, 1)),
        )
        total = terms.total
        obs = np.empty((g, 23), np.float32)  # make_state
        obs[:, :N_SERVOS] = a
        obs[:, N_SERVOS] = total[:g]
        obs[:, 9:19] = mean
        obs[:, 19:23] = ors
        learner = total[g:] if truth is not None else total
        return self._episodes(
            a,
            states,
            obs,
            learner.tolist(),
            terms.trapped[-g:].tolist(),
            terms.fallen[-g:].tolist(),
            (position[:, 0] >= np.array([r.twin.end_mark_x for r in robots])).tolist(),
        )

    def _episodes(
        self,
        a: np.ndarray,
        states: list[Any],
        obs: np.ndarray,
        reward: list[float],
        trapped: list[bool],
        fallen: list[bool],
        reached_end: list[bool],
    ) -> list[EnvStep]:
        """ClusterEpisode.step's bookkeeping (and RatEnv.step's observation) for every env."""
        limit = self.timing.episode_clusters
        out: list[EnvStep] = []
        for i, (env, state) in enumerate(zip(self.envs, states, strict=True)):
            env.last_cluster = state
            env._prev_action = a[i]
            env._clusters += 1
            termination = ""
            if trapped[i]:
                termination = "trap"
            elif fallen[i]:
                termination = "fall"
            elif reached_end[i]:
                termination = "course_end"
            terminated = bool(termination)
            truncated = not terminated and limit is not None and env._clusters >= limit
            if truncated:
                termination = "time_limit"
            o = obs[i]
            if env.history is not None or env.privileged:
                o = env._extended(o)
            info = None
            if terminated or truncated:  # what ClusterEpisode._info says (the runner's record)
                info = {
                    "clusters": env._clusters,
                    "sim_time_s": env._clusters * self.timing.cluster_s,
                    "termination": termination,
                    "forward_distance_m": float(state.truth["forward_distance"]),
                }
            out.append((o, reward[i], terminated, truncated, info))
        return out
