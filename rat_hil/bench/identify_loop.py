"""Issue 30's downstream checks of `rat-hil identify` (used by rat_hil.bench.identify): what an
identified twin profile buys on the mystery twin it was fitted to.

- closed loop: a deployable policy (POLICY_SETS: rat_hil/policies/deployable/<terrain>.onnx,
  or the earlier randomized/ set) evaluated on the mystery twin itself ("before"), then
  fine-tuned on the twin's *identified* profile (`rat-hil train --init-from <policy> --twin
  <profile> --randomize <ranges>`: the ranges centred on the profile) and evaluated again on
  the same mystery twin with the same episode seeds ("after"). For the deployable set the
  profile also carries the estimator's leg table re-fitted on it and its servo model (what
  `python -m rat_hil.sim.fit_legs --twin` adds and deploy --twin uploads), so that the
  fine-tune and "after" run the estimator the robot would run;
- estimator: the C estimator's forward-velocity RMSE on the mystery twin with the shipped leg
  table ("before") and with the table re-fitted on the identified profile
  (rat_hil.sim.fit_legs.fit on the profile's twin, "after"), beside the twin's true-feet floor
  (the same filter fed the true foot tips: rat_hil.bench.estimator.true_feet_velocity).

The truth (mujoco_twin.mystery) is only what the robot would be: the policies and the leg
table see the profile alone. Everything is cached under runs/bench_identify/ (profiles, each
fine-tune's run directory with its checkpoint, each evaluation and estimator result), so an
interrupted bench resumes where it stopped. Their report: rat_hil/bench/identify_report.py.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
CACHE = REPO / "runs" / "bench_identify"
RANGES = REPO / "rat_hil" / "training" / "randomization.toml"
RANGES_DEPLOY = REPO / "rat_hil" / "training" / "randomization_deploy.toml"
#: the closed loop's policy sets: (policy directory under rat_hil/policies, the ranges its
#: fine-tunes centre on the profile, whether the profile carries the re-fitted estimator)
POLICY_SETS: dict[str, tuple[str, Path, bool]] = {
    "deployable": ("deployable", RANGES_DEPLOY, True),
    "randomized": ("randomized", RANGES, False),
}
#: a mystery twin's robot id (distinct per seed: profiles and policies are per robot)
ROBOT_BASE = 0xB100
EVAL_SEED = 10000
#: evaluation processes (the machine's 2 cores)
EVAL_WORKERS = 2
#: issue 30's goals
GOAL_AFTER = 0.6
GOAL_FLOOR = 1.25


def robot_id(seed: int) -> str:
    return f"{ROBOT_BASE + int(seed):08x}"


def use_cache_data_dir() -> None:
    """Profiles a bench fine-tune resolves (and its workers) live in the bench's own data
    dir, not the user's."""
    from rat_hil.link.keys import DATA_DIR_ENV

    os.environ[DATA_DIR_ENV] = str(CACHE / "data")


def profile_from_fit(fit: dict[str, Any], cases: list[dict[str, Any]]) -> Any:
    """The profile `rat-hil identify --accept-partial` writes for a fit (its values,
    uncertainties, residuals and not-identifiable list; a fit above BAD_LOSS marked as the
    whole twin not identifiable, as the CLI does)."""
    from rat_hil.identify.fit import BAD_LOSS
    from rat_hil.sim.profile import TwinProfile

    seed = fit["seed"]
    mine = [c for c in cases if c["seed"] == seed]
    bad = not math.isfinite(fit["loss"]) or fit["loss"] > BAD_LOSS
    return TwinProfile(
        robot_id(seed),
        {c["param"]: float(c["identified"]) for c in mine},
        uncertainty={c["param"]: float(c.get("uncertainty", 0.0)) for c in mine},
        residuals={k: float(v) for k, v in fit.get("residuals", {}).items()},
        fit={
            "optimiser": "CMA-ES (rat_hil.identify.fit)",
            "rollouts": int(fit.get("rollouts", 0)),
            "wall_s": round(float(fit.get("wall_s", 0.0)), 1),
            "source": "rat_hil.bench.identify",
        },
        logs=[f"mystery{seed}.mcap"],
        not_identifiable=[*fit.get("not_identifiable", []), *(["twin"] if bad else [])],
    )


def fit_key(fit: dict[str, Any], cases: list[dict[str, Any]]) -> str:
    """8 hex naming one fit's result (its identified values and flags): the cache key of its
    profile and of everything computed from it, so that a new identification is not mixed
    with an old one's fine-tunes."""
    import hashlib

    mine = sorted((c["param"], c["identified"], c.get("uncertainty", 0.0)) for c in cases)
    body = json.dumps([fit["seed"], mine, sorted(fit.get("not_identifiable", []))])
    return hashlib.sha256(body.encode()).hexdigest()[:8]


def cached_profile(fit: dict[str, Any], cases: list[dict[str, Any]]) -> Path:
    """The identified profile of the fit's mystery twin on disk (written once per fit)."""
    mine = [c for c in cases if c["seed"] == fit["seed"]]
    path = CACHE / "profiles" / f"mystery{fit['seed']}_{fit_key(fit, mine)}.toml"
    if not path.exists():
        profile_from_fit(fit, mine).write(path)
    return path


def run_stem(profile: Path, ranges_file: Path = RANGES) -> str:
    """The cache name of a fine-tune on a profile and of its closed-loop cells: the profile's
    (its fit) and 6 hex of the ranges centred on it, so that a new centring
    (rat_hil.sim.profile.centred_randomization) is never mixed with an old one's runs."""
    import hashlib

    from rat_hil.sim import profile as tp
    from rat_hil.sim.randomization import Randomization

    ranges = tp.centred_randomization(Randomization.from_toml(ranges_file), tp.load(profile))
    return f"{profile.stem}_{hashlib.sha256(ranges.to_json().encode()).hexdigest()[:6]}"


def cached_leg_table(profile: Path, fit_ticks: int) -> tuple[np.ndarray, dict[str, float]]:
    """The estimator's leg table fitted on a profile's twin (rat_hil.sim.fit_legs.fit, seed
    0), cached per profile: the table and its fit's stance statistics (empty when cached)."""
    from rat_hil.sim import fit_legs
    from rat_hil.sim.profile import load

    table = CACHE / "estimator" / f"{profile.stem}_legs_{fit_ticks}.npy"
    if table.exists():
        return np.load(table), {}
    _say(f"{profile.stem}: fitting the leg table on the identified twin")
    coef, stats = fit_legs.fit(fit_ticks, 0, params=load(profile).twin_params())
    table.parent.mkdir(parents=True, exist_ok=True)
    np.save(table, coef)
    return coef, stats


def estimator_profile(profile: Path, fit_ticks: int = 3000) -> Path:
    """The profile with the estimator fitted on it, as `python -m rat_hil.sim.fit_legs --twin`
    writes it (rat_hil.sim.fit_legs.fit_profile: the leg table fitted on the profile's twin,
    its servo model recorded), the leg table shared with the estimator section's cache."""
    from rat_hil.sim import fit_legs
    from rat_hil.sim.profile import load

    out = profile.with_name(f"{profile.stem}_est{fit_ticks}.toml")
    if out.exists():
        return out
    prof = load(profile)
    coef, _ = cached_leg_table(profile, fit_ticks)
    # the fit date kept: the profile's hash, and so its cache names, stay those of the fit
    new = fit_legs.with_estimator(prof, coef, {"ticks_per_run": fit_ticks})
    new.date = prof.date
    new.write(out)
    return out


def _read(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _write(path: Path, data: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


def _say(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


# ---- closed loop ------------------------------------------------------------------------------
def evaluate_on_mystery(
    policy: Path, terrain: str, seed: int, episodes: int, estimator_params: Any = None
) -> dict[str, Any]:
    """A policy on mystery twin `seed` (its contract's env, the mystery's physics;
    `estimator_params`: the robot's estimator instead of the one the contract implies)."""
    from mujoco_twin import mystery
    from rat_hil.sim.evaluation import evaluate

    extra = {} if estimator_params is None else {"estimator_params": estimator_params}

    r = evaluate(  # the results do not depend on the workers
        policy,
        terrain,
        episodes,
        EVAL_SEED,
        workers=EVAL_WORKERS,
        env_kwargs={"twin_params": mystery.draw(seed), **extra},
    )
    return {
        "success_rate": r.success_rate,
        "successes": int(sum(e.success for e in r.episodes)),
        "episodes": len(r.episodes),
        "velocity_cm_s": round(r.mean_forward_velocity_cm_s, 2),
        "terminations": r.as_dict(with_episodes=False)["terminations"],
    }


def shipped_policy(policy_set: str, terrain: str) -> Path:
    from rat_hil.policies import POLICY_DIR

    return POLICY_DIR / POLICY_SETS[policy_set][0] / f"{terrain}.onnx"


def set_prefix(policy_set: str) -> str:
    """The cache names' prefix of a policy set (none for the randomised set: its cells were
    cached before there were two)."""
    return "" if policy_set == "randomized" else f"{policy_set}_"


def shipped_on_mystery(
    seed: int, terrain: str, episodes: int, policy_set: str = "randomized"
) -> dict[str, Any]:
    """ "before": the shipped deployable policy on mystery twin `seed` (cached), with the
    shipped estimator (a robot without a profile)."""
    name = f"{set_prefix(policy_set)}mystery{seed}_{terrain}_before_{episodes}.json"
    path = CACHE / "closed_loop" / name
    before = _read(path)
    if before is None:
        before = evaluate_on_mystery(shipped_policy(policy_set, terrain), terrain, seed, episodes)
        _write(path, before)
    return before


def estimator_only_on_mystery(
    seed: int, terrain: str, episodes: int, policy_set: str, profile: Path
) -> dict[str, Any]:
    """The shipped policy, not fine-tuned, on mystery twin `seed` with the estimator fitted
    on its profile (deploy --twin --upload-calibration of the shipped policy; cached)."""
    from rat_hil.sim.profile import load

    name = f"{set_prefix(policy_set)}{profile.stem}_{terrain}_estimator_only_{episodes}.json"
    path = CACHE / "closed_loop" / name
    res = _read(path)
    if res is None:
        est = load(profile).estimator_params()
        res = evaluate_on_mystery(shipped_policy(policy_set, terrain), terrain, seed, episodes, est)
        _write(path, res)
    return res


#: the deployable set's teachers (docs/results/learning.md): clusters of PPO from the shipped
#: privileged policy (planks and stairs: none, the shipped policy itself is the teacher)
TEACHER_CLUSTERS = {"plane": 100_352, "uphill": 100_352, "logs": 100_352, "planks": 0, "stairs": 0}


def _train(cmd: list[str], log: Path, what: str) -> None:
    _say(f"{what}: rat-hil {' '.join(cmd)} (progress in {log})")
    with log.open("a") as f:
        subprocess.run(
            [str(Path(sys.executable).with_name("rat-hil")), *cmd],
            check=True,
            cwd=REPO,
            stdout=f,
            stderr=subprocess.STDOUT,
        )


def finetune(
    seed: int,
    terrain: str,
    profile: Path | None,
    clusters: int,
    log: Path,
    policy_set: str = "randomized",
) -> Path:
    """`rat-hil train` from the shipped deployable policy on the identified profile (resumed
    from its checkpoint when interrupted); the fine-tuned policy's path. `profile` None: the
    control, the same fine-tune on the shipped ranges and our twin (no profile)."""
    from rat_hil.core.contract import PolicyContract
    from rat_hil.core.provenance import portable_path
    from rat_hil.policy.runtime import OnnxPolicy

    ranges = POLICY_SETS[policy_set][1]
    stem = run_stem(profile, ranges) if profile is not None else "control"
    out = CACHE / "finetune" / f"{set_prefix(policy_set)}{stem}_{terrain}_{clusters}"
    policy = out / "policy.onnx"
    if policy.exists():
        return policy
    shipped = shipped_policy(policy_set, terrain)
    contract = OnnxPolicy(shipped).contract
    history = contract.history_len if isinstance(contract, PolicyContract) else 0
    cmd = [
        "train",
        "--terrain",
        terrain,
        "--obs-mode",
        "estimated",
        "--init-from",
        portable_path(shipped),
        *(["--twin", portable_path(profile)] if profile is not None else []),
        "--randomize",
        portable_path(ranges),
        *(["--history", str(history)] if history else []),
        # the batched envs on both cores (docs/results/train_speed.md), as the set trained
        *(["--envs", "16", "--threads", "2"] if policy_set != "randomized" else []),
        "--steps",
        str(clusters),
        "--seed",
        "0",
        "--checkpoint-every",
        "2",
        "--out",
        portable_path(out),
        "--json",
    ]
    who = f"mystery {seed}" if profile is not None else "control (no profile)"
    _train(cmd, log, f"fine-tune {who} {terrain}")
    return policy


def deployable_teacher(terrain: str) -> Path:
    """The deployable set's teacher of a scene, trained as the set's was (seed 0, cached)."""
    from rat_hil.core.provenance import portable_path
    from rat_hil.policies import POLICY_DIR

    out = CACHE / "teachers" / f"teacher_{terrain}_{TEACHER_CLUSTERS[terrain]}"
    ckpt = out / "checkpoint.pt"
    if not ckpt.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
        cmd = ["train", "--method", "teacher", "--terrain", terrain, "--obs-mode", "estimated"]
        cmd += ["--randomize", portable_path(RANGES_DEPLOY), "--envs", "16", "--threads", "2"]
        cmd += ["--steps", str(TEACHER_CLUSTERS[terrain]), "--seed", "0", "--init-from"]
        cmd += [portable_path(POLICY_DIR / f"{terrain}.onnx"), "--out", portable_path(out)]
        _train([*cmd, "--eval-episodes", "0"], out.with_suffix(".log"), f"teacher {terrain}")
    return ckpt


def redistill(seed: int, terrain: str, profile: Path, clusters: int, log: Path) -> Path:
    """The deployable set's recipe again for one robot: its teacher distilled by DAgger into
    a new student on the ranges centred on the identified profile, with the estimator fitted
    on it (`rat-hil train --method student --twin`); the student's path (cached)."""
    from rat_hil.core.provenance import portable_path

    stem = run_stem(profile, RANGES_DEPLOY)
    out = CACHE / "finetune" / f"deployable_dagger_{stem}_{terrain}_{clusters}"
    policy = out / "policy.onnx"
    if not policy.exists():
        cmd = ["train", "--method", "student", "--teacher"]
        cmd += [portable_path(deployable_teacher(terrain)), "--twin", portable_path(profile)]
        cmd += ["--randomize", portable_path(RANGES_DEPLOY), "--history", "3", "--steps"]
        cmd += [str(clusters), "--dagger-rounds", "6", "--envs", "16", "--threads", "2"]
        _train([*cmd, "--seed", "0", "--out", portable_path(out), "--json"], log, f"mystery {seed}")
    return policy


def closed_loop(
    seeds: list[int],
    terrains: list[str],
    profiles: dict[int, Path],
    clusters: int,
    episodes: int,
    policy_set: str = "randomized",
    method: str = "ppo",
) -> list[dict[str, Any]]:
    """Per (twin, terrain): success before and after the fine-tune (cached per cell). A
    terrain given as TERRAIN:S,S,... runs on those twins only. `policy_set`: POLICY_SETS;
    `method`: ppo (finetune) or, for the deployable set, dagger (redistill)."""
    use_cache_data_dir()
    _, ranges, with_estimator = POLICY_SETS[policy_set]
    prefix = set_prefix(policy_set) + ("dagger_" if method == "dagger" else "")
    rows = []
    for spec in terrains:  # terrain-major: the first scene on every twin first
        terrain, _, only = spec.partition(":")
        for seed in [int(x) for x in only.split(",")] if only else seeds:
            profile = estimator_profile(profiles[seed]) if with_estimator else profiles[seed]
            stem = prefix + run_stem(profile, ranges)
            cell = CACHE / "closed_loop" / f"{stem}_{terrain}_{clusters}_{episodes}.json"
            row = _read(cell)
            if row is None:
                before = shipped_on_mystery(seed, terrain, episodes, policy_set)
                _say(f"mystery {seed} {terrain}: before {before['successes']}/{episodes}")
                t0 = time.monotonic()
                log = CACHE / "finetune" / f"{stem}_{terrain}_{clusters}.log"
                log.parent.mkdir(parents=True, exist_ok=True)
                if method == "dagger":
                    policy = redistill(seed, terrain, profile, clusters, log)
                else:
                    policy = finetune(seed, terrain, profile, clusters, log, policy_set)
                meta = _policy_meta(policy)
                after = evaluate_on_mystery(policy, terrain, seed, episodes)
                row = {
                    "seed": seed,
                    "terrain": terrain,
                    "policy_set": policy_set,
                    "finetune_method": method,
                    "before": before["success_rate"],
                    "after": after["success_rate"],
                    "episodes": episodes,
                    "before_detail": before,
                    "after_detail": after,
                    "finetune_clusters": clusters,
                    "finetune_wall_s": meta.get("train_wall_s"),
                    "profile": meta.get("twin_profile"),
                    "bench_wall_s": round(time.monotonic() - t0, 1),
                }
                _write(cell, row)
            if with_estimator and "estimator_only" not in row:
                only = estimator_only_on_mystery(seed, terrain, episodes, policy_set, profile)
                row = {**row, "estimator_only": only["success_rate"], "estimator_only_detail": only}
                _write(cell, row)
            _say(
                f"mystery {seed} {terrain}: {row['before_detail']['successes']}/{episodes} -> "
                f"{row['after_detail']['successes']}/{episodes}"
            )
            rows.append(row)
    return rows


def control(
    rows: list[dict[str, Any]],
    clusters: int,
    episodes: int,
    terrains: list[str] | None = None,
    policy_set: str = "randomized",
) -> list[dict[str, Any]]:
    """The like-with-like control of the closed loop: the same fine-tune (clusters, seed,
    ranges) without a profile, i.e. more of the shipped policy's own training on our twin,
    evaluated on the closed loop's mystery twins with the same episodes (one fine-tune per
    terrain: it does not depend on the twin). `terrains`: only these (default: the rows')."""
    use_cache_data_dir()
    out = []
    for terrain in terrains or list(dict.fromkeys(r["terrain"] for r in rows)):
        prefix = set_prefix(policy_set)
        log = CACHE / "finetune" / f"{prefix}control_{terrain}_{clusters}.log"
        log.parent.mkdir(parents=True, exist_ok=True)
        policy = finetune(-1, terrain, None, clusters, log, policy_set)
        for r in rows:
            if r["terrain"] != terrain:
                continue
            cell = (
                CACHE
                / "closed_loop"
                / f"{prefix}control_mystery{r['seed']}_{terrain}_{clusters}_{episodes}.json"
            )
            res = _read(cell)
            if res is None:
                res = evaluate_on_mystery(policy, terrain, r["seed"], episodes)
                _write(cell, res)
            _say(f"control mystery {r['seed']} {terrain}: {res['successes']}/{episodes}")
            out.append(
                {"seed": r["seed"], "terrain": terrain, "after": res["success_rate"]}
                | {"detail": res, "finetune_clusters": clusters}
            )
    return out


def _policy_meta(policy: Path) -> dict[str, Any]:
    import onnx

    meta = {p.key: p.value for p in onnx.load(str(policy), load_external_data=False).metadata_props}
    out: dict[str, Any] = {"twin_profile": meta.get("twin_profile")}
    if "train_wall_s" in meta:
        out["train_wall_s"] = round(float(meta["train_wall_s"]), 1)
    return out


# ---- estimator -------------------------------------------------------------------------------
def estimator_row(seed: int, profile: Path, ticks: int, fit_ticks: int) -> dict[str, Any]:
    """Forward RMSE (cluster means, pooled over the five scenes' traces on the mystery twin)
    of the C estimator with the shipped and the re-fitted leg table, and the true-feet floor."""
    import mujoco_twin
    from mujoco_twin import mystery
    from rat_hil.bench.estimator import cluster_means, rms, true_feet_velocity
    from rat_hil.estimation.c_estimator import CEstimator
    from rat_hil.estimation.params import DEFAULT_PARAMS
    from rat_hil.sim.estimator_traces import record
    from rat_hil.sim.profile import load

    cell = CACHE / "estimator" / f"{profile.stem}_{ticks}_{fit_ticks}.json"
    row = _read(cell)
    if row is not None:
        return row
    t0 = time.monotonic()
    prof = load(profile)
    coef, stats = cached_leg_table(profile, fit_ticks)
    refit = DEFAULT_PARAMS.with_legs(coef)
    # beyond the re-fit: the profile's servo model too (slew, latency), as
    # with_servo_of configures a robot's estimator; an unlimited servo as the fastest slew
    # the randomisation knows
    from dataclasses import replace

    from rat_hil.sim.profile import UNLIMITED_SPEED_RAD_S

    servo = refit.with_servo_of(prof.twin_params())
    servo = replace(servo, servo_speed=min(servo.servo_speed, UNLIMITED_SPEED_RAD_S))
    truth = mystery.draw(seed)
    err: dict[str, list[np.ndarray]] = {"before": [], "after": [], "after_servo": [], "floor": []}
    per_scene = {}
    for k, scene in enumerate(mujoco_twin.SCENES):
        trace = record(scene, ticks, EVAL_SEED + k, params=truth)
        true_c = cluster_means(trace.vel, trace.episode_start)[:, 0]
        runs = {
            "before": _c_velocity(trace, CEstimator()),
            "after": _c_velocity(trace, CEstimator(servo_model=refit)),
            "after_servo": _c_velocity(trace, CEstimator(servo_model=servo)),
            "floor": true_feet_velocity(trace),
        }
        scene_rmse = {}
        for name, v in runs.items():
            e = cluster_means(v, trace.episode_start)[:, 0] - true_c
            err[name].append(e)
            scene_rmse[name] = round(float(rms(e)), 4)
        per_scene[scene] = scene_rmse
        _say(f"mystery {seed} {scene}: forward RMSE {scene_rmse}")
    pooled = {n: round(float(rms(np.concatenate(e))), 4) for n, e in err.items()}
    row = {
        "seed": seed,
        "before_rmse": pooled["before"],
        "after_rmse": pooled["after"],
        "floor_rmse": pooled["floor"],
        "after_servo_model_rmse": pooled["after_servo"],
        "servo_model": {
            "servo_speed_rad_s": round(servo.servo_speed, 3),
            "servo_latency_ticks": servo.servo_latency_ticks,
        },
        "per_scene": per_scene,
        "ticks_per_scene": ticks,
        "fit_ticks_per_run": fit_ticks,
        "fit_stats": {k: round(float(v), 3) for k, v in stats.items()},
        "profile_legs": "legacy" if prof.values["legs"] < 0.5 else "realistic",
        "true_legs": truth.legs,
        "wall_s": round(time.monotonic() - t0, 1),
    }
    _write(cell, row)
    return row


def _c_velocity(trace: Any, est: Any) -> np.ndarray:
    out = []
    for t in range(trace.ticks):
        if trace.episode_start[t]:
            est.reset()
        out.append(
            est.step(
                trace.acc[t].astype(np.float32).astype(float),
                trace.gyro[t].astype(np.float32).astype(float),
                trace.contact[t],
                trace.angles[t].astype(float),
            ).vel
        )
    return np.array(out, float)


def estimator(
    seeds: list[int], profiles: dict[int, Path], ticks: int, fit_ticks: int
) -> list[dict[str, Any]]:
    rows = []
    for seed in seeds:
        r = estimator_row(seed, profiles[seed], ticks, fit_ticks)
        _say(
            f"mystery {seed}: estimator forward RMSE {r['before_rmse']:.3f} -> "
            f"{r['after_rmse']:.3f} m/s (floor {r['floor_rmse']:.3f})"
        )
        rows.append(r)
    return rows
