"""Robustness of a policy: success and speed under named perturbations of the twin.

    python -m rat_hil.bench.robustness [--policy P ...] [--terrain plane] [--episodes 50]
        [--conditions nominal,mass_x0.8,...] [--episode-ticks 2000] [--workers 1]
        [--profile legacy|realistic] [--json out.json]
    python -m rat_hil.bench.robustness --summary

Every condition is a TwinParams (mujoco_twin/params.py) derived from the twin profile the
policy was trained on (its metadata's twin_profile; legacy for the shipped policies; --profile
overrides), applied through the twin's own parameters (Twin.set_params), never by editing
the policy. Every cell runs the same episode seeds
(seed, seed+1, ...: rat_hil.sim.evaluation.evaluate), so the conditions differ only in the twin.

Writes docs/results/robustness_<terrain>.{md,json} (unless --json); the JSON is
{"rows": [{"condition", "terrain", "episodes", "success_rate", "mean_forward_velocity_cm_s",
...}]}. By default a terrain's policies are its shipped privileged one (the old), its
deployable one where it ships, and its randomised one (the new: rat_hil/policies/__init__.py).
--summary reads every scene's file and writes docs/results/robustness.{md,json}: old and new
side by side, every scene, against the goals of issue 10.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from mujoco_twin.params import MG90S_NO_LOAD_SPEED, TwinParams
from rat_hil.core.config import DEFAULT_EVAL_SEED


@dataclass(frozen=True)
class Perturbation:
    name: str
    #: what it does, for the results table
    what: str
    #: the TwinParams fields it changes ("servo.kp" for a servo field); tested
    fields: tuple[str, ...]
    apply: Callable[[TwinParams], TwinParams]


def _servo(**kw: Any) -> Callable[[TwinParams], TwinParams]:
    return lambda p: replace(p, servo=replace(p.servo, **kw))


def _servo_scaled(name: str, k: float) -> Callable[[TwinParams], TwinParams]:
    return lambda p: replace(p, servo=replace(p.servo, **{name: getattr(p.servo, name) * k}))


def _scaled(name: str, k: float) -> Callable[[TwinParams], TwinParams]:
    return lambda p: replace(p, **{name: getattr(p, name) * k})


def _combined(p: TwinParams) -> TwinParams:
    # the "realistic stack": 1-tick latency, a torque-speed curve at the rated
    # 10.47 rad/s (its back-EMF replaces kv), sensor errors x2, mass x1.2, friction x0.7
    servo = replace(p.servo, latency_ticks=1, no_load_speed_rad_s=MG90S_NO_LOAD_SPEED, kv=0.0)
    return replace(
        p,
        servo=servo,
        mass_scale=p.mass_scale * 1.2,
        friction_scale=p.friction_scale * 0.7,
        imu_bias_scale=2.0,
        imu_noise_scale=2.0,
    )


PERTURBATIONS: tuple[Perturbation, ...] = (
    Perturbation("nominal", "the policy's own twin profile, unperturbed", (), lambda p: p),
    Perturbation(
        "mass_x0.8",
        "every robot body's mass and inertia x0.8",
        ("mass_scale",),
        _scaled("mass_scale", 0.8),
    ),
    Perturbation(
        "mass_x1.5",
        "every robot body's mass and inertia x1.5",
        ("mass_scale",),
        _scaled("mass_scale", 1.5),
    ),
    Perturbation(
        "friction_x0.5",
        "every geom's friction x0.5",
        ("friction_scale",),
        _scaled("friction_scale", 0.5),
    ),
    Perturbation(
        "friction_x1.5",
        "every geom's friction x1.5",
        ("friction_scale",),
        _scaled("friction_scale", 1.5),
    ),
    Perturbation(
        "servo_speed_5",
        "servo set point slew 5 rad/s (legacy 10.47)",
        ("servo.speed_rad_s",),
        _servo(speed_rad_s=5.0),
    ),
    Perturbation(
        "stall_x0.5",
        "servo stall torque x0.5 (0.2 N m)",
        ("servo.stall_torque_nm",),
        _servo_scaled("stall_torque_nm", 0.5),
    ),
    Perturbation(
        "stiffness_x0.5",
        "servo position-loop kp x0.5 (2.5 N m/rad)",
        ("servo.kp",),
        _servo_scaled("kp", 0.5),
    ),
    Perturbation(
        "stiffness_x2",
        "servo position-loop kp x2 (10 N m/rad)",
        ("servo.kp",),
        _servo_scaled("kp", 2.0),
    ),
    Perturbation(
        "latency_1", "commands act 1 tick late", ("servo.latency_ticks",), _servo(latency_ticks=1)
    ),
    Perturbation(
        "latency_2", "commands act 2 ticks late", ("servo.latency_ticks",), _servo(latency_ticks=2)
    ),
    Perturbation(
        "imu_bias_noise",
        "IMU turn-on offsets, bias walk and noise x3 (BMI088 typ.)",
        ("imu_bias_scale", "imu_noise_scale"),
        lambda p: replace(p, imu_bias_scale=3.0, imu_noise_scale=3.0),
    ),
    Perturbation(
        "heading_45",
        "the robot starts turned 45 deg left of the course",
        ("initial_heading_deg",),
        lambda p: replace(p, initial_heading_deg=45.0),
    ),
    Perturbation(
        "legs_realistic",
        "leg collision volumes of the real parts (thigh, shin, knee, "
        "sole pad), hip stops at the servo travel",
        ("legs",),
        lambda p: replace(p, legs="realistic"),
    ),
    Perturbation(
        "combined",
        "latency 1, torque-speed curve (10.47 rad/s no-load), IMU errors "
        "x2, mass x1.2, friction x0.7",
        (
            "servo.latency_ticks",
            "servo.no_load_speed_rad_s",
            "servo.kv",
            "mass_scale",
            "friction_scale",
            "imu_bias_scale",
            "imu_noise_scale",
        ),
        _combined,
    ),
)
BY_NAME: dict[str, Perturbation] = {x.name: x for x in PERTURBATIONS}


def condition_params(name: str, base: TwinParams | None = None) -> TwinParams:
    """The twin parameters of a named condition, from `base` (default: legacy)."""
    if name not in BY_NAME:
        raise ValueError(f"unknown condition {name!r}; choose from {', '.join(BY_NAME)}")
    return BY_NAME[name].apply(base if base is not None else TwinParams())


def observes_imu(policy: str | Path) -> bool:
    """Whether the policy's observation comes from the IMU (obs mode "estimated"): the IMU
    rows change nothing for a privileged policy (it reads the twin's velocimeter and pose)."""
    from rat_hil.sim.evaluation import policy_env_kwargs

    return policy_env_kwargs(policy).get("obs_mode") == "estimated"


def base_profile(policy: str | Path) -> str:
    """The twin profile the policy was trained on (its metadata; legacy when absent)."""
    import onnx

    from rat_hil.sim.evaluation import policy_profile

    model = onnx.load(str(policy), load_external_data=False)
    return policy_profile({m.key: m.value for m in model.metadata_props})


def run(
    policies: list[Path],
    terrain: str,
    conditions: list[str],
    episodes: int,
    seed: int,
    *,
    episode_ticks: int | None = None,
    workers: int = 1,
    profile: str | None = None,
    progress: Any = None,
) -> list[dict[str, Any]]:
    """One row per (policy, condition): the same seeds in every cell. The conditions derive
    from `profile` (default: each policy's own twin profile)."""
    from mujoco_twin.params import PROFILES
    from rat_hil.core.provenance import portable_path
    from rat_hil.sim.evaluation import evaluate

    rows = []
    for policy in policies:
        imu = observes_imu(policy)
        base = profile or base_profile(policy)
        for name in conditions:
            env_kwargs: dict[str, Any] = {"twin_params": condition_params(name, PROFILES[base])}
            if episode_ticks is not None:
                env_kwargs["episode_ticks"] = episode_ticks
            task = None
            if progress is not None:
                task = progress.add_task(f"{Path(policy).stem} {name}", total=episodes, status="")
            done = {"n": 0, "ok": 0}

            def on_episode(summary: Any, task: Any = task, done: dict[str, int] = done) -> None:
                done["n"] += 1
                done["ok"] += bool(summary.success)
                if progress is not None:
                    progress.update(task, advance=1, status=f"success {done['ok']}/{done['n']}")

            r = evaluate(
                policy,
                terrain,
                episodes,
                seed,
                workers=workers,
                env_kwargs=env_kwargs,
                on_episode=on_episode,
            )
            d = r.as_dict(with_episodes=False)
            rows.append(
                {
                    "condition": name,
                    "terrain": terrain,
                    "episodes": len(r.episodes),
                    "success_rate": d["success_rate"],
                    "mean_forward_velocity_cm_s": round(d["mean_forward_velocity_cm_s"], 2),
                    "std_forward_velocity_cm_s": round(d["std_forward_velocity_cm_s"], 2),
                    "terminations": d["terminations"],
                    "policy": portable_path(policy),
                    "observes_imu": imu,
                    "profile": base,
                }
            )
    return rows


def interval_95(p: float, n: int) -> float:
    """Half width (points) of the normal-approximation 95 % interval of a success rate,
    taken at p = 0.5 when p is 0 or 1 (the widest: a conservative statement)."""
    q = p if 0.0 < p < 1.0 else 0.5
    return 100.0 * 1.96 * math.sqrt(q * (1.0 - q) / n)


def markdown(rows: list[dict[str, Any]], args: argparse.Namespace, wall_s: float) -> str:
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    conditions = list(dict.fromkeys(r["condition"] for r in rows))
    cell = {(r["policy"], r["condition"]): r for r in rows}
    profiles = {r["policy"]: r.get("profile", "legacy") for r in rows}
    n = args.episodes
    lines = [
        f"# Robustness of the shipped policies ({args.terrain})",
        "",
        f"The twin, {n} episodes per cell, seeds {args.seed}..{args.seed + n - 1} (the same in "
        "every cell), success = the end mark without a trap or a fall (docs/learning.md). "
        "Every condition is a `TwinParams` (mujoco_twin/params.py) derived from the twin "
        "profile the policy was trained on ("
        + ", ".join(f"`{p}`: {profiles[p]}" for p in policies)
        + "), applied through the twin's own "
        "parameters; the definitions are `rat_hil/bench/robustness.py` `PERTURBATIONS`.",
        "",
        "| condition | what | " + " | ".join(f"`{p}` success % / cm/s" for p in policies) + " |",
        "|---|---|" + "---:|" * len(policies),
    ]
    for c in conditions:
        vals = []
        for p in policies:
            r = cell.get((p, c))
            if r is None:
                vals.append("")
                continue
            v = f"{100 * r['success_rate']:.0f} / {r['mean_forward_velocity_cm_s']:.1f}"
            if c == "imu_bias_noise" and not r["observes_imu"]:
                v += " (no IMU in its observation)"
            vals.append(v)
        lines.append(f"| {c} | {BY_NAME[c].what} | " + " | ".join(vals) + " |")
    lines += [
        "",
        f"With {n} episodes a success rate's 95 % interval is about "
        f"+-{interval_95(0.5, n):.0f} points at 50 % and +-{interval_95(0.9, n):.0f} at 90 % "
        "(normal approximation): differences smaller than that are not resolved.",
        "",
        f"Wall-clock {wall_s / 60:.1f} min on this machine (2 cores, shared with other jobs; "
        f"workers {args.workers}).",
        "",
    ]
    return "\n".join(lines)


#: issue 29's goals for the deployable set: combined success, and every row's (the heading rows
#: aside); the nominal row's goal is Table 2's (docs/results/learning.md)
GOALS = {"combined": 0.80, "every row": 0.70}
#: conditions a heading-free policy fails by design: put down across the course, it walks off
HEADING_ROWS = ("heading_45",)


#: the policy sets of the summary, in column order (their folders: _set_dirs)
SETS = ("old", "randomized", "deployable")


def _set_dirs() -> dict[str, Path]:
    from rat_hil.policies import DEPLOYABLE_DIR, POLICY_DIR, RANDOMIZED_DIR

    return {"old": POLICY_DIR, "randomized": RANDOMIZED_DIR, "deployable": DEPLOYABLE_DIR}


def summary(
    results_dir: Path | None = None, policy_dirs: dict[str, Path] | None = None
) -> tuple[dict[str, Any], str]:
    """The privileged, randomised and deployable policies, every scene, from the scenes'
    robustness_<scene>.json and robustness_<scene>_deployable.json: (the JSON, the
    markdown). A scene whose deployable policy does not ship has that column empty.
    `policy_dirs`: the sets' folders (default: rat_hil/policies')."""
    from mujoco_twin import SCENES
    from rat_hil.bench.common import RESULTS_DIR
    from rat_hil.core.provenance import portable_path

    folder = results_dir or RESULTS_DIR
    # the rows name each policy relative to the repository the bench ran in
    repo = RESULTS_DIR.parents[1]
    dirs = policy_dirs or _set_dirs()
    name = {(t, w): portable_path(dirs[w] / f"{t}.onnx", repo) for t in SCENES for w in SETS}
    cells: dict[tuple[str, str, str], dict[str, Any]] = {}
    dates: dict[str, list[str]] = {}
    for t in SCENES:
        paths = [folder / f"robustness_{t}.json", folder / f"robustness_{t}_deployable.json"]
        for path in paths:
            if (
                path.stem.endswith("_deployable")
                and not (dirs["deployable"] / f"{t}.onnx").is_file()
            ):
                continue  # no deployable policy ships for this scene: its column stays empty
            if not path.is_file():
                raise FileNotFoundError(
                    f"{path} is missing: run python -m rat_hil.bench.robustness --terrain {t}"
                    + (
                        f" --policy {name[(t, 'deployable')]} --result robustness_{t}_deployable"
                        if path.stem.endswith("_deployable")
                        else ""
                    )
                )
            record = json.loads(path.read_text())
            dates.setdefault(t, []).append(record.get("date", "?"))
            for r in record["rows"]:
                for w in SETS:
                    if r["policy"] == name[(t, w)]:
                        cells[(t, r["condition"], w)] = r
    missing = [
        f"{t} ({w})"
        for t in SCENES
        for w in SETS
        if (t, "nominal", w) not in cells
        and (w != "deployable" or (dirs["deployable"] / f"{t}.onnx").is_file())
    ]
    if missing:
        raise ValueError("no nominal row for " + ", ".join(missing) + ": re-run those scenes")

    def fmt(t: str, c: str, w: str) -> str:
        r = cells.get((t, c, w))
        return (
            ""
            if r is None
            else (f"{100 * r['success_rate']:.0f} ({r['mean_forward_velocity_cm_s']:.1f})")
        )

    lines = [
        "# Robustness: the privileged, the randomised and the deployable policies, every scene",
        "",
        "Success % (mean forward velocity, cm/s) under each named perturbation of the twin "
        "(`rat_hil/bench/robustness.py` `PERTURBATIONS`), 50 episodes per cell with the same "
        "seeds in every cell. **old**: the shipped privileged policies "
        "(`rat_hil/policies/<scene>.onnx`: the twin's velocimeter and pose, trained on the "
        "nominal legacy twin); **rand**: the randomised time-cluster learner "
        "(`rat_hil/policies/randomized/<scene>.onnx`: the on-board estimate, trained with "
        "rat_hil/training/randomization.toml); **dep**: the deployable set "
        "(`rat_hil/policies/deployable/<scene>.onnx`: the on-board estimate and a history of "
        "3 cluster states, a student of a privileged teacher fine-tuned with "
        "rat_hil/training/randomization_deploy.toml; docs/results/learning.md). Each scene's "
        "own files (`robustness_<scene>.md`, `robustness_<scene>_deployable.md`) have the "
        "terminations. Goals (issue 29) for the deployable set: every row >= 70 %, combined "
        ">= 80 %, the heading row aside (a policy that observes no heading, put down across "
        "the course, walks off it by design); a 50-episode rate's 95 % interval is about +-8 "
        "points near 90 % and +-13 near 70 %.",
        "",
        "| condition | " + " | ".join(f"{t} old | {t} rand | {t} dep" for t in SCENES) + " |",
        "|---|" + "---:|---:|---:|" * len(SCENES),
    ]
    conditions = list(dict.fromkeys(c for (_, c, _) in cells))
    for c in conditions:
        lines.append(
            f"| {c} | " + " | ".join(" | ".join(fmt(t, c, w) for w in SETS) for t in SCENES) + " |"
        )
    goals: dict[str, dict[str, dict[str, Any]]] = {}
    for w in ("randomized", "deployable"):
        goals[w] = {}
        for t in SCENES:
            if (t, "nominal", w) not in cells:
                continue
            rows = {
                c: cells[(t, c, w)]["success_rate"]
                for c in conditions
                if (t, c, w) in cells and c not in HEADING_ROWS
            }
            worst = min(rows, key=rows.__getitem__)
            goals[w][t] = {
                "nominal": rows["nominal"],
                "combined": rows.get("combined"),
                "worst_row": worst,
                "worst": rows[worst],
                "met": bool(
                    rows.get("combined", 0.0) >= GOALS["combined"]
                    and rows[worst] >= GOALS["every row"]
                ),
            }
    lines += [
        "",
        "## Against the goals (every row but the heading rows >= 70 %, combined >= 80 %)",
        "",
        "| scene | set | nominal | combined | worst row | goals met |",
        "|---|---|---:|---:|---|---|",
    ]
    for w, by_scene in goals.items():
        for t, g in by_scene.items():
            comb = "" if g["combined"] is None else f"{100 * g['combined']:.0f} %"
            lines.append(
                f"| {t} | {w} | {100 * g['nominal']:.0f} % | {comb} | {g['worst_row']} "
                f"{100 * g['worst']:.0f} % | {'yes' if g['met'] else 'no'} |"
            )
    lines += [
        "",
        "Measured: "
        + ", ".join(f"{t} {' and '.join(d)}" for t, d in dates.items())
        + " (each scene's command is in its files).",
        "",
    ]
    rows_out = [cells[k] | {"which": k[2]} for k in sorted(cells)]
    return {"rows": rows_out, "goals": goals}, "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    import time

    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from mujoco_twin.params import PROFILES
    from rat_hil.bench.common import write_result
    from rat_hil.policies import estimated_policy, randomized_policy, shipped_policy

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument(
        "--policy",
        action="append",
        type=Path,
        help="ONNX policy (repeatable; default: the terrain's shipped, deployable "
        "(where it ships) and randomised policies)",
    )
    p.add_argument("--terrain", default="plane")
    p.add_argument("--episodes", type=int, default=50, help="episodes per cell")
    p.add_argument("--seed", type=int, default=DEFAULT_EVAL_SEED, help="first episode's seed")
    p.add_argument(
        "--conditions", default=",".join(BY_NAME), help="comma-separated names (default: all)"
    )
    p.add_argument(
        "--episode-ticks",
        type=int,
        default=None,
        help="episode length (default: the env's 2000 ticks)",
    )
    p.add_argument("--workers", type=int, default=1, help="episodes in parallel processes")
    p.add_argument(
        "--profile",
        default=None,
        choices=sorted(PROFILES),
        help="base twin of every condition (default: each policy's own profile)",
    )
    p.add_argument(
        "--json", type=Path, default=None, help="write the JSON here instead of docs/results/"
    )
    p.add_argument(
        "--result",
        default=None,
        help="name of the docs/results/ files (default: robustness_<terrain>; the deployable "
        "set's: robustness_<terrain>_deployable)",
    )
    p.add_argument(
        "--summary",
        action="store_true",
        help="write docs/results/robustness.md from the scenes' files and stop",
    )
    args = p.parse_args(argv)
    if args.summary:
        data, text = summary()
        path = write_result(
            "robustness", "python -m rat_hil.bench.robustness --summary", data, text
        )
        Console(stderr=True).print(f"wrote {path}")
        return 0
    if args.episodes < 1:
        p.error("--episodes must be at least 1")
    conditions = [c.strip() for c in args.conditions.split(",") if c.strip()]
    unknown = [c for c in conditions if c not in BY_NAME]
    if unknown:
        p.error(f"unknown condition(s) {', '.join(unknown)}; choose from {', '.join(BY_NAME)}")
    policies = args.policy or [
        x
        for x in (
            shipped_policy(args.terrain),
            estimated_policy(args.terrain),
            randomized_policy(args.terrain),
        )
        if x is not None
    ]
    if not policies:
        p.error(f"no shipped policy for {args.terrain!r}: pass --policy")
    err = Console(stderr=True)
    progress = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(bar_width=20),
        MofNCompleteColumn(),
        TextColumn("{task.fields[status]}"),
        TimeElapsedColumn(),
        console=err,
    )
    t0 = time.perf_counter()
    with progress:
        rows = run(
            policies,
            args.terrain,
            conditions,
            args.episodes,
            args.seed,
            episode_ticks=args.episode_ticks,
            workers=args.workers,
            profile=args.profile,
            progress=progress,
        )
    wall = time.perf_counter() - t0
    data = {"rows": rows, "seed": args.seed, "wall_s": round(wall, 1)}
    if args.json is not None:
        args.json.write_text(json.dumps(data, indent=2) + "\n")
        err.print(f"wrote {args.json}")
        return 0
    from rat_hil.core.provenance import portable_path

    command = "python -m rat_hil.bench.robustness"
    for policy in args.policy or []:
        command += f" --policy {portable_path(policy)}"
    defaults = {
        "terrain": "plane",
        "episodes": 50,
        "seed": DEFAULT_EVAL_SEED,
        "conditions": ",".join(BY_NAME),
        "episode_ticks": None,
        "workers": 1,
        "profile": None,
    }
    for k, default in defaults.items():
        if getattr(args, k) != default:
            command += f" --{k.replace('_', '-')} {getattr(args, k)}"
    if args.result is not None:
        command += f" --result {args.result}"
    name = args.result or f"robustness_{args.terrain}"
    path = write_result(name, command, data, markdown(rows, args, wall))
    err.print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
