"""Table-2 evaluation: numbers match a hand-run episode; --json contract; workers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rat_hil.policy.runtime import OnnxPolicy
from rat_hil.sim.env import RatEnv
from rat_hil.sim.evaluation import evaluate
from rat_hil.sim.runner import run_episode


@pytest.fixture(scope="module")
def policy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from rat_hil.training.config import TrainConfig
    from rat_hil.training.learner import Trainer

    out = tmp_path_factory.mktemp("policy")
    cfg = TrainConfig(steps=512, buffer_size=512, epochs=1, minibatch=256, n_workers=1)
    t = Trainer(cfg, out, resume=False)
    t.train()
    return t.export_onnx()


def test_evaluate_matches_a_hand_run_episode(policy: Path) -> None:
    res = evaluate(policy, "plane", episodes=2, seed=123, env_kwargs={"episode_ticks": 300})
    env = RatEnv("plane", episode_ticks=300)
    ctrl = OnnxPolicy(policy)
    hand = [run_episode(env, ctrl, s) for s in (123, 124)]
    env.close()
    assert [e.as_dict() for e in res.episodes] == [h.as_dict() for h in hand]
    assert res.mean_episode_reward == pytest.approx(np.mean([h.episode_reward for h in hand]))
    assert res.mean_forward_velocity_cm_s == pytest.approx(
        np.mean([100 * h.forward_distance_m / h.sim_time_s for h in hand])
    )
    assert res.success_rate == np.mean([h.termination == "course_end" for h in hand])


def test_workers_do_not_change_the_result(policy: Path) -> None:
    kw = {"episode_ticks": 200}
    one = evaluate(policy, "plane", episodes=2, seed=5, env_kwargs=kw)
    two = evaluate(policy, "plane", episodes=2, seed=5, env_kwargs=kw, workers=2)
    assert [e.as_dict() for e in one.episodes] == [e.as_dict() for e in two.episodes]


def test_cli_json(policy: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from rat_hil.cli.main import main

    assert main(["evaluate", str(policy), "--terrain", "plane", "--episodes", "1", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert 0.0 <= d["success_rate"] <= 1.0
    for key in ("mean_episode_reward", "mean_forward_velocity_cm_s", "success_definition"):
        assert key in d
    assert len(d["episodes"]) == 1 and d["episodes"][0]["seed"] == 10_000
    assert d["episodes"][0]["clusters"] > 0


def test_cli_refuses_missing_policy(tmp_path: Path) -> None:
    from rat_hil.cli.main import main

    assert main(["evaluate", str(tmp_path / "nope.onnx"), "--episodes", "1"]) == 2


def test_cli_randomize_draws_a_twin_per_episode(
    policy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`evaluate --randomize FILE`: each episode on the twin its seed draws from FILE (legs
    drawn too), the same episodes as evaluate() with that Randomization; refused with
    --record (the contract keeps the twin's own evaluation) and for a bad file."""
    from dataclasses import replace

    from rat_hil.cli.main import main
    from rat_hil.sim.randomization import DEFAULT_RANGES, Randomization

    ranges = tmp_path / "r.toml"
    ranges.write_text(
        DEFAULT_RANGES.read_text().replace('legs = "legacy"', 'legs = ["legacy", "realistic"]')
    )
    args = ["evaluate", str(policy), "--terrain", "plane", "--episodes", "2", "--seed", "7"]
    assert main([*args, "--json", "--randomize", str(ranges)]) == 0
    d = json.loads(capsys.readouterr().out)
    rand = replace(Randomization.from_toml(), legs=("legacy", "realistic"))
    assert Randomization.from_dict(d["randomization"]) == rand
    api = evaluate(policy, "plane", episodes=2, seed=7, env_kwargs={"randomization": rand})
    nominal = evaluate(policy, "plane", episodes=2, seed=7)
    assert d["episodes"] == [e.as_dict() for e in api.episodes]
    assert d["episodes"] != [e.as_dict() for e in nominal.episodes]
    assert main([*args, "--randomize", str(ranges), "--record"]) == 2
    assert "--record" in capsys.readouterr().err
    (tmp_path / "bad.toml").write_text("[servo]\nkp = [1, 2]\n")
    assert main([*args, "--randomize", str(tmp_path / "bad.toml")]) == 2
    assert "randomisation sections" in capsys.readouterr().err
