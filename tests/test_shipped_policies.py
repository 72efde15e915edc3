"""Each shipped policy loads, matches the env's shapes and contract, and walks forward."""

from __future__ import annotations

import json

import numpy as np
import onnx
import pytest

import mujoco_twin
from rat_hil.env import RatEnv
from rat_hil.evaluation import policy_env_kwargs
from rat_hil.policies import shipped_policy
from rat_hil.policy import OnnxPolicy
from rat_hil.runner import run_episode

#: episodes per scene, how many must make 2 cm, and their length (10 s)
WALK_EPISODES, WALK_MIN_OK, WALK_TICKS = 5, 4, 600


@pytest.mark.parametrize("terrain", mujoco_twin.SCENES)
def test_shipped_policy_loads_and_walks_forward(terrain: str) -> None:
    path = shipped_policy(terrain)
    assert path is not None, f"no shipped policy for {terrain}"
    assert path.stat().st_size < 200_000  # small: a 64x64 MLP is ~30 kB
    model = onnx.load(str(path))
    onnx.checker.check_model(model)
    meta = {p.key: p.value for p in model.metadata_props}
    assert meta["training_command"].startswith("rat-hil train")
    assert f"--terrain {terrain}" in meta["training_command"]
    assert meta["code_revision"] and meta["seed"]
    evaluation = json.loads(meta["evaluation"])
    assert evaluation["terrain"] == terrain and evaluation["n_episodes"] == 50
    policy = OnnxPolicy(path)
    env = RatEnv(terrain, episode_ticks=WALK_TICKS, **policy_env_kwargs(path))
    obs, _ = env.reset(seed=0)
    action = policy.act(obs)
    assert obs.shape == env.observation_space.shape and action.shape == env.action_space.shape
    # Chaotic physics: several episodes, most of which must walk (a MuJoCo release moves
    # single episodes; see docs/releases.md).
    summaries = [run_episode(env, policy, seed=10_000 + k) for k in range(WALK_EPISODES)]
    env.close()
    assert all(np.isfinite(s.episode_reward) for s in summaries)
    walked = [s.forward_distance_m > 0.02 for s in summaries]
    assert sum(walked) >= WALK_MIN_OK, [(s.termination, s.forward_distance_m) for s in summaries]
