"""`rat-hil evaluate POLICY --terrain T --episodes 50 [--json]`: the paper's Table 2."""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path
from typing import Any

from mujoco_twin.names import SCENES as TERRAINS
from rat_hil.cli.options import add_profile_argument


def add_parser(p: argparse.ArgumentParser) -> None:
    from rat_hil.core.config import DEFAULT_EVAL_SEED

    p.add_argument("policy", type=Path, help="ONNX policy file")
    p.add_argument(
        "--terrain",
        choices=TERRAINS,
        help="scene to evaluate on (default: the scene the policy was trained on, else plane)",
    )
    p.add_argument("--episodes", type=int, default=50, help="evaluation episodes")
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help=f"seed of the first episode (default: {DEFAULT_EVAL_SEED}, far from training's)",
    )
    p.add_argument("--workers", type=int, default=1, help="episodes run in parallel processes")
    add_profile_argument(p, "the profile the policy was trained on, legacy if it does not say")
    p.add_argument(
        "--randomize",
        type=Path,
        default=None,
        metavar="TOML",
        help="a new twin every episode, drawn from these ranges with the episode's seed (as "
        "`train --randomize`: fixed [twin] legs become the profile's, drawn ones stay drawn; "
        "with --twin centred on the robot's profile); not with --record",
    )
    p.add_argument("--json", action="store_true", help="machine-readable result on stdout")
    p.add_argument(
        "--record",
        action="store_true",
        help="write the result (with the MuJoCo release) into the policy's contract, in place",
    )


def main(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.markup import escape
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from rat_hil.cli.options import DEFAULT_TERRAIN, policy_terrain, resolve_profile
    from rat_hil.policy.runtime import OnnxPolicy, PolicyLoadError
    from rat_hil.sim.evaluation import (
        DEFAULT_EVAL_SEED,
        evaluate,
        policy_profile,
        twin_env_kwargs,
    )

    err = Console(stderr=True)
    if args.episodes < 1:
        err.print("[red]error:[/red] --episodes must be at least 1")
        return 2
    try:  # the checks of `run`/`deploy` (exists, ONNX, shape, contract) before any episode
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a missing contract is fine in simulation
            policy = OnnxPolicy(args.policy)
    except PolicyLoadError as exc:
        err.print(f"[red]error:[/red] {escape(str(exc))}", highlight=False)
        return 2
    if args.terrain is None:
        args.terrain = policy_terrain(policy) or DEFAULT_TERRAIN
    seed = DEFAULT_EVAL_SEED if args.seed is None else args.seed
    try:
        profile, note = resolve_profile(
            args.profile, policy_profile(policy.metadata), args.policy.name, args.twin
        )
        twin_kwargs = twin_env_kwargs(profile)
    except (ValueError, PolicyLoadError) as exc:
        err.print(f"[red]error:[/red] {escape(str(exc))}", highlight=False)
        return 2
    rand = None
    if args.randomize is not None:
        if args.record:  # the contract's evaluation is the nominal twin's
            err.print(
                "[red]error:[/red] --record stores the twin's own evaluation, not with --randomize"
            )
            return 2
        try:
            rand = randomization_for(args.randomize, profile, args.twin)
        except (OSError, ValueError) as exc:  # tomllib.TOMLDecodeError is a ValueError
            msg = f"--randomize {args.randomize}: {exc}"
            err.print(f"[red]error:[/red] {escape(msg)}", highlight=False)
            return 2
    # asked for: that twin and its estimator (a robot's servo model and leg table), in place
    # of the policy's own profile's
    env_kwargs: dict[str, Any] = twin_kwargs if args.profile or args.twin else {}
    if rand is not None:
        env_kwargs["randomization"] = rand
    if note and args.record:
        err.print(f"[red]error:[/red] --record: {escape(note)}", highlight=False)
        return 2
    if note:
        err.print(f"[yellow]warning:[/yellow] {escape(note)}", highlight=False)
    warn_physics(args.policy, err)
    # fits 80 columns: "evaluate plane ━━━━━━━━━━━━━━━━━━━━ 12/50 success 11/12 0:01:05"
    progress = Progress(
        TextColumn(f"[bold]evaluate {args.terrain}"),
        BarColumn(bar_width=20),
        MofNCompleteColumn(),
        TextColumn("{task.fields[status]}"),
        TimeElapsedColumn(),
        console=err,
        transient=args.json,
    )
    done = {"n": 0, "ok": 0}

    def on_episode(summary: object) -> None:
        done["n"] += 1
        done["ok"] += bool(summary.success)  # type: ignore[attr-defined]
        status = f"success {done['ok']}/{done['n']}"
        progress.update(task, advance=1, status=status)

    try:
        with progress:
            task = progress.add_task("eval", total=args.episodes, status="")
            result = evaluate(
                args.policy,
                args.terrain,
                args.episodes,
                seed,
                workers=args.workers,
                on_episode=on_episode,
                env_kwargs=env_kwargs or None,
            )
    except PolicyLoadError as exc:
        err.print(f"[red]error:[/red] {escape(str(exc))}", highlight=False)
        return 2
    if args.json:
        # the policy as the user named it (the recorded evaluation keeps the portable path)
        out = {**result.as_dict(), "policy": str(args.policy)}
        if rand is not None:  # what the episodes drew from
            out["randomization"] = rand.as_dict()
        print(json.dumps(out, indent=2))
    else:
        print_table(result.as_dict(with_episodes=False))
    if args.record:
        return record(args.policy, result.as_dict(with_episodes=False), err)
    return 0


def randomization_for(path: Path, profile: str, twin: str | None) -> Any:
    """The ranges of `path` as `rat-hil train --randomize` uses them: centred on the robot's
    profile with `twin`, fixed legs made the profile's (drawn legs stay drawn)."""
    from dataclasses import replace

    from rat_hil.sim.profile import centred_randomization, profile_params, resolve
    from rat_hil.sim.randomization import Randomization

    rand = Randomization.from_toml(path)
    if twin is not None:
        rand = centred_randomization(rand, resolve(twin))
    if isinstance(rand.legs, str):
        rand = replace(rand, legs=profile_params(profile).legs)
    return rand


def warn_physics(policy: Path, err: Any) -> None:
    """Say so when the policy's recorded evaluation ran on another MuJoCo release."""
    from rat_hil.policy.runtime import OnnxPolicy, PolicyLoadError

    try:
        contract = OnnxPolicy(policy).contract
    except PolicyLoadError:
        return  # the evaluation itself reports the error
    note = contract.physics_warning() if contract is not None else None
    if note:
        err.print(f"[yellow]warning:[/yellow] {policy.name}: {note}")


def record(policy: Path, evaluation: dict[str, Any], err: Any) -> int:
    """Store the evaluation in the policy's contract (weights unchanged)."""
    import dataclasses

    from rat_hil.core.contract import write_contract
    from rat_hil.policy.runtime import OnnxPolicy

    contract = OnnxPolicy(policy).contract
    if contract is None:
        err.print(
            f"[red]error:[/red] {policy} has no contract to record into; "
            "give it one with `rat-hil export`"
        )
        return 2
    write_contract(policy, dataclasses.replace(contract, evaluation=evaluation))
    err.print(f"recorded the evaluation (MuJoCo {evaluation['mujoco_version']}) in {policy}")
    return 0


def print_table(d: dict[str, object]) -> None:
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    table = Table(title=f"rat-hil evaluate: {d['terrain']} ({d['n_episodes']} episodes)")
    for col in ("success rate %", "episode reward", "velocity cm/s", "terminations"):
        table.add_column(col, justify="right")
    table.add_row(
        f"{100 * float(d['success_rate']):.0f}",  # type: ignore[arg-type]
        f"{d['mean_episode_reward']:.1f}",
        f"{d['mean_forward_velocity_cm_s']:.2f}",
        terminations_text(d["terminations"]),  # type: ignore[arg-type]
    )
    console = Console()
    console.print(table)
    console.print(escape(f"success: {d['success_definition']}"), highlight=False)  # wrapped


def terminations_text(counts: dict[str, int]) -> str:
    """'course_end 45, fall 3, trap 2': how the episodes ended, most frequent first."""
    ranked = sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))
    return ", ".join(f"{name} {n}" for name, n in ranked) or "-"
