"""How much of the estimator's velocity error is its servo model: a sweep on twin traces.

    python -m rat_hil.bench.estimator_servo_model [--profile realistic] [--ticks 3000]

The estimator's leg odometry knows the commanded servo angles, not the joints' (hobby servos
report nothing): it models the servo as a slew at `servo_speed` and a first-order lag
`joint_tau` behind it (rat_hil.estimation.params), fitted on the legacy twin, whose servo acts
on a command in the same tick. The realistic twin's MG90S-class servo acts one tick later
(mujoco_twin.params ServoModel.realistic: latency_ticks 1). This bench runs the Python
reference (the same filter as the C core) on traces of the profile's twin driven by each
scene's shipped policy, with the commanded angles delayed by 0-2 ticks and a grid of joint
lags, and reports the cluster-mean forward-velocity RMSE against the twin's velocimeter
beside the same filter on the twin's true foot tips (the floor of leg odometry there).
A measurement for choosing the next estimator version, not a change of the shipped one:
its output is not a policy's input. Writes docs/results/estimator_servo_model_<profile>.{md,json}.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from typing import Any

import numpy as np

from rat_hil.bench.common import write_result
from rat_hil.bench.estimator import cluster_means, rms, true_feet_velocity

LATENCIES = (0, 1, 2)
JOINT_TAUS = (0.0, 0.008, 0.017, 0.025)


def forward_rmse(trace: Any, latency: int, joint_tau: float) -> float:
    """Cluster-mean forward-velocity RMSE of the reference estimator whose servo model
    (servo_latency_ticks, joint_tau) acts on each command `latency` ticks late and lags it
    by `joint_tau`."""
    from rat_hil.estimation.params import DEFAULT_PARAMS
    from rat_hil.estimation.reference import ReferenceEstimator

    est = ReferenceEstimator(
        params=replace(DEFAULT_PARAMS, joint_tau=joint_tau, servo_latency_ticks=latency)
    )
    out = []
    for t in range(trace.ticks):
        if trace.episode_start[t]:
            est.reset()
        cmd = trace.angles[t].astype(float)
        out.append(est.step(trace.acc[t], trace.gyro[t], trace.contact[t], cmd).vel)
    err = cluster_means(np.array(out), trace.episode_start) - cluster_means(
        trace.vel, trace.episode_start
    )
    return float(rms(err[:, 0]))


def scene_sweep(scene: str, ticks: int, seed: int, profile: str) -> dict[str, Any]:
    from mujoco_twin.params import PROFILES
    from rat_hil.sim.estimator_traces import record

    trace = record(scene, ticks, seed, params=None if profile == "legacy" else PROFILES[profile])
    grid = {
        f"{lat}:{tau}": round(forward_rmse(trace, lat, tau), 4)
        for lat in LATENCIES
        for tau in JOINT_TAUS
    }
    floor = cluster_means(true_feet_velocity(trace), trace.episode_start)
    true_c = cluster_means(trace.vel, trace.episode_start)
    return {
        "grid": grid,
        "true_feet": round(float(rms(floor[:, 0] - true_c[:, 0])), 4),
        "shipped": grid[f"0:{JOINT_TAUS[2]}"],
    }


def main(argv: list[str] | None = None) -> None:
    from mujoco_twin import SCENES
    from mujoco_twin.params import PROFILES
    from rat_hil.estimation.params import DEFAULT_PARAMS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="realistic", choices=sorted(PROFILES))
    ap.add_argument("--ticks", type=int, default=3000, help="ticks per scene trace")
    ap.add_argument("--seed", type=int, default=10000)
    args = ap.parse_args(argv)
    assert DEFAULT_PARAMS.joint_tau == JOINT_TAUS[2], "the shipped joint lag is in the grid"
    scenes = {}
    for scene in SCENES:
        scenes[scene] = scene_sweep(scene, args.ticks, args.seed, args.profile)
        print(f"{scene}: {scenes[scene]}", flush=True)
    head = " | ".join(
        f"lat {lat} / tau {1e3 * tau:g} ms" for lat in LATENCIES for tau in JOINT_TAUS
    )
    lines = [
        f"# The estimator's servo model on the {args.profile} twin\n",
        "Cluster-mean forward-velocity RMSE (m/s) of the Python reference estimator (the C "
        "core's filter) on one trace per scene (the shipped privileged policy driving the "
        f"twin, {args.ticks} ticks, seed {args.seed}), its leg odometry fed the commanded "
        "angles *lat* ticks late and lagging them by *tau*. The shipped estimator is lat 0 / "
        f"tau {1e3 * DEFAULT_PARAMS.joint_tau:g} ms; *true feet*: the same filter on the "
        "twin's true foot tips. Goal (issue 9): 0.05 m/s.\n",
        f"| scene | {head} | true feet |",
        "|---|" + "---|" * (len(LATENCIES) * len(JOINT_TAUS) + 1),
    ]
    for scene, r in scenes.items():
        best = min(r["grid"].values())
        cells = [(f"**{v:.3f}**" if v == best else f"{v:.3f}") for v in r["grid"].values()]
        lines.append(f"| {scene} | " + " | ".join(cells) + f" | {r['true_feet']:.3f} |")
    command = (
        f"python -m rat_hil.bench.estimator_servo_model --profile {args.profile} "
        f"--ticks {args.ticks} --seed {args.seed}"
    )
    path = write_result(
        f"estimator_servo_model_{args.profile}",
        command,
        {
            "profile": args.profile,
            "ticks": args.ticks,
            "seed": args.seed,
            "latencies": list(LATENCIES),
            "joint_taus": list(JOINT_TAUS),
            "scenes": scenes,
        },
        "\n".join(lines) + "\n",
    )
    print(f"written to {path}")


if __name__ == "__main__":
    main()
