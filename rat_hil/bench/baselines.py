"""The paper's Fig. 8 comparison plus the missing ablation, on one simulated-time budget.

    python -m rat_hil.bench.baselines --out RUNS_DIR [--ticks 300000] [--sac-ticks 30000]
        [--seeds 0,1,2] [--methods ours,last,ppo,a2c,sac] [--jobs 2]

Methods, all on the same twin and reward:
    ours  the time-cluster learner (rat_hil.training), N_step = 5, obs "mean" (mean + OR)
    last  the same learner, N_step = 5, obs "last": action held 5 ticks, last tick observed
    ppo, a2c, sac  stable-baselines3 with default hyper-parameters, N_step = 1 (no cluster)

Progress is counted in simulated seconds (ticks / tick rate), so holding an action for 5
ticks is not a free 5x; every method gets the same tick budget, except SAC whose per-step
gradient update makes it ~10x slower in wall-clock (its smaller budget is stated). Each run
ends with an evaluation of its deterministic policy. Writes docs/results/baselines.{md,json}
and docs/results/baselines.png.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from rat_hil.core.config import (
    DEFAULT_EPISODE_TICKS,
    DEFAULT_EVAL_SEED,
    DEFAULT_N_STEP,
    DEFAULT_TICK_HZ,
)

METHODS = ("ours", "last", "ppo", "a2c", "sac")
LABELS = {
    "ours": "ours: time cluster (N_step=5, mean+OR)",
    "last": "ablation: N_step=5, last tick only",
    "ppo": "SB3 PPO (N_step=1)",
    "a2c": "SB3 A2C (N_step=1)",
    "sac": "SB3 SAC (N_step=1)",
}
TICK_HZ = DEFAULT_TICK_HZ


def _run_ours(method: str, seed: int, ticks: int, out: Path, hp: dict[str, Any]) -> dict:
    from rat_hil.training.config import TrainConfig
    from rat_hil.training.learner import Trainer

    cfg = TrainConfig(
        steps=ticks // DEFAULT_N_STEP,
        seed=seed,
        n_step=DEFAULT_N_STEP,
        obs_mode="mean" if method == "ours" else "last",
        n_workers=1,
        **hp,
    )
    trainer = Trainer(cfg, out, command=f"python -m rat_hil.bench.baselines ({method})")
    trainer.train()
    policy = trainer.export_onnx()
    rows = [
        {
            "sim_time_s": r["sim_time_s"],
            "wall_s": r["wall_s"],
            "ep_reward": r["ep_reward"],
            "ep_forward_velocity_cm_s": r["ep_forward_velocity_cm_s"],
        }
        for r in trainer.rows
    ]
    return {"rows": rows, "wall_s": trainer.wall_s, "policy": str(policy)}


def _run_sb3(method: str, seed: int, ticks: int, out: Path) -> dict:
    from rat_hil.training.sb3 import train_sb3

    res = train_sb3(method, out, seed=seed, ticks=ticks)
    res.pop("model")
    res.pop("ticks")
    return res


def _evaluate(method: str, policy: str, episodes: int) -> dict[str, float]:
    from rat_hil.policy.runtime import OnnxPolicy
    from rat_hil.sim.env import RatEnv
    from rat_hil.sim.evaluation import DEFAULT_EVAL_SEED
    from rat_hil.sim.runner import run_episode
    from rat_hil.training.sb3 import Sb3Controller

    if method in ("ours", "last"):
        env = RatEnv(
            "plane", n_step=DEFAULT_N_STEP, obs_mode="mean" if method == "ours" else "last"
        )
        ctrl: Any = OnnxPolicy(policy)
    else:
        env = RatEnv("plane", n_step=1)
        ctrl = Sb3Controller(policy, method)
    eps = [run_episode(env, ctrl, DEFAULT_EVAL_SEED + i) for i in range(episodes)]
    env.close()
    return {
        "eval_forward_velocity_cm_s": float(np.mean([e.mean_forward_velocity_cm_s for e in eps])),
        "eval_distance_m": float(np.mean([e.forward_distance_m for e in eps])),
        "eval_success_rate": float(np.mean([e.success for e in eps])),
        "eval_falls_or_traps": int(sum(e.termination in ("fall", "trap") for e in eps)),
    }


def run_one(job: tuple[str, int, int, str, int, dict[str, Any]]) -> dict[str, Any]:
    method, seed, ticks, out_dir, eval_episodes, hp = job
    out = Path(out_dir) / f"{method}_s{seed}"
    result_file = out / "bench.json"
    if result_file.is_file():  # finished before: the comparison is resumable per run
        return json.loads(result_file.read_text())
    t0 = time.perf_counter()
    if method in ("ours", "last"):
        res = _run_ours(method, seed, ticks, out, hp)
    else:
        res = _run_sb3(method, seed, ticks, out)
    res.update(
        method=method,
        seed=seed,
        ticks=ticks,
        sim_time_s=ticks / TICK_HZ,
        total_wall_s=time.perf_counter() - t0,
    )
    res.update(_evaluate(method, res["policy"], eval_episodes))
    out.mkdir(parents=True, exist_ok=True)
    result_file.write_text(json.dumps(res, indent=2))
    return res


def _band(results: list[dict[str, Any]], key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and min/max over seeds of a curve, on the shortest common grid."""
    n = min(len(r["rows"]) for r in results)
    x = np.array([results[0]["rows"][i]["sim_time_s"] for i in range(n)])
    ys = np.array([[r["rows"][i][key] for i in range(n)] for r in results], dtype=float)
    return x, np.nanmean(ys, 0), np.stack([np.nanmin(ys, 0), np.nanmax(ys, 0)])


def plot(results: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    for method in METHODS:
        runs = [r for r in results if r["method"] == method and r["rows"]]
        if not runs:
            continue
        for ax, key in zip(axes, ("ep_forward_velocity_cm_s", "ep_reward"), strict=True):
            x, mean, band = _band(runs, key)
            # A marker keeps a curve with a single window (SAC's small budget) visible.
            marker = "o" if len(x) < 4 else None
            line = ax.plot(
                x / 60, mean, marker=marker, label=f"{LABELS[method]} ({len(runs)} seeds)"
            )
            if len(runs) > 1:
                ax.fill_between(x / 60, band[0], band[1], alpha=0.2, color=line[0].get_color())
    axes[0].set_ylabel("training episodes: forward velocity (cm/s)")
    axes[1].set_ylabel("training episode reward (N_step=1 runs divided by 5)")
    for ax in axes:
        ax.set_xlabel("simulated time (min)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Plane: mean and min-max band over seeds, equal simulated-time budget")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def table(results: list[dict[str, Any]], n_eval: int) -> str:
    lines = [
        "| method | seeds | simulated time (min) | wall-clock per run (s) | final training "
        "velocity (cm/s) | eval velocity (cm/s) | eval distance (m) | eval success % | "
        "eval falls/traps |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for method in METHODS:
        runs = [r for r in results if r["method"] == method]
        if not runs:
            continue

        def ms(key: str, rs: list[dict[str, Any]] = runs) -> str:
            v = np.array([r[key] for r in rs], float)
            return f"{np.nanmean(v):.2f} ± {np.nanstd(v):.2f}" if len(v) > 1 else f"{v[0]:.2f}"

        for r in runs:
            last = [x["ep_forward_velocity_cm_s"] for x in r["rows"][-3:]]
            r["final_train_velocity_cm_s"] = float(np.nanmean(last)) if last else math.nan
        falls = sum(r["eval_falls_or_traps"] for r in runs)
        lines.append(
            f"| {LABELS[method]} | {len(runs)} | {runs[0]['sim_time_s'] / 60:.0f} | "
            f"{np.mean([r['total_wall_s'] for r in runs]):.0f} | "
            f"{ms('final_train_velocity_cm_s')} | {ms('eval_forward_velocity_cm_s')} | "
            f"{ms('eval_distance_m')} | "
            f"{100 * np.mean([r['eval_success_rate'] for r in runs]):.0f} | {falls} / "
            f"{len(runs) * n_eval} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--out", type=Path, required=True, help="directory for the runs")
    p.add_argument("--ticks", type=int, default=300_000, help="tick budget per run")
    p.add_argument("--sac-ticks", type=int, default=30_000, help="SAC's (smaller) budget")
    p.add_argument("--seeds", default="0,1,2", help="seeds of ours and the ablation")
    p.add_argument("--sb3-seeds", default="0", help="seeds of the SB3 baselines")
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--jobs", type=int, default=2, help="runs in parallel (2 cores: at most 2)")
    p.add_argument("--eval-episodes", type=int, default=5)
    p.add_argument("--hp", default="{}", help="JSON TrainConfig overrides for ours and last")
    p.add_argument("--no-write", action="store_true", help="do not write docs/results")
    args = p.parse_args(argv)
    hp = json.loads(args.hp)
    jobs = []
    for method in args.methods.split(","):
        seeds = args.seeds if method in ("ours", "last") else args.sb3_seeds
        ticks = args.sac_ticks if method == "sac" else args.ticks
        for s in seeds.split(","):
            jobs.append((method, int(s), ticks, str(args.out), args.eval_episodes, hp))
    if args.jobs > 1:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            results = list(pool.map(run_one, jobs))
    else:
        results = [run_one(j) for j in jobs]
    for r in results:
        print(
            f"{r['method']:5s} seed {r['seed']}: eval {r['eval_forward_velocity_cm_s']:.2f} "
            f"cm/s, wall {r['total_wall_s']:.0f} s",
            file=sys.stderr,
        )
    if args.no_write:
        return 0
    from rat_hil.bench.common import RESULTS_DIR, write_result

    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    plot(results, RESULTS_DIR / "baselines.png")
    md = (
        "# Baselines and ablation on the plane (Fig. 8-like)\n\n"
        f"Budget: {args.ticks} ticks = {args.ticks / TICK_HZ / 60:.0f} simulated minutes per "
        f"run; SAC {args.sac_ticks} ticks ({args.sac_ticks / TICK_HZ / 60:.0f} min) because "
        "of its wall-clock cost. Evaluation: deterministic policy, "
        f"{args.eval_episodes} episodes of {DEFAULT_EPISODE_TICKS} ticks from seed "
        f"{DEFAULT_EVAL_SEED}.\n\n"
        "![curves](baselines.png)\n\n" + table(results, args.eval_episodes)
    )
    command = "python -m rat_hil.bench.baselines " + " ".join(argv or sys.argv[1:])
    slim = [{k: v for k, v in r.items()} for r in results]
    write_result("baselines", command, {"runs": slim, "hp": hp}, md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
