"""Twin speed: ticks per second through the env vs raw mj_step on the same model, one run.

    python -m rat_hil.bench.twin_speed [--ticks 20000] [--terrain plane] [--obs-mode mean]

Two physics baselines, both bare `mj_step` calls on the env's own model:
- standing: the robot at zero set points (the robot at rest: few, still contacts);
- replayed: the env's own episode replayed, the per-substep set points it produced from the
  same start states. Same trajectory, same contacts, so the same solver work: the ratio
  env/replayed is what the Python time cluster, reward and env cost on top of the physics.
  (A walking robot's physics costs ~20 % more than a standing one's, so env/standing
  charges that to the Python.)
The realtime factor says how much faster than the robot's 60 Hz tick we simulate.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np


def raw_ticks_per_s(terrain: str, ticks: int) -> tuple[float, int]:
    """Bare mj_step of the standing robot (zero set points)."""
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


def _episode_actions(ticks: int, n_step: int) -> np.ndarray:
    return np.random.default_rng(0).uniform(-0.3, 0.3, (ticks // n_step, 8))


def _run_env(env: Any, actions: np.ndarray) -> None:
    env.reset(seed=0)
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()


def env_ticks_per_s(terrain: str, ticks: int, obs_mode: str = "mean") -> float:
    from rat_hil.env import RatEnv

    env = RatEnv(terrain, obs_mode=obs_mode)
    actions = _episode_actions(ticks, env.timing.n_step)
    t0 = time.perf_counter()
    _run_env(env, actions)
    elapsed = time.perf_counter() - t0
    env.close()
    return len(actions) * env.timing.n_step / elapsed


def replayed_ticks_per_s(terrain: str, ticks: int, obs_mode: str = "mean") -> float:
    """Bare mj_step along the env's own trajectory: record its set points (untimed), then
    replay them from the same start states (timed)."""
    import mujoco

    from rat_hil.env import RatEnv

    env = RatEnv(terrain, obs_mode=obs_mode)
    model, data = env.robot.twin.model, env.robot.twin.data
    kind = mujoco.mjtState.mjSTATE_INTEGRATION
    rows: list[np.ndarray] = []
    starts: list[tuple[int, np.ndarray]] = []  # (first row, state) of every episode

    real_step = mujoco.mj_step
    real_reset = env.robot.twin.reset

    def recording_step(m: Any, d: Any, *args: Any) -> None:
        rows.append(d.ctrl.copy())
        real_step(m, d, *args)

    def recording_reset(*args: Any, **kwargs: Any) -> None:
        real_reset(*args, **kwargs)
        state = np.empty(mujoco.mj_stateSize(model, kind))
        mujoco.mj_getState(model, data, state, kind)
        starts.append((len(rows), state))

    mujoco.mj_step = recording_step
    env.robot.twin.reset = recording_reset  # type: ignore[method-assign]
    try:
        _run_env(env, _episode_actions(ticks, env.timing.n_step))
    finally:
        mujoco.mj_step = real_step
        env.robot.twin.reset = real_reset  # type: ignore[method-assign]
    end_qpos = data.qpos.copy()
    ends = [first for first, _ in starts[1:]] + [len(rows)]
    ctrl = data.ctrl
    t0 = time.perf_counter()
    for (first, state), end in zip(starts, ends, strict=True):
        mujoco.mj_setState(model, data, state, kind)
        for row in rows[first:end]:
            ctrl[:] = row
            real_step(model, data)
    elapsed = time.perf_counter() - t0
    # the replay is the env's trajectory: it ends where the env ended, bit for bit
    assert np.array_equal(data.qpos, end_qpos), "replay left the env's trajectory"
    n_ticks = len(rows) / env.robot.twin.n_substeps
    env.close()
    return n_ticks / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--ticks", type=int, default=20000)
    parser.add_argument("--terrain", default="plane")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--obs-mode", default="mean", help="the env's observation mode")
    args = parser.parse_args()
    from rat_hil.bench.common import write_result

    raw, replayed, env = [], [], []
    n_sub = 0
    for _ in range(args.repeats):  # interleaved, so that machine noise hits all alike
        r, n_sub = raw_ticks_per_s(args.terrain, args.ticks)
        raw.append(r)
        replayed.append(replayed_ticks_per_s(args.terrain, args.ticks, args.obs_mode))
        env.append(env_ticks_per_s(args.terrain, args.ticks, args.obs_mode))
    raw_best, replay_best, env_best = max(raw), max(replayed), max(env)
    data = {
        "terrain": args.terrain,
        "obs_mode": args.obs_mode,
        "ticks": args.ticks,
        "substeps_per_tick": n_sub,
        "raw_mj_step_ticks_per_s": raw,
        "replayed_mj_step_ticks_per_s": replayed,
        "env_ticks_per_s": env,
        "ratio_env_over_raw": env_best / raw_best,
        "ratio_env_over_replayed": env_best / replay_best,
        "python_us_per_tick": 1e6 / env_best - 1e6 / replay_best,
        "realtime_factor_env": env_best / 60.0,
        "realtime_factor_raw": raw_best / 60.0,
    }
    command = (
        f"python -m rat_hil.bench.twin_speed --ticks {args.ticks} "
        f"--terrain {args.terrain} --repeats {args.repeats} --obs-mode {args.obs_mode}"
    )

    def runs(xs: list[float]) -> str:
        return ", ".join(f"{x:.0f}" for x in xs)

    md = (
        f"# Twin speed ({args.terrain}, observation mode {args.obs_mode})\n\n"
        f"| path | ticks/s (best of {args.repeats}) | realtime factor (60 Hz) |\n"
        f"|---|---|---|\n"
        f"| raw `mj_step`, standing ({n_sub} substeps/tick) | {raw_best:.0f} | "
        f"{raw_best / 60:.0f}x |\n"
        f"| raw `mj_step`, the env's trajectory replayed | {replay_best:.0f} | "
        f"{replay_best / 60:.0f}x |\n"
        f"| `RatEnv.step` (time cluster, reward, env) | {env_best:.0f} | {env_best / 60:.0f}x |\n\n"
        f"Ratio env / replayed: **{env_best / replay_best:.2f}** (the same trajectory: "
        f"{data['python_us_per_tick']:.0f} us of Python per tick); env / standing: "
        f"{env_best / raw_best:.2f} (a standing robot's physics is cheaper than a walking "
        f"one's). Same model, same run.\n"
        f"All runs: standing {runs(raw)}; replayed {runs(replayed)}; env {runs(env)}.\n"
    )
    mode = "" if args.obs_mode == "mean" else f"_{args.obs_mode}"
    path = write_result(f"twin_speed_{args.terrain}{mode}", command, data, md)
    print(md)
    print(f"written to {path}")


if __name__ == "__main__":
    main()
