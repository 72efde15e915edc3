"""The gymnasium env on the twin: spaces, env checker, seed determinism, N_step modes."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mujoco_twin
import rat_hil
from rat_hil.sim.env import OBS_LAYOUT, RatEnv


@pytest.mark.parametrize("terrain", mujoco_twin.SCENES)
def test_make_every_terrain(terrain: str) -> None:
    env = gym.make(rat_hil.ENV_ID, terrain=terrain)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.shape == (23,)
    assert env.observation_space.dtype == np.float32
    assert env.action_space.shape == (8,)
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    assert obs.shape == (23,) and obs.dtype == np.float32
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert np.isfinite(reward) and np.all(np.isfinite(obs))
    env.close()


def test_env_checker_passes() -> None:
    env = RatEnv("plane")
    check_env(env, skip_render_check=True)
    env.close()


def rollout(seed: int, n: int = 40) -> tuple[np.ndarray, list[float]]:
    env = RatEnv("plane")
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    observations, rewards = [obs], []
    for _ in range(n):
        obs, r, *_ = env.step(env.action_space.sample())
        observations.append(obs)
        rewards.append(r)
    env.close()
    return np.array(observations), rewards


def test_seed_determinism() -> None:
    a_obs, a_rew = rollout(7)
    b_obs, b_rew = rollout(7)
    np.testing.assert_array_equal(a_obs, b_obs)
    assert a_rew == b_rew
    c_obs, _ = rollout(8)
    assert not np.array_equal(a_obs, c_obs)  # reset noise depends on the seed


def test_state_layout_follows_eq6() -> None:
    env = RatEnv("plane")
    env.reset(seed=0)
    action = np.linspace(-0.5, 0.5, 8)
    obs, reward, *_ = env.step(action)
    assert len(OBS_LAYOUT) == 23
    np.testing.assert_allclose(obs[:8], action, atol=1e-7)
    assert obs[8] == pytest.approx(reward, abs=1e-6)
    assert set(np.unique(obs[19:23])) <= {0.0, 1.0}
    env.close()


@pytest.mark.parametrize(("n_step", "mode"), [(1, "mean"), (5, "last"), (3, "mean")])
def test_cluster_length_and_mode_are_configurable(n_step: int, mode: str) -> None:
    env = RatEnv("plane", n_step=n_step, obs_mode=mode)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(8))
    assert env.robot.ticks()[-1].cluster_id == 1
    assert sum(1 for t in env.robot.ticks() if t.cluster_id == 1) == n_step
    assert env.timing.episode_clusters == 2000 // n_step
    assert info["sim_time_s"] == pytest.approx(n_step / 60)
    env.close()


def test_episode_truncates_at_e_ts_ticks() -> None:
    env = RatEnv("plane", episode_ticks=50)
    env.reset(seed=0)
    for i in range(10):
        _, _, terminated, truncated, info = env.step(np.zeros(8))
        assert not terminated
        assert truncated == (i == 9)
    assert info["termination"] == "time_limit"
    env.close()


def test_bad_action_is_refused() -> None:
    env = RatEnv("plane")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(7))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.full(8, np.nan))
    env.close()
