"""One sweep trial: train (resumably) with the existing learners, export ONNX, evaluate.

A trial's directory, DIR/<trial_id>/:

    trial.json        what the trial is (scene, seed, method, budget, ...)
    curve.csv         the training curve (rat_hil.training.curves format; x = sim_time_s)
    checkpoint.pt     the time-cluster learner's checkpoint ("ours", "last"), or
    model.zip, sb3_state.json (+ replay_buffer.pkl for SAC)   an SB3 baseline's checkpoint
    policy.onnx       the deterministic policy with its contract (same format for all methods)
    evaluation.json   rat_hil.sim.evaluation on the trial's scene, seeds from 10000
    result.json       written last: the trial is finished (a finished trial is skipped)
    error.txt         the traceback of the last failed attempt

No Ray here: a trial runs the same in a Ray worker, a test or a plain loop.
"""

from __future__ import annotations

import json
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rat_hil.core.config import DEFAULT_TICK_HZ as TICK_HZ
from rat_hil.sweep.config import CLUSTER_N_STEP, Trial

RESULT = "result.json"
#: Called with (clusters done, clusters of the budget).
Progress = Callable[[int, int], None]


def is_finished(trial_dir: Path) -> bool:
    return (trial_dir / RESULT).is_file()


def _command(trial: Trial) -> str:
    return f"rat-hil sweep (trial {trial.trial_id}, {trial.ticks} ticks)"


def _train_cluster_learner(trial: Trial, out: Path, progress: Progress) -> dict[str, Any]:
    from rat_hil.training.config import TrainConfig
    from rat_hil.training.learner import Trainer

    cfg = TrainConfig(
        **{
            **trial.trainer,
            "terrain": trial.scene,
            "seed": trial.seed,
            "steps": trial.clusters,
            "n_step": trial.n_step,
            "obs_mode": "mean" if trial.method == "ours" else "last",
            "episode_ticks": trial.episode_ticks,
        }
    )
    trainer = Trainer(cfg, out, command=_command(trial))  # resumes from checkpoint.pt
    total = cfg.n_updates * cfg.buffer_size
    progress(trainer.clusters, total)
    trainer.train(on_update=lambda row: progress(int(row["clusters"]), total))
    policy = trainer.export_onnx()

    def finish(evaluation: dict[str, Any] | None) -> None:
        trainer.export_onnx(policy, evaluation=evaluation)

    return {
        "policy": policy,
        "finish": finish,
        "clusters": trainer.clusters,
        "ticks": trainer.clusters * cfg.n_step,
        "wall_s": trainer.wall_s,
        "resumed": trainer.resumed,
    }


def _train_sb3(trial: Trial, out: Path, progress: Progress) -> dict[str, Any]:
    from rat_hil.training.config import TrainConfig
    from rat_hil.training.curves import write_csv
    from rat_hil.training.sb3 import export_sb3_onnx, train_sb3

    method = trial.method.removeprefix("sb3_")
    resumed = (out / "sb3_state.json").is_file()

    def on_progress(ticks: int) -> None:
        progress(ticks, trial.ticks)

    # curve rows at the simulated-time spacing of the cluster learner's updates in this sweep
    buffer = int(trial.trainer.get("buffer_size", TrainConfig.buffer_size))
    window_s = buffer * CLUSTER_N_STEP / TICK_HZ
    res = train_sb3(
        method,
        out,
        terrain=trial.scene,
        seed=trial.seed,
        ticks=trial.ticks,
        episode_ticks=trial.episode_ticks,
        window_s=window_s,
        on_progress=on_progress,
    )
    write_csv(out / "curve.csv", res["rows"])
    policy = out / "policy.onnx"

    def finish(evaluation: dict[str, Any] | None) -> None:
        export_sb3_onnx(
            res["model"], policy, seed=trial.seed, command=_command(trial), evaluation=evaluation
        )

    finish(None)
    return {
        "policy": policy,
        "finish": finish,
        "clusters": res["ticks"],
        "ticks": res["ticks"],
        "wall_s": res["wall_s"],
        "resumed": resumed,
    }


def run_trial(trial: Trial, root: str | Path, progress: Progress | None = None) -> dict[str, Any]:
    """Run one trial to its end in root/<trial_id>; returns (and writes) its result.

    A finished trial returns its stored result at once. Any exception is written to
    error.txt and re-raised, so the caller (a Ray task) reports it as failed.
    """
    out = Path(root) / trial.trial_id
    if is_finished(out):
        return json.loads((out / RESULT).read_text())
    out.mkdir(parents=True, exist_ok=True)
    (out / "trial.json").write_text(json.dumps(trial.as_dict(), indent=2) + "\n")
    report = progress or (lambda done, total: None)
    try:
        result = _run(trial, out, report)
    except BaseException:
        (out / "error.txt").write_text(traceback.format_exc())
        raise
    (out / "error.txt").unlink(missing_ok=True)
    return result


#: curve columns copied into result.json (the report needs nothing else of a trial)
CURVE_KEYS = ("sim_time_s", "ticks", "wall_s", "ep_reward", "ep_forward_velocity_cm_s")


def _run(trial: Trial, out: Path, progress: Progress) -> dict[str, Any]:
    from rat_hil.sim.evaluation import evaluate
    from rat_hil.training.curves import read_csv

    train = _train_cluster_learner if trial.is_cluster_learner else _train_sb3
    trained = train(trial, out, progress)
    evaluation: dict[str, Any] | None = None
    if trial.eval_episodes > 0:
        res = evaluate(
            trained["policy"],
            trial.scene,
            trial.eval_episodes,
            workers=1,
            env_kwargs={"episode_ticks": trial.episode_ticks},
        )
        (out / "evaluation.json").write_text(json.dumps(res.as_dict(), indent=2) + "\n")
        evaluation = res.as_dict(with_episodes=False)
        trained["finish"](evaluation)  # the evaluation goes into the policy's metadata too
    result = {
        **trial.as_dict(),
        "trained_clusters": trained["clusters"],
        "trained_ticks": trained["ticks"],
        "sim_time_s": trained["ticks"] / TICK_HZ,
        "train_wall_s": trained["wall_s"],
        "resumed": trained["resumed"],
        "policy": "policy.onnx",
        "evaluation": evaluation,
        "curve": [{k: row[k] for k in CURVE_KEYS} for row in read_csv(out / "curve.csv")],
    }
    tmp = out / "result.tmp.json"
    tmp.write_text(json.dumps(result, indent=2) + "\n")
    tmp.replace(out / RESULT)  # last: its presence means "finished"
    return result
