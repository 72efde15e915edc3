"""Twin speed: ticks per second through the env vs raw mj_step on the same model, one run.

    python -m rat_hil.bench.twin_speed [--ticks 20000] [--terrain plane]

The ratio env/raw says what the Python time cluster, reward and env cost on top of the
physics; the realtime factor says how much faster than the robot's 60 Hz tick we simulate.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def raw_ticks_per_s(terrain: str, ticks: int) -> tuple[float, int]:
    import mujoco

    import mujoco_twin

    twin = mujoco_twin.Twin(terrain)
    twin.reset(seed=0)
    model, data = twin.model, twin.data
    n_sub = twin.n_substeps
    t0 = time.perf_counter()
    for _ in range(ticks * n_sub):
        mujoco.mj_step(model, data)
    return ticks / (time.perf_counter() - t0), n_sub


def env_ticks_per_s(terrain: str, ticks: int) -> float:
    from rat_hil.env import RatEnv

    env = RatEnv(terrain)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    clusters = ticks // env.timing.n_step
    actions = rng.uniform(-0.3, 0.3, (clusters, 8))
    t0 = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    elapsed = time.perf_counter() - t0
    env.close()
    return clusters * env.timing.n_step / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--ticks", type=int, default=20000)
    parser.add_argument("--terrain", default="plane")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    from rat_hil.bench.common import write_result

    raw, env = [], []
    n_sub = 0
    for _ in range(args.repeats):  # interleaved, so that machine noise hits both alike
        r, n_sub = raw_ticks_per_s(args.terrain, args.ticks)
        raw.append(r)
        env.append(env_ticks_per_s(args.terrain, args.ticks))
    raw_best, env_best = max(raw), max(env)
    data = {
        "terrain": args.terrain,
        "ticks": args.ticks,
        "substeps_per_tick": n_sub,
        "raw_mj_step_ticks_per_s": raw,
        "env_ticks_per_s": env,
        "ratio_env_over_raw": env_best / raw_best,
        "realtime_factor_env": env_best / 60.0,
        "realtime_factor_raw": raw_best / 60.0,
    }
    command = (
        f"python -m rat_hil.bench.twin_speed --ticks {args.ticks} "
        f"--terrain {args.terrain} --repeats {args.repeats}"
    )
    md = (
        f"# Twin speed ({args.terrain})\n\n"
        f"| path | ticks/s (best of {args.repeats}) | realtime factor (60 Hz) |\n"
        f"|---|---|---|\n"
        f"| raw `mj_step` ({n_sub} substeps/tick) | {raw_best:.0f} | {raw_best / 60:.0f}x |\n"
        f"| `RatEnv.step` (time cluster, reward, env) | {env_best:.0f} | {env_best / 60:.0f}x |\n\n"
        f"Ratio env / raw: **{env_best / raw_best:.2f}** (same model, same run).\n"
        f"All runs: raw {', '.join(f'{x:.0f}' for x in raw)}; "
        f"env {', '.join(f'{x:.0f}' for x in env)}.\n"
    )
    path = write_result(f"twin_speed_{args.terrain}", command, data, md)
    print(md)
    print(f"written to {path}")


if __name__ == "__main__":
    main()
