"""Runs episodes of a controller on an env and summarises them (used by run and evaluate)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from rat_hil.policy.runtime import Controller
from rat_hil.sim.env import RatEnv

#: Called after every cluster with (episode index, obs, reward, info).
ClusterHook = Callable[[int, np.ndarray, float, dict[str, Any]], None]


@dataclass(frozen=True)
class EpisodeSummary:
    seed: int | None
    clusters: int
    sim_time_s: float
    episode_reward: float
    forward_distance_m: float
    mean_forward_velocity_cm_s: float
    termination: str
    success: bool

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def is_success(termination: str) -> bool:
    """An episode succeeds when the robot reaches the scene's end mark without trap or fall.

    The end mark of each scene is defined in mujoco_twin (README: "Courses").
    """
    return termination == "course_end"


def run_episode(
    env: RatEnv,
    controller: Controller,
    seed: int | None,
    *,
    episode: int = 0,
    on_cluster: ClusterHook | None = None,
) -> EpisodeSummary:
    obs, info = env.reset(seed=seed)
    controller.reset()
    total_reward = 0.0
    while True:
        action = controller.act(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        total_reward += reward
        if on_cluster is not None:
            on_cluster(episode, obs, reward, info)
        if terminated or truncated:
            break
    sim_time = float(info["sim_time_s"])
    distance = float(info.get("forward_distance_m", float("nan")))
    return EpisodeSummary(
        seed=seed,
        clusters=int(info["clusters"]),
        sim_time_s=sim_time,
        episode_reward=total_reward,
        forward_distance_m=distance,
        mean_forward_velocity_cm_s=100.0 * distance / sim_time if sim_time > 0 else 0.0,
        termination=str(info["termination"]),
        success=is_success(str(info["termination"])),
    )
