"""The estimator's servo model uploaded over the link, measured through the SITL.

    python -m rat_hil.bench.estimator_servo_upload [--variant realistic] [--clusters 240]

The SITL runs the firmware against a twin with other servos than the legacy twin's (a
profile of the mujoco_twin variant, default `realistic`: an MG90S behind a 50 Hz PWM frame,
one tick of command latency); the open-loop trot drives it in lockstep, so the trajectory is
the same whatever the estimator holds. The firmware's estimator (RAT_OBS_MODE_ESTIMATED) runs
once with the generated servo model (the legacy twin's: what a robot had before the upload)
and once with the twin's own uploaded as deploy --twin --upload-calibration does
(RAT_EST_SERVO_SET, EstimatorParams.with_servo_of). Reported: the forward RMSE of the cluster
velocity against the twin's forward speed (RAT_SITL_TRUTH.forward_distance over the cluster),
after each episode's first `--skip` clusters (the soft start). Writes
docs/results/estimator_servo_upload.{md,json}.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from rat_hil.bench.common import write_result


def forward_errors(
    port: str, model: tuple[float, float, int] | None, seeds: list[int], clusters: int, skip: int
) -> tuple[np.ndarray, tuple[float, float, int]]:
    """Estimated minus true forward speed per cluster (after `skip` per episode), and the
    servo model the firmware held."""
    from rat_hil.policy.runtime import GaitController
    from rat_hil.robot.link import LinkRobot

    err: list[float] = []
    with LinkRobot(port, obs_mode="estimated") as robot:
        if model is not None:
            robot.set_servo_model(model)
        held = robot.servo_model()
        dt = robot.info.n_step / robot.info.tick_hz
        for seed in seeds:
            gait = GaitController(dt)
            state = robot.reset(seed=seed)
            prev = state.truth["forward_distance"]
            for k in range(clusters):
                state = robot.step(gait.act(state.vel))
                now = state.truth["forward_distance"]
                if k >= skip:
                    err.append(float(state.vel[0]) - (now - prev) / dt)
                prev = now
    return np.asarray(err), held


def main(argv: list[str] | None = None) -> int:
    from mujoco_twin.params import PROFILES
    from rat_hil.estimation.params import DEFAULT_PARAMS
    from rat_hil.protocol import servo_model_hash
    from rat_hil.sim.profile import TwinProfile
    from rat_hil.sim.profile_space import values_of
    from rat_hil.sim.sitl import SitlProcess

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", default="realistic", choices=sorted(PROFILES))
    ap.add_argument("--clusters", type=int, default=240, help="clusters per episode")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--skip", type=int, default=24, help="clusters of each episode not scored")
    args = ap.parse_args(argv)
    twin = PROFILES[args.variant]
    model = DEFAULT_PARAMS.with_servo_of(twin).servo_model()
    rows: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        # the SITL takes a robot's twin as a profile file; remembered in a scratch data dir
        os.environ["RAT_HIL_DATA_DIR"] = str(Path(tmp) / "data")
        path = TwinProfile("00000000", values_of(twin)).write(Path(tmp) / "twin_profile.toml")
        for name, upload in (("generated", None), ("uploaded", model)):
            with SitlProcess("plane", "--twin", str(path)) as proc:
                err, held = forward_errors(proc.path, upload, args.seeds, args.clusters, args.skip)
            rows[name] = {
                "servo_model": list(held),
                "servo_model_hash": f"{servo_model_hash(*held):08x}",
                "clusters": int(err.size),
                "forward_rmse_m_s": round(float(np.sqrt(np.mean(err**2))), 4),
                "forward_bias_m_s": round(float(np.mean(err)), 4),
            }
            print(f"{name}: {rows[name]}")
    gen, up = rows["generated"], rows["uploaded"]
    lines = [
        "# The estimator's servo model, uploaded, through the SITL\n",
        f"The firmware in the SITL against the `{args.variant}` twin (its servos: slew "
        f"{model[0]:.4g} rad/s, {model[2]} tick(s) of command latency), the open-loop trot in "
        f"lockstep on plane, seeds {', '.join(map(str, args.seeds))}, {args.clusters} clusters "
        f"each, the first {args.skip} of each not scored; the estimated forward velocity of "
        "each cluster against the twin's forward speed over it. *generated*: the firmware's "
        "default servo model (the legacy twin's); *uploaded*: the twin's own, uploaded with "
        "RAT_EST_SERVO_SET (what `rat-hil deploy --twin ... --upload-calibration` does).\n",
        "| servo model | slew rad/s | joint lag ms | latency ticks | hash | clusters | "
        "forward RMSE m/s | mean error m/s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, r in rows.items():
        s, t, lat = r["servo_model"]
        lines.append(
            f"| {name} | {s:.4g} | {1e3 * t:.4g} | {lat} | {r['servo_model_hash']} | "
            f"{r['clusters']} | {r['forward_rmse_m_s']:.4f} | {r['forward_bias_m_s']:+.4f} |"
        )
    lines.append(
        f"\nThe uploaded model lowers the forward RMSE from {gen['forward_rmse_m_s']:.4f} to "
        f"{up['forward_rmse_m_s']:.4f} m/s "
        f"({100 * (1 - up['forward_rmse_m_s'] / gen['forward_rmse_m_s']):.0f} % lower).\n"
    )
    command = (
        f"python -m rat_hil.bench.estimator_servo_upload --variant {args.variant} "
        f"--clusters {args.clusters} --seeds {' '.join(map(str, args.seeds))} --skip {args.skip}"
    )
    data = {"variant": args.variant, "seeds": args.seeds, "clusters": args.clusters}
    out = write_result("estimator_servo_upload", command, {**data, **rows}, "\n".join(lines))
    print(f"written to {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
