"""The report of issue 30's downstream checks (rat_hil/bench/identify_loop.py): the markdown
of the closed loop and of the estimator re-fit in docs/results/identify.md, and what their
numbers say against the issue's goals (written from the numbers, so that a re-run cannot keep
a stale text)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rat_hil.bench.identify_loop import EVAL_SEED, GOAL_AFTER, GOAL_FLOOR, POLICY_SETS


def closed_loop_markdown(
    rows: list[dict[str, Any]],
    note: str,
    flags: dict[int, str] | None = None,
    controls: list[dict[str, Any]] | None = None,
) -> list[str]:
    """`flags`: per seed, what its fit said it could not identify (the profile column);
    `controls`: the same fine-tune without a profile (control)."""
    flags = flags or {}
    ctl = {(c["seed"], c["terrain"]): c for c in controls or []}
    if not rows:
        return []
    seeds = sorted({r["seed"] for r in rows})
    terrains = list(dict.fromkeys(r["terrain"] for r in rows))
    clusters = sorted({r["finetune_clusters"] for r in rows})
    episodes = sorted({r["episodes"] for r in rows})
    policy_set = rows[0].get("policy_set", "randomized")
    directory, ranges, with_estimator = POLICY_SETS[policy_set]
    ranges_name = f"rat_hil/training/{ranges.name}"
    history = " --history 3 --envs 16 --threads 2" if policy_set != "randomized" else ""
    n = "/".join(map(str, clusters))
    if rows[0].get("finetune_method") == "dagger":
        title = "a new student distilled on the identified profile (DAgger)"
        how = (
            f"a new student: the set's teacher of the scene distilled by DAgger for {n} "
            "clusters with `rat-hil train --method student --teacher <the set's teacher> "
            f"--twin <identified profile> --randomize {ranges_name} --history 3 "
            "--dagger-rounds 6 --envs 16 --threads 2 --seed 0` (the teacher as the set's: "
            "deployable_teacher; the ranges centred on the profile). 'before' is this "
            "method's control too: the shipped student is the same recipe, seed and budget "
            "without the profile"
        )
    else:
        title = "a fine-tune on the identified profile"
        how = (
            f"that policy fine-tuned for {n} clusters with `rat-hil train "
            "--obs-mode estimated --init-from <that policy> --twin <identified profile> "
            f"--randomize {ranges_name}{history} --seed 0` (the ranges centred on the "
            "profile, rat_hil.sim.profile.centred_randomization)"
        )
    out = [
        f"## Closed loop: the {policy_set} set before and after {title}\n",
        f"Mystery twins {', '.join(map(str, seeds))} on {', '.join(terrains)}. 'before': the "
        f"shipped policy (rat_hil/policies/{directory}/<terrain>.onnx, estimated "
        "observation, the shipped estimator) on the mystery twin itself, as a robot without "
        f"a profile would run it; 'after': {how}, evaluated on the same mystery "
        f"twin with the same {'/'.join(map(str, episodes))} episode seeds (from {EVAL_SEED}). "
        "The fine-tune sees the profile only. Success as docs/learning.md defines it.\n",
    ]
    import mujoco_twin

    walls = [r["finetune_wall_s"] for r in rows if r.get("finetune_wall_s")]
    left = [t for t in mujoco_twin.SCENES if t not in terrains]
    out.append(
        f"Subset: twins {', '.join(map(str, seeds))} on {', '.join(terrains)}"
        + (f" (not run: {', '.join(left)})" if left else " (every scene)")
        + "; every twin, so that those the shipped policy already walks count if a "
        f"fine-tune breaks them. One fine-tune per cell, training seed 0, "
        f"{'/'.join(map(str, clusters))} clusters "
        + (
            "(6 DAgger rounds)"
            if rows[0].get("finetune_method") == "dagger"
            else f"({'/'.join(str(c // 2048) for c in clusters)} PPO updates of 2048)"
        )
        + (
            f", {min(walls):.0f}-{max(walls):.0f} s each (this machine; its load in the JSON)"
            if walls
            else ""
        )
        + ": a fraction of the issue's budget of 20 minutes per scene on 2 cores, chosen "
        "for the compute of the session that ran it; the spread over training seeds is not "
        "measured. The profiles are the fits written as `rat-hil identify --accept-partial` "
        "would write them: the CLI writes none for a fit above BAD_LOSS nor, without "
        "--accept-partial, for one with a parameter it could not identify; they are "
        "fine-tuned on all the same, with the fit's flags in the last column. "
        + (
            "The profile carries the estimator fitted on it (estimator_profile: the leg "
            "table re-fitted on the profile's twin and its servo model, as `python -m "
            "rat_hil.sim.fit_legs --twin` writes them and deploy --twin uploads them): the "
            "fine-tune and 'after' run that estimator, 'before' and the control the shipped "
            "one.\n"
            if with_estimator
            else "These fine-tunes ran before `rat-hil train --twin` gave its envs the "
            "profile's estimator: they trained with the shipped estimator, while 'after' "
            "was evaluated with the profile's servo model in the estimator (the policy's "
            "contract names the profile, and evaluate configures its estimator from it), "
            "the shipped leg table in both.\n"
        )
    )
    if note:
        out.append(note + "\n")
    out += [
        "| seed | terrain | before | estimator only | after | control (no profile) | speed "
        "before / after cm/s | fine-tune wall s | profile: not identifiable |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        b, a = r["before_detail"], r["after_detail"]
        e = r.get("estimator_only_detail")
        only = "-" if e is None else f"{e['successes']}/{e['episodes']}"
        out.append(
            f"| {r['seed']} | {r['terrain']} | {b['successes']}/{b['episodes']} | {only} | "
            f"{a['successes']}/{a['episodes']} | {_ctl(ctl.get((r['seed'], r['terrain'])))} | "
            f"{b['velocity_cm_s']:.1f} / "
            f"{a['velocity_cm_s']:.1f} | {r['finetune_wall_s'] or '-'} | "
            f"{flags.get(r['seed'], '-') or '-'} |"
        )
    out += ["", *closed_loop_reading(rows), ""]
    with_only = [r for r in rows if "estimator_only" in r]
    if with_only:
        out.append(
            "'estimator only': the shipped policy, not fine-tuned, with the estimator fitted "
            "on the profile (what `rat-hil deploy <shipped policy> --twin <profile> "
            "--upload-calibration` runs): mean success "
            f"{100 * float(np.mean([r['estimator_only'] for r in with_only])):.0f} % over "
            f"{len(with_only)} cells, against "
            f"{100 * float(np.mean([r['before'] for r in with_only])):.0f} % before and "
            f"{100 * float(np.mean([r['after'] for r in with_only])):.0f} % after the "
            "fine-tune.\n"
        )
    if ctl:
        mine = [r for r in rows if (r["seed"], r["terrain"]) in ctl]
        a = float(np.mean([r["after"] for r in mine]))
        c = float(np.mean([ctl[(r["seed"], r["terrain"])]["after"] for r in mine]))
        b = float(np.mean([r["before"] for r in mine]))
        beats = sum(r["after"] > ctl[(r["seed"], r["terrain"])]["after"] for r in mine)
        loses = sum(r["after"] < ctl[(r["seed"], r["terrain"])]["after"] for r in mine)
        out += [
            "'control (no profile)': the same fine-tune (clusters, seed 0, the shipped "
            f"ranges of {ranges_name}) without `--twin`, i.e. more of "
            "the shipped policy's own training on our twin, one per terrain, evaluated on "
            f"each mystery twin with the same episodes. On the {len(mine)} cells that have "
            f"it: before {100 * b:.0f} %, control {100 * c:.0f} %, fine-tuned on the "
            f"identified profile {100 * a:.0f} %; the profile's fine-tune beats the "
            f"control in {beats} cells and loses in {loses}.\n",
        ]
        for word, sign in (("better", 1), ("worse", -1)):
            far = [
                r
                for r in mine
                if sign * (r["after"] - ctl[(r["seed"], r["terrain"])]["after"]) >= 0.25
            ]
            if far:
                out.append(
                    f"The profile's fine-tune {word} than the control by a quarter of the "
                    "episodes or more: "
                    + "; ".join(
                        f"mystery {r['seed']} on {r['terrain']} (its profile: "
                        f"{flags.get(r['seed']) or 'every parameter identified'})"
                        for r in far
                    )
                    + ".\n"
                )
    return out


def _ctl(c: dict[str, Any] | None) -> str:
    return "-" if c is None else f"{c['detail']['successes']}/{c['detail']['episodes']}"


def closed_loop_reading(rows: list[dict[str, Any]]) -> list[str]:
    out = []
    for terrain in dict.fromkeys(r["terrain"] for r in rows):
        mine = [r for r in rows if r["terrain"] == terrain]
        b = float(np.mean([r["before"] for r in mine]))
        a = float(np.mean([r["after"] for r in mine]))
        better = sum(r["after"] > r["before"] for r in mine)
        worse = sum(r["after"] < r["before"] for r in mine)
        out.append(
            f"- {terrain}: mean success {100 * b:.0f} % before, {100 * a:.0f} % after "
            f"(better on average: {'met' if a > b else 'NOT met'}; >= 60 % after: "
            f"{'met' if a >= GOAL_AFTER else 'NOT met'}); better on {better}, worse on "
            f"{worse} of {len(mine)} twins."
        )
    b = float(np.mean([r["before"] for r in rows]))
    a = float(np.mean([r["after"] for r in rows]))
    out.append(
        f"- all {len(rows)} cells: mean success {100 * b:.0f} % before, {100 * a:.0f} % after "
        f"(better on average: {'met' if a > b else 'NOT met'}; >= 60 % after: "
        f"{'met' if a >= GOAL_AFTER else 'NOT met'}); better in "
        f"{sum(r['after'] > r['before'] for r in rows)}, the same in "
        f"{sum(r['after'] == r['before'] for r in rows)}, worse in "
        f"{sum(r['after'] < r['before'] for r in rows)}; >= 60 % after in "
        f"{sum(r['after'] >= GOAL_AFTER for r in rows)} of {len(rows)} cells."
    )
    return out


def estimator_markdown(rows: list[dict[str, Any]]) -> list[str]:
    if not rows:
        return []
    r0 = rows[0]
    out = [
        "## Estimator: the leg table re-fitted on the identified profile\n",
        "Per mystery twin, the C estimator (libratfw, default tuning) on traces of the "
        f"mystery twin itself (each scene's privileged shipped policy walking it, "
        f"{r0['ticks_per_scene']} ticks per scene, trace seeds from {EVAL_SEED}): the RMS "
        "error of the cluster-mean (5 ticks) forward velocity, pooled over the five scenes. "
        "'before': the shipped leg table (rat_hil/estimation/leg_geometry.py, our twin's "
        "legs); 'after': the table re-fitted on the identified profile's twin "
        f"(rat_hil.sim.fit_legs.fit on the profile, {r0['fit_ticks_per_run']} ticks per "
        "scene and driver; EstimatorParams.with_legs); 'floor': the same filter fed the "
        "mystery twin's true foot tips (rat_hil.bench.estimator.true_feet_velocity). Goal: "
        "after < before on every twin and after <= 1.25 x floor. 'after + servo' (beyond the "
        "issue's re-fit): the re-fitted table and the profile's servo model (its slew and "
        "latency, EstimatorParams.with_servo_of), as a robot with those servos would be "
        "configured.\n",
        "| seed | legs true / profile | before m/s | after m/s | floor m/s | after / floor "
        "| lower | within 25 % of floor | after + servo m/s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ratio = r["after_rmse"] / r["floor_rmse"] if r["floor_rmse"] > 0 else math.inf
        out.append(
            f"| {r['seed']} | {r['true_legs']} / {r['profile_legs']} | {r['before_rmse']:.3f} | "
            f"{r['after_rmse']:.3f} | {r['floor_rmse']:.3f} | {ratio:.2f} | "
            f"{'yes' if r['after_rmse'] < r['before_rmse'] else 'NO'} | "
            f"{'yes' if ratio <= GOAL_FLOOR else 'NO'} | {r['after_servo_model_rmse']:.3f} |"
        )
    lower = sum(r["after_rmse"] < r["before_rmse"] for r in rows)
    near = sum(r["after_rmse"] <= GOAL_FLOOR * r["floor_rmse"] for r in rows)
    out += [
        "",
        f"Lower after the re-fit on {lower} of {len(rows)} twins (goal: every one: "
        f"{'met' if lower == len(rows) else 'NOT met'}); within 25 % of the true-feet floor "
        f"on {near} of {len(rows)} (goal: every one: "
        f"{'met' if near == len(rows) else 'NOT met'}).",
        "",
        "Another measurement of the same re-fit, on the plane with the estimator running "
        "from power-up: `python -m rat_hil.bench.identify_estimator` -> "
        "identify_estimator.md.",
        "",
        "Per scene (forward RMSE m/s, before / after / after + servo / floor):\n",
        "| seed | " + " | ".join(r0["per_scene"]) + " |",
        "|---|" + "---|" * len(r0["per_scene"]),
    ]
    for r in rows:
        out.append(
            f"| {r['seed']} | "
            + " | ".join(
                f"{v['before']:.3f} / {v['after']:.3f} / {v['after_servo']:.3f} / {v['floor']:.3f}"
                for v in r["per_scene"].values()
            )
            + " |"
        )
    out.append("")
    return out
