"""--init-from a policy that observes less (rat_hil.training.init_map): the learner's first
action is the source's, its extra columns start at zero weight."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from rat_hil.core.config import STATE_SIZE
from rat_hil.core.state import OBS_LAYOUT
from rat_hil.policies import randomized_policy, shipped_policy
from rat_hil.policy.runtime import OnnxPolicy
from rat_hil.sim.env import RatEnv
from rat_hil.sim.privileged import N_PRIVILEGED, PRIVILEGED_LAYOUT
from rat_hil.training.config import TrainConfig
from rat_hil.training.init_map import column_sources, widen_first_layer
from rat_hil.training.learner import Trainer


def _mean(tr: Trainer, obs: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return np.clip(tr.model.mu(tr._norm(np.asarray(obs)[None])).numpy()[0], -1.0, 1.0)


def test_teacher_columns_take_the_truth_of_a_mean_mode_policy() -> None:
    src = column_sources("mean", "estimated", history=0, privileged=True)
    assert len(src) == STATE_SIZE + N_PRIVILEGED
    for name in ("vel_x", "gyro_z", "quat_w"):
        i = OBS_LAYOUT.index(name)
        assert src[i] is None  # the estimate: the source never saw it
        assert src[STATE_SIZE + PRIVILEGED_LAYOUT.index(f"true_{name}")] == i
    assert src[OBS_LAYOUT.index("contact_fl")] == OBS_LAYOUT.index("contact_fl")
    assert src[STATE_SIZE + PRIVILEGED_LAYOUT.index("trunk_height")] is None
    # the same mode: s_t from s_t, the ring at zero weight
    same = column_sources("estimated", "estimated", history=3, privileged=False)
    assert same == [*range(STATE_SIZE), *[None] * (3 * STATE_SIZE)]
    with pytest.raises(ValueError, match="outside"):
        widen_first_layer(np.ones((4, 2)), np.zeros(2), np.ones(2), [0, 5])


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_a_teacher_started_from_the_privileged_policy_acts_as_it_does(
    tmp_path: Path, seed: int
) -> None:
    """On the first cluster of an episode (the same twin state in both envs) the teacher's
    action is the shipped planks policy's; later the s_t reward column differs (the
    estimated mode's reward is the robot's), so only the first is compared."""
    source = shipped_policy("planks")
    cfg = TrainConfig(
        terrain="planks",
        obs_mode="estimated",
        method="teacher",
        steps=64,
        buffer_size=64,
        n_envs=2,
        init_from=str(source),
    )
    tr = Trainer(cfg, tmp_path / "t")
    teacher_env = RatEnv("planks", obs_mode="estimated", privileged=True)
    mean_env = RatEnv("planks", obs_mode="mean")
    obs_t, _ = teacher_env.reset(seed=seed)
    obs_m, _ = mean_env.reset(seed=seed)
    policy = OnnxPolicy(source)
    policy.reset()
    assert np.abs(_mean(tr, obs_t) - policy.act(obs_m)).max() < 1e-5
    teacher_env.close()
    mean_env.close()


def test_a_history_student_started_from_the_randomized_policy_acts_as_it_does(
    tmp_path: Path,
) -> None:
    """K = 3 from the randomised plane policy (s_t alone): the ring has zero weight, so the
    actions equal the source's cluster after cluster, whatever the ring holds."""
    source = randomized_policy("plane")
    cfg = TrainConfig(
        terrain="plane",
        obs_mode="estimated",
        history=3,
        steps=64,
        buffer_size=64,
        n_envs=2,
        init_from=str(source),
    )
    tr = Trainer(cfg, tmp_path / "s")
    env_k = RatEnv("plane", obs_mode="estimated", history=3)
    env_0 = RatEnv("plane", obs_mode="estimated")
    obs_k, _ = env_k.reset(seed=7)
    obs_0, _ = env_0.reset(seed=7)
    policy = OnnxPolicy(source)
    policy.reset()
    for _ in range(20):
        a = policy.act(obs_0)
        assert np.abs(_mean(tr, obs_k) - a).max() < 1e-5
        obs_k, *_ = env_k.step(a)
        obs_0, *_ = env_0.step(a)
    env_k.close()
    env_0.close()


def test_steps_0_saves_the_started_policy_alone(tmp_path: Path) -> None:
    """`rat-hil train --method teacher --steps 0 --init-from P.onnx` writes the started
    teacher (P mapped onto its observation) as its checkpoint, to distil from; 0 steps
    without a policy to start from is refused."""
    source = shipped_policy("stairs")
    cfg = TrainConfig(
        terrain="stairs", obs_mode="estimated", method="teacher", steps=0, init_from=str(source)
    )
    tr = Trainer(cfg, tmp_path / "t0")
    summary = tr.train()
    assert summary["clusters"] == 0 and summary["updates"] == 0
    saved = torch.load(tmp_path / "t0" / "checkpoint.pt", weights_only=False)
    fresh = Trainer(cfg, tmp_path / "again", resume=False)
    assert all(torch.equal(saved["model"][k], v) for k, v in fresh.model.state_dict().items())
    with pytest.raises(ValueError, match="0 only with init_from"):
        TrainConfig(steps=0)
