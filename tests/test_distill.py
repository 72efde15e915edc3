"""Teacher and student (issue 29 item 1), on tiny budgets: the privileged observation, a
teacher that is never exported, DAgger distillation that brings the student's actions to
the teacher's on its own rollouts, and a student that exports with its history."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from rat_hil.core.config import STATE_SIZE
from rat_hil.sim.env import RatEnv
from rat_hil.sim.privileged import AHEAD_M, N_PRIVILEGED, PRIVILEGED_LAYOUT
from rat_hil.training.config import TrainConfig
from rat_hil.training.distill import DistillConfig, Distiller, Teacher, action_error
from rat_hil.training.learner import Trainer

HISTORY = 2


def test_privileged_observation_is_the_twins_truth() -> None:
    env = RatEnv("stairs", obs_mode="estimated", privileged=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (STATE_SIZE + N_PRIVILEGED,) == env.observation_space.shape
    for _ in range(4):
        obs, *_ = env.step(np.zeros(8))
    p = dict(zip(PRIVILEGED_LAYOUT, obs[STATE_SIZE:].tolist(), strict=True))
    truth = env.last_cluster.truth  # type: ignore[union-attr]
    np.testing.assert_allclose(
        [p["true_vel_x"], p["true_vel_y"], p["true_vel_z"]], truth["vel"], rtol=1e-6
    )
    assert 0.03 < p["trunk_height"] < 0.08  # standing on the flat start
    assert sum(p[f"force_{f}"] for f in ("fl", "fr", "rl", "rr")) > 1.0  # it stands on them
    # the stairs' first step is ahead: the ground rises there, relative to the trunk
    dz = [p[f"terrain_dz_{round(d * 100)}cm"] for d in AHEAD_M]
    assert dz[0] == pytest.approx(-p["trunk_height"], abs=1e-3) and dz[-1] > dz[0] + 0.005
    env.close()


def _teacher(out: Path, seed: int, gain: float = 15.0) -> Path:
    """A teacher checkpoint whose actions depend on its whole observation: an untrained
    teacher network (its normaliser fitted to a rollout, its output layer scaled up so that
    the actions span a useful range) -- distillation must copy whatever the teacher does."""
    cfg = TrainConfig(
        terrain="plane",
        obs_mode="estimated",
        method="teacher",
        seed=seed,
        steps=64,
        buffer_size=64,
        n_envs=2,
        episode_ticks=600,
    )
    tr = Trainer(cfg, out, resume=False)
    env = tr.env_fn()
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    seen = [obs]
    for _ in range(200):
        obs, _, term, trunc, _ = env.step(rng.uniform(-0.3, 0.3, 8))
        seen.append(obs)
        if term or trunc:
            obs, _ = env.reset(seed=seed + 1)
    env.close()
    tr.rms.update(np.array(seen))
    with torch.no_grad():
        tr.model.mu[-1].weight.mul_(gain)
    return tr.save_checkpoint()


def test_a_teacher_is_never_exported(tmp_path: Path) -> None:
    from rat_hil.policy.onnx_interface import ExportError
    from rat_hil.training.export import export_checkpoint

    path = _teacher(tmp_path / "t", 0)
    tr = Trainer(
        TrainConfig(
            terrain="plane", obs_mode="estimated", method="teacher", steps=64, buffer_size=64
        ),
        tmp_path / "t2",
    )
    with pytest.raises(ValueError, match="never exported"):
        tr.export_onnx()
    with pytest.raises(ExportError, match="privileged teacher"):
        export_checkpoint(path, tmp_path / "t.onnx")
    assert not (tmp_path / "t.onnx").exists()
    with pytest.raises(ValueError, match="distilled from a teacher"):
        Trainer(TrainConfig(method="student"), tmp_path / "s")


NOISE = 0.3  # exploration of the DAgger rollouts and of the measurement's: states that vary


def _distil_and_measure(tmp_path: Path, seed: int) -> tuple[dict, dict]:
    teacher_path = _teacher(tmp_path / f"t{seed}", seed)
    d = Distiller(
        teacher_path,
        tmp_path / f"s{seed}",
        history=HISTORY,
        seed=seed,
        n_envs=4,
        dcfg=DistillConfig(rounds=4, clusters_per_round=512, epochs=30, minibatch=64, noise=NOISE),
    )
    teacher = Teacher(teacher_path)
    held_out = [1000 + seed, 2000 + seed]  # never a training reset seed
    before = action_error(d.student_act, teacher, d.env_fn, HISTORY, held_out, 100, NOISE)
    d.distill()
    after = action_error(d.student_act, teacher, d.env_fn, HISTORY, held_out, 100, NOISE)
    return before, after


def test_distillation_brings_the_student_to_the_teacher(tmp_path: Path) -> None:
    """On a tiny budget (4 DAgger rounds of 512 clusters), the student's action error
    against the teacher, each measured on the student's own rollouts from held-out seeds,
    falls on every one of 4 seeds to at most 65 % of the untrained student's and below 70 %
    of the teacher's action variance on those states (it learns how the teacher's action
    depends on the state, not only its mean); over the seeds to at most 55 % on average.
    Measured: 32-49 % (mean 41 %) and 32-51 % of the variance."""
    ratios = []
    for seed in range(4):
        before, after = _distil_and_measure(tmp_path, seed)
        assert after["mse"] <= 0.65 * before["mse"], (seed, before, after)
        assert after["mse"] <= 0.7 * after["teacher_var"], (seed, after)
        ratios.append(after["mse"] / before["mse"])
    assert np.mean(ratios) <= 0.55, ratios


def test_student_exports_with_history_and_fine_tunes(tmp_path: Path) -> None:
    from rat_hil.policy.runtime import OnnxPolicy

    teacher_path = _teacher(tmp_path / "t", 5)
    d = Distiller(
        teacher_path,
        tmp_path / "s",
        history=HISTORY,
        seed=5,
        n_envs=2,
        dcfg=DistillConfig(rounds=1, clusters_per_round=32, epochs=1),
    )
    d.distill()
    policy = OnnxPolicy(d.export_onnx())
    c = policy.contract
    assert c is not None and c.history_len == HISTORY and c.obs_mode == "estimated"
    # deployable: only the robot's own sources, no twin truth
    assert not any(v.startswith("twin:") for v in c.sources().values())
    assert len(c.obs_mean or ()) == STATE_SIZE * (1 + HISTORY)  # no privileged entry
    # the RL fine-tune starts from the student's weights (the time-cluster learner)
    ft = Trainer(
        TrainConfig(
            terrain="plane",
            obs_mode="estimated",
            history=HISTORY,
            init_from=str(tmp_path / "s" / "checkpoint.pt"),
        ),
        tmp_path / "ft",
    )
    for k, v in d.model.mu.state_dict().items():
        assert torch.equal(ft.model.mu.state_dict()[k], v), k


def test_cli_trains_a_teacher_then_a_student(tmp_path: Path) -> None:
    from rat_hil.cli.main import main

    t, s = tmp_path / "teacher", tmp_path / "student"
    assert (
        main(
            [
                "train",
                "--method",
                "teacher",
                "--obs-mode",
                "estimated",
                "--steps",
                "64",
                "--buffer",
                "64",
                "--out",
                str(t),
                "--json",
            ]
        )
        == 0
    )
    assert (t / "checkpoint.pt").is_file() and not (t / "policy.onnx").exists()
    assert (
        main(
            [
                "train",
                "--method",
                "student",
                "--teacher",
                str(t / "checkpoint.pt"),
                "--history",
                str(HISTORY),
                "--steps",
                "64",
                "--dagger-rounds",
                "2",
                "--out",
                str(s),
                "--json",
            ]
        )
        == 0
    )
    assert (s / "policy.onnx").is_file() and (s / "distill.json").is_file()
    assert (
        main(["train", "--method", "student", "--steps", "64", "--out", str(tmp_path / "x")]) == 2
    )


def test_teacher_eval_runs_a_teacher_like_evaluate_runs_a_policy(tmp_path: Path) -> None:
    """python -m rat_hil.training.teacher_eval: evaluate's seeds and success definition, the
    same episodes on 1 or 2 workers, and a checkpoint that is not a teacher refused."""
    from rat_hil.training.teacher_eval import evaluate_teacher

    path = _teacher(tmp_path / "t", 0)
    one = evaluate_teacher(path, "plane", episodes=2)
    two = evaluate_teacher(path, "plane", episodes=2, workers=2)
    assert [e.seed for e in one.episodes] == [10000, 10001]
    assert one.as_dict() == two.as_dict()
    assert all(e.clusters > 0 and e.termination for e in one.episodes)
    student = Trainer(TrainConfig(terrain="plane", steps=64, buffer_size=64), tmp_path / "p")
    student.save_checkpoint()
    with pytest.raises(ValueError, match="not a teacher"):
        evaluate_teacher(tmp_path / "p" / "checkpoint.pt", "plane", episodes=1)


def test_student_envs_are_the_teachers_unless_asked(tmp_path: Path) -> None:
    """`rat-hil train --method student` distils on the teacher's envs; with --profile, --twin
    or --randomize on the ones asked for (a student for one robot's twin), recorded in its
    contract, never silently ignored."""
    import json

    import onnx

    from rat_hil.cli.main import main
    from rat_hil.core.config import PROFILE_KEY
    from rat_hil.sim.randomization import Randomization

    teacher = _teacher(tmp_path / "t", 0)  # the nominal legacy twin, no randomisation
    base = ["train", "--method", "student", "--teacher", str(teacher), "--history", "1"]
    tiny = ["--steps", "32", "--dagger-rounds", "1", "--envs", "2", "--json"]

    def metadata(out: str, *extra: str) -> dict[str, str]:
        assert main([*base, *extra, *tiny, "--out", str(tmp_path / out)]) == 0
        model = onnx.load(str(tmp_path / out / "policy.onnx"), load_external_data=False)
        return {p.key: p.value for p in model.metadata_props}

    meta = metadata("teachers")
    assert meta[PROFILE_KEY] == "legacy" and not meta.get("randomization")
    meta = metadata("realistic", "--profile", "realistic")
    assert meta[PROFILE_KEY] == "realistic" and not meta.get("randomization")
    ranges = Path(__file__).resolve().parents[1] / "rat_hil/training/randomization.toml"
    meta = metadata("drawn", "--randomize", str(ranges))
    want = json.loads(Randomization.from_toml(ranges).to_json())
    assert json.loads(meta["randomization"]) == want
