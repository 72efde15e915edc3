"""The estimator's leg table re-fitted on identified twins (issue 30 item 4, the identify
bench's "estimator" rows):

    python -m rat_hil.bench.identify_estimator [--ticks 3000] [--fit-ticks 2000]

For every mystery twin of docs/results/identify.json (its seed, its identified values: what
`rat-hil identify` fitted from that twin's excitation log), the scene's shipped policy walks
the *true* mystery twin (mujoco_twin.mystery.draw(seed)) and the C estimator runs on what its
robot measures, from power-up (each episode after 20 s standing), twice: with the generated
leg table (the legacy twin's, "before") and with the table fitted on the identified twin
(rat_hil.sim.fit_legs.fit on its TwinParams, what `fit_legs --twin` writes into the profile and
deploy uploads, "after"), and with that table and the identified twin's servo model too
("after, servo model": EstimatorParams.with_servo_of, what `fit_legs --twin` records in the
profile and deploy uploads, RAT_EST_SERVO_SET). Beside them the same filter fed the true foot
tips: the twin's floor of leg odometry. Forward RMSE of the cluster-mean velocity against the
velocimeter. The issue's goal: after < before on every twin, and after within 25 % of the
floor. Writes
docs/results/identify_estimator.{md,json} (the rows rat_hil.bench.identify's "estimator" key
takes: seed, before_rmse, after_rmse, floor_rmse).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from rat_hil.bench.common import write_result

REPO = Path(__file__).resolve().parents[2]
IDENTIFY = REPO / "docs" / "results" / "identify.json"
GOAL_FLOOR = 0.25  # after within 25 % of the true-feet floor


def identified_values(cases: list[dict[str, Any]]) -> dict[int, dict[str, float]]:
    """seed -> {parameter: identified value} from identify.json's cases."""
    out: dict[int, dict[str, float]] = {}
    for c in cases:
        out.setdefault(int(c["seed"]), {})[str(c["param"])] = float(c["identified"])
    return out


def forward_rmse(vel: np.ndarray, trace: Any) -> float:
    from rat_hil.bench.estimator import cluster_means, rms

    est = cluster_means(vel, trace.episode_start)[:, 0]
    true = cluster_means(trace.vel, trace.episode_start)[:, 0]
    return float(rms(est - true))


def estimator_row(
    seed: int,
    values: dict[str, float],
    scene: str = "plane",
    ticks: int = 3000,
    fit_ticks: int = 2000,
    warmup_s: float = 20.0,
) -> dict[str, Any]:
    """One mystery twin: the forward RMSE before and after the leg re-fit, and the floor."""
    from mujoco_twin import mystery
    from rat_hil.bench.estimator import N_STEP, run_estimators, true_feet_velocity
    from rat_hil.estimation.params import DEFAULT_PARAMS
    from rat_hil.sim.estimator_traces import record
    from rat_hil.sim.fit_legs import fit
    from rat_hil.sim.profile_space import twin_params

    truth = mystery.draw(seed)
    identified = twin_params(values)
    warmup = N_STEP * round(warmup_s * 60.0 / N_STEP)
    full = record(scene, ticks, 7000 + seed, params=truth, warmup_ticks=warmup)
    trace = full.episode_ticks()
    coef, stats = fit(fit_ticks, seed, params=identified)
    refit = DEFAULT_PARAMS.with_legs(coef)
    before, _, d0 = run_estimators(full, power_up=True)
    after, _, d1 = run_estimators(full, refit, power_up=True)
    model = refit.with_servo_of(identified)
    # (a servo without a speed limit: with_servo_of's SERVO_SPEED_MAX, a slew never binding)
    servo, _, d2 = run_estimators(full, model, power_up=True)
    floor = true_feet_velocity(trace)
    row = {
        "seed": seed,
        "scene": scene,
        "before_rmse": round(forward_rmse(before, trace), 4),
        "after_rmse": round(forward_rmse(after, trace), 4),
        "after_servo_model_rmse": round(forward_rmse(servo, trace), 4),
        "floor_rmse": round(forward_rmse(floor, trace), 4),
        "legs_true": truth.legs,
        "legs_identified": identified.legs,
        "fit_rms_mm": [round(float(stats[f"leg{k}_rms_mm"]), 2) for k in range(4)],
        "c_vs_python_max_abs": float(f"{max(d0, d1, d2):.3g}"),
        "episodes": int(trace.episode_start.sum()),
    }
    row["lower"] = row["after_rmse"] < row["before_rmse"]
    row["within_floor_goal"] = row["after_rmse"] <= (1.0 + GOAL_FLOOR) * row["floor_rmse"]
    return row


def markdown(d: dict[str, Any]) -> str:
    lines = [
        "# The estimator's leg table re-fitted on identified twins (issue 30 item 4)",
        "",
        "Per mystery twin of docs/results/identify.json: the scene's shipped policy walks the "
        f"true twin ({d['ticks']} ticks, each episode after {d['warmup_s']:g} s standing, the "
        "estimator from power-up); the C estimator's forward RMSE of the cluster-mean velocity "
        "with the generated leg table (before) and with the table fitted on the identified "
        f"twin (after; `fit_legs.fit`, {d['fit_ticks']} ticks per scene and driver), beside "
        "the same filter fed the true foot tips (floor). Goal: after < before on every twin "
        f"and after within {GOAL_FLOOR:.0%} of the floor.",
        "",
        "| seed | legs true / identified | before m/s | after m/s | after, servo model m/s "
        "| floor m/s | lower | within 25 % of floor | fit residual mm | C vs Python |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in d["estimator"]:
        lines.append(
            f"| {r['seed']} | {r['legs_true']} / {r['legs_identified']} | {r['before_rmse']:.4f} "
            f"| {r['after_rmse']:.4f} | {r['after_servo_model_rmse']:.4f} "
            f"| {r['floor_rmse']:.4f} | {'yes' if r['lower'] else 'no'} "
            f"| {'yes' if r['within_floor_goal'] else 'no'} | "
            f"{', '.join(f'{x:.1f}' for x in r['fit_rms_mm'])} | {r['c_vs_python_max_abs']:.2g} |"
        )
    s = d["summary"]
    lines += [
        "",
        f"Lower on {s['lower']} of {s['twins']} twins; within {GOAL_FLOOR:.0%} of the floor on "
        f"{s['within_floor_goal']} of {s['twins']} (with the identified servo model too: "
        f"{s['within_floor_goal_servo_model']} of {s['twins']}).",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=3000, help="episode ticks per twin")
    ap.add_argument("--fit-ticks", type=int, default=2000, help="ticks per fit run")
    ap.add_argument("--scene", default="plane")
    args = ap.parse_args(argv)
    data = json.loads(IDENTIFY.read_text())
    values = identified_values(data["cases"])
    if not values:
        print(f"identify_estimator: {IDENTIFY} has no identified cases: run rat_hil.bench.identify")
        return 2
    rows = []
    for seed, vals in sorted(values.items()):
        row = estimator_row(seed, vals, args.scene, args.ticks, args.fit_ticks)
        print(row, flush=True)
        rows.append(row)
    out = {
        "ticks": args.ticks,
        "fit_ticks": args.fit_ticks,
        "warmup_s": 20.0,
        "identify_date": data.get("date"),
        "estimator": rows,
        "summary": {
            "twins": len(rows),
            "lower": sum(r["lower"] for r in rows),
            "within_floor_goal": sum(r["within_floor_goal"] for r in rows),
            "within_floor_goal_servo_model": sum(
                r["after_servo_model_rmse"] <= (1.0 + GOAL_FLOOR) * r["floor_rmse"] for r in rows
            ),
        },
    }
    cmd = "python -m rat_hil.bench.identify_estimator"
    if args.ticks != 3000:
        cmd += f" --ticks {args.ticks}"
    if args.fit_ticks != 2000:
        cmd += f" --fit-ticks {args.fit_ticks}"
    if args.scene != "plane":
        cmd += f" --scene {args.scene}"
    path = write_result("identify_estimator", cmd, out, markdown(out))
    print(f"wrote {path.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
