"""A teacher's Table 2 numbers: its deterministic action on the nominal twin.

    python -m rat_hil.training.teacher_eval TEACHER/checkpoint.pt [--terrain T] [--episodes 50]

A teacher (`rat-hil train --method teacher`) observes the twin's truth, so it is never
exported as ONNX and `rat-hil evaluate` cannot run it. This runs it like `evaluate` runs an
exported policy: the same env settings (its n_step, observation mode and tick rate, the
nominal legacy twin, no randomisation), the same seeds (10000, 10001, ...), the Gaussian mean,
and the same success definition; its numbers stand beside the student's and the time-cluster
learner's in docs/results/learning.md.
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from rat_hil.sim.evaluation import DEFAULT_EVAL_SEED, EvaluationResult
from rat_hil.sim.runner import EpisodeSummary
from rat_hil.training.distill import Teacher


class TeacherController:
    """The runner's controller interface over a teacher checkpoint."""

    def __init__(self, checkpoint: str | Path) -> None:
        self.teacher = Teacher(checkpoint)

    def reset(self) -> None:
        pass  # a teacher has no history: its action is a function of this cluster's obs

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.teacher.act(np.asarray(obs, np.float32)[None])[0]


def _episode(args: tuple[str, str, int]) -> EpisodeSummary:
    from rat_hil.sim.env import RatEnv
    from rat_hil.sim.evaluation import profile_env_kwargs
    from rat_hil.sim.runner import run_episode

    checkpoint, terrain, seed = args
    controller = TeacherController(checkpoint)
    cfg = controller.teacher.cfg
    env = RatEnv(  # on the twin it trained on, as evaluate runs a policy
        terrain,
        n_step=cfg.n_step,
        obs_mode=cfg.obs_mode,
        tick_hz=cfg.tick_hz,
        privileged=True,
        **profile_env_kwargs(cfg.profile),
    )
    try:
        return run_episode(env, controller, seed)
    finally:
        env.close()


def evaluate_teacher(
    checkpoint: str | Path,
    terrain: str | None = None,
    episodes: int = 50,
    seed: int = DEFAULT_EVAL_SEED,
    workers: int = 1,
) -> EvaluationResult:
    """Episodes with seeds seed, seed+1, ... (the default: the teacher's own scene); the
    results do not depend on workers."""
    from rat_hil.core.provenance import portable_path

    terrain = terrain or Teacher(checkpoint).cfg.terrain
    result = EvaluationResult(terrain, portable_path(checkpoint), seed)
    tasks = [(str(checkpoint), terrain, seed + i) for i in range(episodes)]
    if workers <= 1:
        result.episodes.extend(map(_episode, tasks))
    else:
        # spawned, not forked: a fork after torch has run its thread pool here can deadlock
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            result.episodes.extend(pool.map(_episode, tasks))  # map keeps the seed order
    return result


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("checkpoint", type=Path, help="a teacher's checkpoint.pt")
    p.add_argument("--terrain", default=None, help="scene (default: the teacher's)")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--seed", type=int, default=DEFAULT_EVAL_SEED)
    p.add_argument("--workers", type=int, default=1, help="episodes in parallel processes")
    args = p.parse_args(argv)
    try:
        r = evaluate_teacher(args.checkpoint, args.terrain, args.episodes, args.seed, args.workers)
    except (ValueError, FileNotFoundError) as exc:
        p.error(str(exc))
    print(json.dumps(r.as_dict(with_episodes=False), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
