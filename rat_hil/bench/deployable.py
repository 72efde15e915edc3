"""The first deployable policy: the plane policy trained on the estimated observation.

    python -m rat_hil.bench.deployable [--episodes 50] [--seed 10000]

Evaluates on the twin, the same seeds for every row (Table 2's protocol, docs/learning.md):

- the shipped plane policy (rat_hil/policies/plane.onnx) on its own, privileged observation
  (the twin's velocimeter and absolute pose);
- the same policy fed the estimated observation (the on-board estimator on the IMU model):
  what changes when the privileged numbers are taken away;
- rat_hil/policies/estimated/plane.onnx, trained with the estimator in the loop, on the
  estimated observation (what a robot has).

Writes docs/results/deployable_policy.{md,json}.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from rat_hil.bench.common import write_result
from rat_hil.sim.evaluation import DEFAULT_EVAL_SEED


def row(policy: Any, obs_mode: str, episodes: int, seed: int) -> dict[str, Any]:
    from rat_hil.sim.evaluation import evaluate

    r = evaluate(policy, "plane", episodes, seed, workers=2, env_kwargs={"obs_mode": obs_mode})
    d = r.as_dict(with_episodes=False)
    return {
        "policy": d["policy"],
        "obs_mode": obs_mode,
        "success_rate": d["success_rate"],
        "velocity_cm_s": round(d["mean_forward_velocity_cm_s"], 2),
        "std_velocity_cm_s": round(d["std_forward_velocity_cm_s"], 2),
        "reward": round(d["mean_episode_reward"], 1),
        "terminations": d["terminations"],
    }


def run(args: argparse.Namespace) -> dict[str, Any]:
    import onnx

    from rat_hil.policies import estimated_policy, shipped_policy

    privileged, deployable = shipped_policy("plane"), estimated_policy("plane")
    if privileged is None or deployable is None:
        raise SystemExit(
            "needs rat_hil/policies/plane.onnx and rat_hil/policies/estimated/plane.onnx"
        )
    meta = {p.key: p.value for p in onnx.load(str(deployable)).metadata_props}
    return {
        "rows": [
            row(privileged, "mean", args.episodes, args.seed),
            row(privileged, "estimated", args.episodes, args.seed),
            row(deployable, "estimated", args.episodes, args.seed),
        ],
        "training": {
            "command": meta["training_command"],
            "clusters": int(meta["train_clusters"]),
            "wall_s": float(meta["train_wall_s"]),
            "obs_sources": json.loads(meta["obs_sources"]),
        },
    }


def markdown(r: dict[str, Any], args: argparse.Namespace) -> str:
    names = [
        "shipped plane.onnx, privileged observation (velocimeter, absolute pose)",
        "shipped plane.onnx, fed the estimated observation",
        "estimated/plane.onnx (trained with the estimator in the loop), estimated",
    ]
    t = r["training"]
    lines = [
        "# The first deployable policy (plane)",
        "",
        f"The twin, {args.episodes} episodes each, seeds {args.seed}.."
        f"{args.seed + args.episodes - 1} (the same for every row), success = the end mark "
        "without a trap or fall "
        "(docs/learning.md). The estimated observation: the cluster mean of the on-board "
        "estimator's velocity and bias-corrected gyro, the attitude relative to the heading at "
        "arming, the foot contacts' OR, and the reward entry from the estimated velocity "
        f"(obs_sources {t['obs_sources']}).",
        "",
        "| policy, observation | success % | velocity cm/s (std) | reward | terminations |",
        "|---|---:|---:|---:|---|",
    ]
    for name, x in zip(names, r["rows"], strict=True):
        term = ", ".join(f"{k} {v}" for k, v in x["terminations"].items())
        lines.append(
            f"| {name} | {100 * x['success_rate']:.0f} | {x['velocity_cm_s']} "
            f"({x['std_velocity_cm_s']}) | {x['reward']} | {term} |"
        )
    lines += [
        "",
        f"Training: `{t['command']}` ({t['clusters']:,} clusters, {t['wall_s'] / 60:.0f} min "
        "wall-clock on this machine's 2 cores, shared with another job), the same learner, "
        "budget and seed as the shipped plane policy (docs/results/learning.md; that one "
        "was trained before the MuJoCo 4.1 pin, this one on 4.1.0); the observation differs. "
        "The reward returned to the learner is the twin's true one (an "
        "estimated reward would reward the estimator's errors; the state's reward entry is the "
        "estimated one: docs/estimation.md). It was trained on the estimator's first tuning; "
        "the rows above run the current one (docs/estimation.md, 'The retuning').",
        "",
        "With 50 episodes a success rate has a 95 % interval of about +-7 points near 95 %: the "
        "deployable policy's success is not distinguishable from the privileged one's; its "
        "speed is lower. On the plane the privileged policy also copes with the estimated "
        "observation (second row): retraining did not improve on it here. What differs on a "
        "robot is the contract: the privileged policy's obs_sources name the twin's "
        "velocimeter and pose, which deploy refuses on a link robot without them, while this "
        "one names only the estimator and the foot sensors. Through deploy against "
        "`rat-hil sitl` (the firmware's estimator on the "
        "IMU model): tests/test_deploy_e2e.py::"
        "test_deployable_plane_policy_walks_forward_through_deploy.",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--episodes", type=int, default=50, help="episodes per row")
    p.add_argument("--seed", type=int, default=DEFAULT_EVAL_SEED, help="first episode's seed")
    args = p.parse_args(argv)
    command = "python -m rat_hil.bench.deployable" + (
        f" --episodes {args.episodes}" if args.episodes != 50 else ""
    )
    result = run(args)
    path = write_result(
        "deployable_policy", command, {"args": vars(args), **result}, markdown(result, args)
    )
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
