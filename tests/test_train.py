"""The time-cluster learner: improvement, determinism, resume, ONNX export, CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from rat_hil.training.config import TrainConfig
from rat_hil.training.learner import ConfigMismatch, Trainer, deterministic_action, policy_score

FAST = {"buffer_size": 512, "epochs": 2, "minibatch": 256, "n_envs": 2, "n_workers": 1}


def test_short_run_improves_return_on_the_plane(tmp_path: Path) -> None:
    # Two full-size updates (2 x 2048 transitions). Training-episode returns are too noisy to
    # compare after so few updates, so the policy is scored before and after with common
    # random numbers (same episode seeds, same exploration noise).
    cfg = TrainConfig(steps=2 * 2048, seed=0, n_envs=2, n_workers=1)
    trainer = Trainer(cfg, tmp_path, resume=False)
    before = policy_score(trainer, clusters=1024)
    trainer.train()
    after = policy_score(trainer, clusters=1024)
    assert len(trainer.rows) == 2
    assert after > before + 0.02, (before, after)


def _weights(t: Trainer) -> np.ndarray:
    return torch.cat([p.detach().flatten() for p in t.model.parameters()]).numpy()


def test_train_is_deterministic_for_a_seed_and_independent_of_workers(tmp_path: Path) -> None:
    runs = []
    for i, workers in enumerate((1, 1, 2)):
        cfg = TrainConfig(steps=512, seed=3, **{**FAST, "n_workers": workers})
        t = Trainer(cfg, tmp_path / str(i), resume=False)
        t.train()
        runs.append(t)
    for other in runs[1:]:
        np.testing.assert_array_equal(_weights(runs[0]), _weights(other))
        np.testing.assert_array_equal(runs[0].rms.mean, other.rms.mean)
        assert runs[0].rows[0]["ep_reward"] == other.rows[0]["ep_reward"]
    t4 = Trainer(TrainConfig(steps=512, seed=4, **FAST), tmp_path / "s4", resume=False)
    t4.train()
    assert not np.array_equal(_weights(runs[0]), _weights(t4))


def test_learning_rate_decays_linearly_to_lr_final(tmp_path: Path) -> None:
    cfg = TrainConfig(steps=3 * 512, seed=0, lr=3e-4, lr_final=0.0, **FAST)
    assert [cfg.lr_at(u) for u in range(3)] == pytest.approx([3e-4, 1.5e-4, 0.0])
    assert TrainConfig(steps=512, **FAST).lr_at(5) == 3e-4  # default: constant
    with pytest.raises(ValueError, match="lr_final"):
        TrainConfig(lr=1e-4, lr_final=1e-3)
    tiny = {**FAST, "buffer_size": 64, "minibatch": 64, "epochs": 1}
    t = Trainer(TrainConfig(steps=2 * 64, seed=0, lr=2e-4, lr_final=1e-4, **tiny), tmp_path)
    t.train()
    assert t.opt.param_groups[0]["lr"] == pytest.approx(1e-4)  # the last update's


def test_target_kl_ends_an_update_at_the_first_minibatch_past_it(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="target_kl"):
        TrainConfig(target_kl=0.0)
    small = {**FAST, "minibatch": 64, "epochs": 4}  # 8 minibatches per epoch, 32 per update
    rows = {}
    for kl in (None, 1e-12, 0.01):
        t = Trainer(TrainConfig(steps=512, seed=0, target_kl=kl, **small), tmp_path / str(kl))
        t.train()
        rows[kl] = t.rows[0]
    # the first minibatch always trains (its KL is 0: the rollout's own policy); a target of
    # 1e-12 stops at the second, so the update's mean KL is that first one's, exactly 0
    assert rows[1e-12]["approx_kl"] == 0.0 < rows[0.01]["approx_kl"]
    assert rows[0.01]["approx_kl"] <= rows[None]["approx_kl"]
    # the same rollout (the same seed, nothing learnt before it), a different update
    assert rows[1e-12]["ep_reward"] == rows[None]["ep_reward"]
    assert rows[1e-12]["policy_loss"] != rows[None]["policy_loss"]


def test_resume_continues_from_the_checkpoint(tmp_path: Path) -> None:
    cfg = TrainConfig(steps=512, seed=1, checkpoint_every=1, **FAST)
    Trainer(cfg, tmp_path).train()
    assert (tmp_path / "checkpoint.pt").is_file()
    assert (tmp_path / "curve.csv").is_file() and (tmp_path / "curve.png").is_file()
    cfg2 = TrainConfig(steps=1024, seed=1, checkpoint_every=1, **FAST)
    t = Trainer(cfg2, tmp_path)
    assert t.resumed and t.update == 1
    t.train()
    assert t.update == 2 and [r["update"] for r in t.rows] == [1, 2]
    assert len((tmp_path / "curve.csv").read_text().strip().splitlines()) == 3
    with pytest.raises(ConfigMismatch, match="seed"):
        Trainer(TrainConfig(steps=1024, seed=2, **FAST), tmp_path)


def test_onnx_export_matches_torch_and_carries_the_contract(tmp_path: Path) -> None:
    t = Trainer(TrainConfig(steps=512, seed=0, **FAST), tmp_path, command="rat-hil train x")
    t.train()
    path = t.export_onnx(evaluation={"success_rate": 0.5})
    model = onnx.load(str(path))
    onnx.checker.check_model(model)
    assert model.opset_import[0].version == 17
    meta = {p.key: p.value for p in model.metadata_props}
    for key in ("training_command", "code_revision", "seed", "n_step", "obs_mode", "tick_hz"):
        assert meta[key]
    assert meta["n_step"] == "5" and meta["obs_mode"] == "mean"
    assert json.loads(meta["evaluation"])["success_rate"] == 0.5
    assert json.loads(meta["rat_hil.contract"])["terrain"] == "plane"  # from the train config
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    (inp,), (out,) = sess.get_inputs(), sess.get_outputs()
    assert (inp.name, out.name) == ("state", "action")
    rng = np.random.default_rng(0)
    states = (rng.normal(size=(16, 23)) * 3).astype(np.float32)
    (actions,) = sess.run(None, {"state": states})
    assert actions.shape == (16, 8) and np.all(np.abs(actions) <= 1.0)
    for s, a in zip(states, actions, strict=True):
        np.testing.assert_allclose(a, deterministic_action(t.model, t.rms, s, 10.0), atol=1e-5)


def test_init_from_an_exported_policy_starts_from_its_actor_and_normaliser(
    tmp_path: Path,
) -> None:
    from rat_hil.policies import shipped_policy

    path = shipped_policy("planks")
    assert path is not None
    t = Trainer(
        TrainConfig(steps=512, seed=0, init_from=str(path), **FAST), tmp_path / "a", resume=False
    )
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    states = (np.random.default_rng(1).normal(size=(16, 23)) * 3).astype(np.float32)
    (actions,) = sess.run(None, {"state": states})
    for s, a in zip(states, actions, strict=True):  # the same policy, before any update
        np.testing.assert_allclose(deterministic_action(t.model, t.rms, s, 10.0), a, atol=1e-5)
    fresh = Trainer(TrainConfig(steps=512, seed=0, **FAST), tmp_path / "b", resume=False)
    np.testing.assert_array_equal(
        t.model.value[0].weight.detach(), fresh.model.value[0].weight.detach()
    )  # critic: fresh
    foreign = tmp_path / "foreign.onnx"
    onnx.save(
        onnx.helper.make_model(
            onnx.helper.make_graph(
                [onnx.helper.make_node("Identity", ["x"], ["y"])],
                "g",
                [onnx.helper.make_tensor_value_info("x", onnx.TensorProto.FLOAT, [1])],
                [onnx.helper.make_tensor_value_info("y", onnx.TensorProto.FLOAT, [1])],
            )
        ),
        foreign,
    )
    with pytest.raises(ValueError, match="not a policy exported by rat-hil"):
        Trainer(
            TrainConfig(steps=512, seed=0, init_from=str(foreign), **FAST),
            tmp_path / "c",
            resume=False,
        )


def test_cli_train_writes_run_dir_and_cli_does_not_import_torch(tmp_path: Path) -> None:
    from rat_hil.cli.main import main

    out = tmp_path / "run"
    rc = main(
        [
            "train",
            "--steps",
            "1024",
            "--buffer",
            "1024",
            "--epochs",
            "1",
            "--minibatch",
            "512",
            "--out",
            str(out),
            "--workers",
            "1",
            "--json",
        ]
    )
    assert rc == 0
    for name in ("checkpoint.pt", "curve.csv", "curve.png", "policy.onnx"):
        assert (out / name).is_file(), name
    code = (
        "import sys; from rat_hil.cli.main import build_parser; build_parser(); "
        "import rat_hil.sim.env, rat_hil.policy.runtime, rat_hil.sim.runner, "
        "rat_hil.sim.evaluation; "
        "assert 'torch' not in sys.modules, 'torch imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
