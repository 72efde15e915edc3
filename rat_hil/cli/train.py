"""`rat-hil train --terrain T --steps N --seed S --out DIR`: the paper's time-cluster learner.

Running the same command again with the same DIR resumes from DIR/checkpoint.pt. At the end
the policy is exported to DIR/policy.onnx (optionally evaluated first, the result goes into
its metadata). torch is imported only inside main(), never when the CLI starts.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from rat_hil.cli.options import add_profile_argument
from rat_hil.core.config import DEFAULT_EPISODE_TICKS, DEFAULT_N_STEP, DEFAULT_TICK_HZ, OBS_MODES
from rat_hil.core.history import HISTORY_MAX


def add_parser(p: argparse.ArgumentParser) -> None:
    from mujoco_twin.names import SCENES

    p.add_argument("--terrain", choices=SCENES, default="plane", help="scene to train on")
    p.add_argument("--steps", type=int, default=250_000, help="clusters (RL steps) in total")
    p.add_argument("--seed", type=int, default=0, help="seed of weights, noise and resets")
    p.add_argument("--out", type=Path, required=True, help="run directory (resumed if present)")
    p.add_argument(
        "--n-step", type=int, default=DEFAULT_N_STEP, help="ticks per time cluster (N_step)"
    )
    p.add_argument(
        "--obs-mode",
        choices=list(OBS_MODES),
        default="mean",
        help="cluster state: mean over the cluster's ticks (the paper's, twin velocimeter and "
        "pose), last (its last tick, ablation), estimated (the robot's own estimate, "
        "deployable: docs/estimation.md)",
    )
    p.add_argument("--tick-hz", type=float, default=DEFAULT_TICK_HZ, help="servo tick rate (Hz)")
    p.add_argument(
        "--episode-ticks",
        type=int,
        default=DEFAULT_EPISODE_TICKS,
        help="episode length E_ts (ticks)",
    )
    p.add_argument(
        "--history",
        type=int,
        default=0,
        metavar="K",
        help="the policy also observes its last K cluster states (a ring, newest "
        "first; the contract's history, the ONNX input 'history'), K at most "
        f"{HISTORY_MAX} (the firmware's on-board ring); default 0: s_t alone, the paper's",
    )
    p.add_argument("--envs", type=int, default=2, help="parallel envs (changes the data)")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="env processes (speed only; default 1: 2 measured no faster)",
    )
    p.add_argument(
        "--threads",
        type=int,
        default=0,
        help="step the envs batched in this process, their physics on this many "
        "threads (one per core; speed only, the same data: "
        "docs/results/train_speed.md); 0: --workers",
    )
    p.add_argument(
        "--overlap",
        action="store_true",
        help="run each PPO update while the next buffer is collected with the "
        "policy from before it (a one-update lag, not the paper's Algorithm 1; "
        "docs/results/train_speed.md)",
    )
    p.add_argument("--buffer", type=int, default=2048, help="rollout buffer N_B")
    p.add_argument("--lr", type=float, default=3e-4, help="Adam learning rate")
    p.add_argument(
        "--lr-final",
        type=float,
        default=None,
        help="decay the learning rate linearly from --lr to this at the last "
        "update (default: constant)",
    )
    p.add_argument(
        "--target-kl",
        type=float,
        default=None,
        help="end an update's epochs once a minibatch's KL from the rollout's "
        "policy exceeds 1.5 x this (default: every epoch)",
    )
    p.add_argument("--gamma", type=float, default=0.95, help="discount per cluster")
    p.add_argument("--gae-lambda", type=float, default=0.95, help="GAE lambda")
    p.add_argument("--epochs", type=int, default=10, help="passes over the buffer per update")
    p.add_argument("--minibatch", type=int, default=64, help="minibatch size of the update")
    p.add_argument(
        "--log-std-init",
        type=float,
        default=-1.6,
        help="initial log std of the Gaussian policy (exploration)",
    )
    p.add_argument("--ent-coef", type=float, default=0.0, help="entropy bonus coefficient")
    p.add_argument(
        "--init-from",
        type=Path,
        help="start from this run's checkpoint.pt, or from an exported policy "
        "(.onnx: its actor and normaliser, a fresh critic)",
    )
    p.add_argument(
        "--randomize",
        type=Path,
        default=None,
        metavar="TOML",
        help="domain randomisation: new twin parameters every episode from these ranges "
        "(e.g. rat_hil/training/randomization.toml); recorded in the policy's metadata",
    )
    add_profile_argument(
        p,
        "legacy, or the --randomize file's [twin] legs (the first, if it draws them); "
        "with --randomize it sets the samples' legs, the servo being drawn (a file that "
        "draws the legs keeps its draw, which must include the profile's)",
    )
    p.add_argument(
        "--method",
        choices=("time_cluster", "teacher", "student"),
        default="time_cluster",
        help="time_cluster: the paper's learner (default); teacher: the same learner observing "
        "also the twin's truth (true velocity and pose, foot forces, terrain ahead: never "
        "exported, a teacher only); student: a deployable policy distilled from --teacher on "
        "its own rollouts (DAgger; s_t of the teacher's obs mode and --history K; the "
        "teacher's scene, timing and randomisation), fine-tuned after with --init-from",
    )
    p.add_argument("--teacher", type=Path, help="--method student: the teacher's checkpoint.pt")
    p.add_argument(
        "--dagger-rounds",
        type=int,
        default=5,
        help="--method student: DAgger rounds (--steps clusters over them)",
    )
    p.add_argument(
        "--checkpoint-every",
        type=int,
        default=10,
        help="write DIR/checkpoint.pt every this many updates",
    )
    p.add_argument(
        "--eval-episodes",
        type=int,
        default=0,
        help="evaluate the final policy and store the result in its metadata (0: no evaluation)",
    )
    p.add_argument("--eval-workers", type=int, default=2, help="processes of that evaluation")
    p.add_argument("--fresh", action="store_true", help="ignore an existing checkpoint in --out")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


def main(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.markup import escape
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    import mujoco_twin
    from rat_hil.core.extras import install_command
    from rat_hil.core.provenance import portable_command, portable_path
    from rat_hil.training.config import TrainConfig

    err = Console(stderr=True)
    try:
        from rat_hil.training.learner import ConfigMismatch, Trainer
    except ImportError as exc:
        if (exc.name or "").split(".")[0] != "torch":
            raise
        err.print(
            "[red]error:[/red] "
            + escape(
                f"rat-hil train needs torch ({exc}), the [train] extra: {install_command('train')}"
            ),
            highlight=False,
        )
        return 2
    try:
        mujoco_twin.check_tick_hz(args.tick_hz, args.terrain)
    except ValueError as exc:
        err.print(
            f"[red]error:[/red] --tick-hz {args.tick_hz:g}: {escape(str(exc))}", highlight=False
        )
        return 2
    workers = args.workers if args.workers is not None else 1
    from mujoco_twin.params import PROFILES
    from rat_hil.sim.profile import profile_params

    if args.profile is not None and args.profile not in PROFILES:
        err.print(
            f"[red]error:[/red] --profile {escape(args.profile)}: one of {', '.join(PROFILES)}",
            highlight=False,
        )
        return 2
    profile = args.profile or "legacy"
    if args.twin is not None:  # a robot's fitted twin: its name goes into the contract
        from rat_hil.cli.options import resolve_profile

        try:
            profile, _ = resolve_profile(args.profile, "legacy", "", args.twin)
        except ValueError as exc:
            err.print(f"[red]error:[/red] {escape(str(exc))}", highlight=False)
            return 2
    randomization = ""
    if args.randomize is not None:
        from dataclasses import replace

        from rat_hil.sim.randomization import Randomization

        try:
            rand = Randomization.from_toml(args.randomize)
        except (OSError, ValueError) as exc:  # tomllib.TOMLDecodeError is a ValueError
            err.print(
                f"[red]error:[/red] --randomize {args.randomize}: {escape(str(exc))}",
                highlight=False,
            )
            return 2
        if args.profile is None and args.twin is None:  # the file's (first) legs name it
            profile = rand.leg_variants[0]
        if args.twin is not None:  # its servo and body ranges centred on the robot's twin
            from rat_hil.sim.profile import centred_randomization, resolve

            rand = centred_randomization(rand, resolve(args.twin))
        if isinstance(rand.legs, str):  # fixed legs: the profile's; drawn ones stay drawn
            rand = replace(rand, legs=profile_params(profile).legs)
        randomization = rand.to_json()
    if args.method == "student":  # the teacher's envs unless --randomize/--profile/--twin
        asked = args.randomize is not None or args.profile is not None or args.twin is not None
        return _student(args, err, randomization if asked else None, profile if asked else None)
    try:
        cfg = TrainConfig(
            terrain=args.terrain,
            steps=args.steps,
            seed=args.seed,
            n_step=args.n_step,
            obs_mode=args.obs_mode,
            tick_hz=args.tick_hz,
            episode_ticks=args.episode_ticks,
            history=args.history,
            n_envs=args.envs,
            n_workers=workers,
            threads=args.threads,
            overlap=args.overlap,
            buffer_size=args.buffer,
            lr=args.lr,
            lr_final=args.lr_final,
            target_kl=args.target_kl,
            gamma=args.gamma,
            gae_lambda=args.gae_lambda,
            epochs=args.epochs,
            minibatch=args.minibatch,
            log_std_init=args.log_std_init,
            ent_coef=args.ent_coef,
            checkpoint_every=args.checkpoint_every,
            init_from=str(args.init_from) if args.init_from else "",
            randomization=randomization,
            profile=profile,
            method=args.method,
        )
        if len(sys.argv) > 1 and sys.argv[1] == "train":
            command = "rat-hil train " + portable_command(sys.argv[2:])
        else:  # called as a function (tests): the essential flags
            command = (
                f"rat-hil train --terrain {args.terrain} --steps {args.steps} "
                f"--seed {args.seed} --out {portable_path(args.out)}"
            )
        trainer = Trainer(cfg, args.out, command=command, resume=not args.fresh)
    except (ValueError, ConfigMismatch, FileNotFoundError) as exc:
        err.print(f"[red]error:[/red] {exc}")
        return 2
    if trainer.resumed:
        err.print(f"resuming {args.out} at update {trainer.update} ({trainer.clusters} clusters)")
    # fits 80 columns: "train plane ━━━━━━━━━━━━━━━━ 4096/250000 R 12.3 v 15.2 cm/s 850/s 0:25:11"
    # (the per-update numbers, std included, are in DIR/curve.csv)
    progress = Progress(
        TextColumn(f"[bold]train {cfg.terrain}"),
        BarColumn(bar_width=16),
        MofNCompleteColumn(),
        TextColumn("{task.fields[status]}"),
        TimeRemainingColumn(),
        console=err,
        transient=args.json,
    )

    def on_update(row: dict[str, float]) -> None:
        progress.update(
            task,
            completed=row["clusters"],
            status=f"R {row['ep_reward']:.1f} v {row['ep_forward_velocity_cm_s']:.1f} cm/s "
            f"{row['clusters_per_s']:.0f}/s",
        )

    with progress:
        task = progress.add_task(
            "train", total=cfg.n_updates * cfg.buffer_size, completed=trainer.clusters, status=""
        )
        summary = trainer.train(on_update=on_update)
    if cfg.method == "teacher":  # privileged: a checkpoint to distil from, never a policy
        summary["policy"] = f"none (a teacher): {trainer.out / 'checkpoint.pt'}"
        if args.json:
            print(json.dumps(summary, indent=2))
        else:
            print_summary(summary)
        return 0
    evaluation = None
    if args.eval_episodes > 0:
        from rat_hil.sim.evaluation import evaluate

        trainer.export_onnx()  # evaluate exactly what ships: the ONNX graph
        res = evaluate(
            trainer.out / "policy.onnx", cfg.terrain, args.eval_episodes, workers=args.eval_workers
        )
        evaluation = res.as_dict(with_episodes=False)
        (trainer.out / "evaluation.json").write_text(json.dumps(res.as_dict(), indent=2) + "\n")
    path = trainer.export_onnx(evaluation=evaluation)
    summary["policy"] = str(path)
    if evaluation is not None:
        summary["evaluation"] = {
            k: evaluation[k]
            for k in ("success_rate", "mean_episode_reward", "mean_forward_velocity_cm_s")
        }
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print_summary(summary)
    return 0


def _student(
    args: argparse.Namespace, err: Any, randomization: str | None, profile: str | None
) -> int:
    """--method student: distil --teacher into a deployable student (rat_hil.training.distill)
    and export it with its history input; `randomization`, `profile`: its envs' (None: the
    teacher's)."""
    from rat_hil.core.provenance import portable_command, portable_path
    from rat_hil.training.distill import DistillConfig, Distiller

    if args.teacher is None:
        err.print("[red]error:[/red] --method student needs --teacher TEACHER/checkpoint.pt")
        return 2
    if args.dagger_rounds < 1 or args.steps < args.dagger_rounds:
        err.print("[red]error:[/red] --dagger-rounds must be >= 1 and <= --steps")
        return 2
    dcfg = DistillConfig(
        rounds=args.dagger_rounds, clusters_per_round=args.steps // args.dagger_rounds
    )
    if sys.argv[1:2] == ["train"]:
        command = "rat-hil train " + portable_command(sys.argv[2:])
    else:  # called as a function (tests): the essential flags
        command = (
            f"rat-hil train --method student --teacher {portable_path(args.teacher)} "
            f"--history {args.history} --steps {args.steps} --seed {args.seed}"
        )
    try:
        d = Distiller(
            args.teacher,
            args.out,
            history=args.history,
            seed=args.seed,
            dcfg=dcfg,
            n_envs=args.envs,
            threads=max(1, args.threads),
            command=command,
            randomization=randomization,
            profile=profile,
        )
    except (ValueError, FileNotFoundError) as exc:
        err.print(f"[red]error:[/red] {exc}")
        return 2
    summary = d.distill()
    summary["policy"] = str(d.export_onnx())
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        last = summary["rounds"][-1]
        print(
            f"rat-hil train --method student: {summary['clusters']} clusters, "
            f"{len(summary['rounds'])} DAgger rounds, last round's action MSE against the "
            f"teacher {last['rollout_mse']:.4f}; policy {summary['policy']}"
        )
    return 0


#: summary key -> (row label, format) of the human-readable table
_SUMMARY_ROWS: dict[str, tuple[str, str]] = {
    "terrain": ("terrain", "{}"),
    "seed": ("seed", "{}"),
    "updates": ("updates", "{}"),
    "clusters": ("clusters", "{:,}"),
    "sim_time_s": ("simulated time", "{:,.0f} s"),
    "wall_s": ("wall-clock time", "{:,.0f} s"),
    "final_ep_reward": ("episode reward (last 5 updates)", "{:.1f}"),
    "final_ep_forward_velocity_cm_s": ("velocity (last 5 updates)", "{:.2f} cm/s"),
    "policy": ("policy", "{}"),
    "out": ("run directory", "{}"),
}


def print_summary(summary: dict[str, object]) -> None:
    """The train summary as a two-column table on stdout (`--json` prints the dict itself)."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title="rat-hil train", show_header=False)
    table.add_column("", style="bold")
    table.add_column("", overflow="fold")
    for key, (label, fmt) in _SUMMARY_ROWS.items():
        value = summary.get(key)
        table.add_row(label, "-" if value is None else fmt.format(value))
    evaluation = summary.get("evaluation")
    if isinstance(evaluation, dict):
        table.add_row("evaluation success", f"{100 * evaluation['success_rate']:.0f} %")
        table.add_row("evaluation reward", f"{evaluation['mean_episode_reward']:.1f}")
        table.add_row("evaluation velocity", f"{evaluation['mean_forward_velocity_cm_s']:.2f} cm/s")
    Console().print(table)
