"""The state s_t (eq. 6), the reward and the episode loop over a Robot, without gymnasium.

ClusterEpisode is everything RatEnv does except the gymnasium API (spaces, registration,
rendering): deploy runs it on the robot computer, where gymnasium is not needed, and
rat_hil.sim.env wraps it, so training, evaluation and deployment share one state layout.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, TypedDict

import numpy as np

from rat_hil.core.cluster import ClusterState
from rat_hil.core.config import (
    DEFAULT_EPISODE_TICKS,
    DEFAULT_N_STEP,
    DEFAULT_TICK_HZ,
    N_SERVOS,
    RewardConfig,
    TimingConfig,
)
from rat_hil.core.reward import Reward, RewardTerms
from rat_hil.core.state import make_state, truth_view
from rat_hil.robot.base import Robot, check_action

if TYPE_CHECKING:
    from mujoco_twin.params import TwinParams
    from rat_hil.estimation.params import EstimatorParams
    from rat_hil.sim.randomization import Randomization


class EpisodeOptions(TypedDict, total=False):
    """ClusterEpisode's keyword options, for a class that takes them and passes them on
    (rat_hil.sim.env.RatEnv): their defaults and meaning are ClusterEpisode.__init__'s."""

    n_step: int
    obs_mode: str
    tick_hz: float
    episode_ticks: int | None
    reward_config: RewardConfig | None
    reset_noise: float
    robot: Robot | None
    twin_params: TwinParams | None
    randomization: Randomization | None
    estimator_params: EstimatorParams | None


class ClusterEpisode:
    """One step = one time cluster of `n_step` ticks holding one action (RatEnv without gym).

    Observation mode "estimated": the state's velocity, gyro and attitude are the robot's own
    estimate, and so is its reward entry (eq. 6: the robot must compute it at deployment).
    The reward returned to the learner and the termination use the twin's truth when the robot
    has it (SimRobot): a learning signal from the estimate would reward the estimator's errors
    (e.g. a velocity drift) and end episodes on estimated falls. info["reward_source"] says
    which was used.
    """

    def __init__(
        self,
        terrain: str = "plane",
        *,
        n_step: int = DEFAULT_N_STEP,
        obs_mode: str = "mean",
        tick_hz: float = DEFAULT_TICK_HZ,
        episode_ticks: int | None = DEFAULT_EPISODE_TICKS,
        reward_config: RewardConfig | None = None,
        reset_noise: float = 0.02,
        robot: Robot | None = None,
        twin_params: TwinParams | None = None,
        randomization: Randomization | None = None,
        estimator_params: EstimatorParams | None = None,
    ) -> None:
        """`twin_params`: the twin's physical parameters (mujoco_twin.params; None: legacy).
        `randomization`: domain randomisation, new twin parameters drawn at every reset from
        the episode's seed (rat_hil.sim.randomization; None: off). Both need a simulated robot.
        `estimator_params`: the simulated robot's servo model for the estimated observation
        (SimRobot; None: the default). `episode_ticks=None`: no episode limit (never
        truncated; deploy)."""
        if robot is None:
            from rat_hil.robot.sim import SimRobot

            timing = TimingConfig(tick_hz, n_step, obs_mode, episode_ticks)
            robot = SimRobot(
                terrain,
                timing,
                reset_noise=reset_noise,
                twin_params=twin_params,
                estimator_params=estimator_params,
            )
        else:
            info = robot.info
            timing = TimingConfig(info.tick_hz, info.n_step, info.obs_mode, episode_ticks)
            if twin_params is not None:
                self._twin_of(robot).set_params(twin_params)
            if estimator_params is not None:
                raise ValueError(
                    "estimator_params configures a SimRobot this env builds; "
                    "a robot passed in brings its own estimator"
                )
        if randomization is not None:
            self._twin_of(robot)  # refuse a link robot now, not at the first reset
        self.randomization = randomization
        #: the twin parameters of the current episode (None: never set by this env)
        self.twin_params = twin_params
        self.robot = robot
        self.terrain = terrain
        self.timing = timing
        self.reward_config = reward_config or RewardConfig()
        self.reward = Reward(self.reward_config, timing)
        self._prev_action = np.zeros(N_SERVOS)
        self._clusters = 0
        self._rng: np.random.Generator | None = None
        #: the cluster state of the last reset or step (its `truth`: a teacher's input)
        self.last_cluster: ClusterState | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        robot_seed = int(self._episode_rng(seed).integers(0, 2**31 - 1))
        if self.randomization is not None:
            # its own stream of the episode's seed: the start pose draw stays what it was
            self.twin_params = self.randomization.sample(robot_seed)
            self._twin_of(self.robot).set_params(self.twin_params)
        cluster = self.robot.reset(seed=robot_seed)
        self.last_cluster = cluster
        self._prev_action = np.zeros(N_SERVOS)
        self._clusters = 0
        obs = make_state(self._prev_action, 0.0, cluster)
        return obs, self._info(cluster, None, "")

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = check_action(action)
        cluster = self.robot.step(action)
        self.last_cluster = cluster
        terms = self.reward(cluster, action, self._prev_action)
        state_reward = terms.total  # the reward entry of s_t: what the robot can compute
        truth = truth_view(cluster) if self.timing.obs_mode == "estimated" else None
        if truth is not None:
            terms = self.reward(truth, action, self._prev_action)
        self._prev_action = action
        self._clusters += 1
        reached_end = bool(
            "forward_distance" in cluster.truth
            and cluster.truth["position"][0] >= float(cluster.truth["end_mark_x"])
        )
        termination = ""
        if terms.trapped:
            termination = "trap"
        elif terms.fallen:
            termination = "fall"
        elif reached_end:
            termination = "course_end"
        terminated = bool(termination)
        limit = self.timing.episode_clusters
        truncated = not terminated and limit is not None and self._clusters >= limit
        if truncated:
            termination = "time_limit"
        obs = make_state(action, state_reward, cluster)
        info = self._info(cluster, terms, termination)
        info["reward_source"] = "truth" if truth is not None else "state"
        return obs, float(terms.total), terminated, truncated, info

    def _episode_rng(self, seed: int | None) -> np.random.Generator:
        """gymnasium's seeding rule: a seed restarts the stream, None continues it."""
        if seed is not None or self._rng is None:
            self._rng = np.random.default_rng(seed)
        return self._rng

    @staticmethod
    def _twin_of(robot: Robot) -> Any:
        twin = getattr(robot, "twin", None)
        if twin is None:
            raise ValueError("twin parameters and randomisation need a simulated robot (sim)")
        return twin

    def _info(
        self, cluster: ClusterState, terms: RewardTerms | None, termination: str
    ) -> dict[str, Any]:
        info: dict[str, Any] = {
            "cluster_id": cluster.cluster_id,
            "n_air": cluster.n_air,
            "flags": cluster.flags,
            "clusters": self._clusters,
            "sim_time_s": self._clusters * self.timing.cluster_s,
            "termination": termination,
        }
        if "forward_distance" in cluster.truth:
            info["forward_distance_m"] = float(cluster.truth["forward_distance"])
            info["position"] = cluster.truth["position"]
        if terms is not None:
            info["forward_velocity_m_s"] = terms.forward_velocity_m_s
            info["reward_terms"] = {
                "forward": terms.forward,
                "trap": terms.trap,
                "energy": terms.energy,
            }
        return info

    def close(self) -> None:
        self.robot.close()
