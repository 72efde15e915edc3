"""Each shipped policy loads, matches the env's shapes and contract, and walks forward; each
randomised and deployable policy also passes a short robustness smoke run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
import pytest

import mujoco_twin
from mujoco_twin.params import PROFILES
from rat_hil.bench.robustness import base_profile, condition_params
from rat_hil.core.config import DEFAULT_EVAL_SEED
from rat_hil.policies import randomized_policy, shipped_policy
from rat_hil.policy.runtime import OnnxPolicy
from rat_hil.sim.env import RatEnv
from rat_hil.sim.evaluation import evaluate, policy_env_kwargs
from rat_hil.sim.randomization import Randomization
from rat_hil.sim.runner import run_episode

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


#: the smoke run of a randomised policy: conditions, episodes each, how many must make
#: SMOKE_MIN_M in SMOKE_TICKS (10 s) without a fall, so a policy that stands or falls fails.
#: Measured (MuJoCo 4.1.0): 4 or 5 of 5 on every scene and condition (most reach the end
#: mark, 0.6-1.2 m; planks and uphill have a time-out at 0.33 m), a margin of one episode.
SMOKE_CONDITIONS = ("nominal", "combined")
SMOKE_EPISODES, SMOKE_MIN_OK, SMOKE_TICKS, SMOKE_MIN_M = 5, 3, 600, 0.20


def smoke_run(path: Path, terrain: str) -> None:
    """SMOKE_CONDITIONS on the robustness bench's first seeds (10000, ...): chaotic physics,
    so SMOKE_MIN_OK of SMOKE_EPISODES must walk SMOKE_MIN_M without a fall."""
    for condition in SMOKE_CONDITIONS:
        params = condition_params(condition, PROFILES[base_profile(path)])
        # the robustness bench's seeds (10000, ...), a few of them: chaotic physics
        summaries = evaluate(
            path,
            terrain,
            SMOKE_EPISODES,
            DEFAULT_EVAL_SEED,
            env_kwargs={"twin_params": params, "episode_ticks": SMOKE_TICKS},
        ).episodes
        ok = [s.forward_distance_m >= SMOKE_MIN_M and s.termination != "fall" for s in summaries]
        assert sum(ok) >= SMOKE_MIN_OK, (
            condition,
            [(s.termination, round(s.forward_distance_m, 3)) for s in summaries],
        )


@pytest.mark.parametrize("terrain", mujoco_twin.SCENES)
def test_randomized_policy_is_deployable_and_passes_a_robustness_smoke_run(terrain: str) -> None:
    path = randomized_policy(terrain)
    assert path is not None, f"no rat_hil/policies/randomized/{terrain}.onnx"
    meta = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    assert "--randomize" in meta["training_command"]
    # trained on the shipped ranges (rat_hil/training/randomization.toml), recorded
    assert json.loads(meta["randomization"]) == Randomization.from_toml().as_dict()
    sources = json.loads(meta["obs_sources"])
    assert not any("twin" in v for v in sources.values()), sources  # only what a robot has
    assert json.loads(meta["evaluation"])["n_episodes"] == 50
    smoke_run(path, terrain)


@pytest.mark.parametrize("terrain", mujoco_twin.SCENES)
def test_deployable_set_observes_what_a_robot_has_with_its_history(terrain: str) -> None:
    """rat_hil/policies/deployable/: a student of a privileged teacher (issue 29), its
    history in the contract, trained under randomization_deploy.toml, only the robot's own
    signals; the same smoke run as the randomised set."""
    from rat_hil.core.contract import PolicyContract
    from rat_hil.policies import deployable_policy
    from rat_hil.sim.randomization import DEFAULT_RANGES

    path = deployable_policy(terrain)
    assert path is not None, f"no rat_hil/policies/deployable/{terrain}.onnx"
    meta = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    assert "--method student" in meta["training_command"]
    contract = PolicyContract.from_metadata(meta)
    assert contract is not None and contract.history_len == 3
    assert (
        json.loads(meta["randomization"])
        == Randomization.from_toml(DEFAULT_RANGES.with_name("randomization_deploy.toml")).as_dict()
    )
    sources = json.loads(meta["obs_sources"])
    assert not any("twin" in v for v in sources.values()), sources  # only what a robot has
    assert json.loads(meta["evaluation"])["n_episodes"] == 50
    smoke_run(path, terrain)
