"""Twin speed: ticks per second through the env vs raw mj_step on the same model, one run.

    python -m rat_hil.bench.twin_speed [--ticks 20000] [--terrain plane] [--obs-mode mean]

The physics baselines, bare calls on the env's own model:
- standing: the robot at zero set points (the robot at rest: few, still contacts);
- replayed: the env's own episode replayed, the per-substep set points it produced from the
  same start states, as a Python loop of mj_step calls and as one `mujoco.rollout` call per
  tick (how the twin steps since it moved its substep loop into C). Same trajectory, same
  contacts, so the same solver work: env/replayed rollout is what the Python time cluster,
  reward and env cost on top of the physics; env/replayed loop is the ratio the issue set
  its goal on (the physics as a Python caller of mj_step gets it).
  (A walking robot's physics costs ~20 % more than a standing one's, so env/standing
  charges that to the Python.)
The realtime factor says how much faster than the robot's 60 Hz tick we simulate.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from rat_hil.core.config import DEFAULT_TICK_HZ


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
    from rat_hil.sim.env import RatEnv

    env = RatEnv(terrain, obs_mode=obs_mode)
    actions = _episode_actions(ticks, env.timing.n_step)
    t0 = time.perf_counter()
    _run_env(env, actions)
    elapsed = time.perf_counter() - t0
    env.close()
    return len(actions) * env.timing.n_step / elapsed


def replayed_ticks_per_s(terrain: str, ticks: int, obs_mode: str = "mean") -> tuple[float, float]:
    """Bare physics along the env's own trajectory: record its per-substep set points
    (untimed), then replay them from the same start states (timed), twice: as a Python loop
    of mj_step calls, and as mujoco.rollout calls as the twin made them (the substep loop in C,
    a tick or a time cluster per call). Returns (mj_step loop, rollout) ticks per second."""
    import mujoco

    from rat_hil.sim.env import RatEnv

    env = RatEnv(terrain, obs_mode=obs_mode)
    twin = env.robot.twin
    model, data = twin.model, twin.data
    kind = mujoco.mjtState.mjSTATE_INTEGRATION
    # every tick's (substeps, user inputs) rows as the twin gave them to rollout: set points
    # first (mjSTATE_USER order), then the applied forces, mocap and equalities (here unused)
    ticks_ctrl: list[np.ndarray] = []
    starts: list[tuple[int, np.ndarray]] = []  # (first tick, state) of every episode

    real_rollout = twin._rollout
    real_reset = twin.reset

    class RecordingRollout:
        def rollout(self, *args: Any, **kwargs: Any) -> Any:
            ticks_ctrl.append(np.array(args[3][0]))
            return real_rollout.rollout(*args, **kwargs)

    def recording_reset(*args: Any, **kwargs: Any) -> None:
        real_reset(*args, **kwargs)
        state = np.empty(mujoco.mj_stateSize(model, kind))
        mujoco.mj_getState(model, data, state, kind)
        starts.append((len(ticks_ctrl), state))

    twin._rollout = RecordingRollout()  # type: ignore[assignment]
    twin.reset = recording_reset  # type: ignore[method-assign]
    try:
        _run_env(env, _episode_actions(ticks, env.timing.n_step))
    finally:
        twin._rollout = real_rollout
        twin.reset = real_reset  # type: ignore[method-assign]
    end_qpos = data.qpos.copy()
    ends = [first for first, _ in starts[1:]] + [len(ticks_ctrl)]
    ctrl, nu = data.ctrl, model.nu
    step = mujoco.mj_step
    t0 = time.perf_counter()
    for (first, state), end in zip(starts, ends, strict=True):
        mujoco.mj_setState(model, data, state, kind)
        for rows in ticks_ctrl[first:end]:
            for row in rows:
                ctrl[:] = row[:nu]
                step(model, data)
    loop_s = time.perf_counter() - t0
    # the replay is the env's trajectory: it ends where the env ended, bit for bit
    assert np.array_equal(data.qpos, end_qpos), "mj_step replay left the env's trajectory"
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.zeros((1, mujoco.mj_stateSize(model, full)))
    user_spec = int(mujoco.mjtState.mjSTATE_USER)
    t0 = time.perf_counter()
    for (first, state), end in zip(starts, ends, strict=True):
        mujoco.mj_setState(model, data, state, kind)
        for rows in ticks_ctrl[first:end]:
            # one call per call of the twin's (a tick, or a time cluster's ticks at once)
            mujoco.mj_getState(model, data, state0[0], full)
            real_rollout.rollout(
                [model],
                [data],
                state0,
                rows[None],
                control_spec=user_spec,
                skip_checks=True,
                nstep=len(rows),
                initial_warmstart=data.qacc_warmstart[None],
                state=np.zeros((1, len(rows), state0.shape[1])),
                sensordata=np.zeros((1, len(rows), model.nsensordata)),
            )
    rollout_s = time.perf_counter() - t0
    assert np.array_equal(data.qpos, end_qpos), "rollout replay left the env's trajectory"
    env.close()
    n_ticks = sum(len(rows) for rows in ticks_ctrl) / twin.n_substeps
    return n_ticks / loop_s, n_ticks / rollout_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--ticks", type=int, default=20000)
    parser.add_argument("--terrain", default="plane")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--obs-mode", default="mean", help="the env's observation mode")
    args = parser.parse_args()
    from rat_hil.bench.common import write_result

    raw, replayed, rolled, env = [], [], [], []
    n_sub = 0
    for _ in range(args.repeats):  # interleaved, so that machine noise hits all alike
        r, n_sub = raw_ticks_per_s(args.terrain, args.ticks)
        raw.append(r)
        loop, roll = replayed_ticks_per_s(args.terrain, args.ticks, args.obs_mode)
        replayed.append(loop)
        rolled.append(roll)
        env.append(env_ticks_per_s(args.terrain, args.ticks, args.obs_mode))
    raw_best, replay_best, roll_best, env_best = max(raw), max(replayed), max(rolled), max(env)
    data = {
        "terrain": args.terrain,
        "obs_mode": args.obs_mode,
        "ticks": args.ticks,
        "substeps_per_tick": n_sub,
        "raw_mj_step_ticks_per_s": raw,
        "replayed_mj_step_ticks_per_s": replayed,
        "replayed_rollout_ticks_per_s": rolled,
        "env_ticks_per_s": env,
        "ratio_env_over_raw": env_best / raw_best,
        "ratio_env_over_replayed": env_best / replay_best,
        "ratio_env_over_replayed_rollout": env_best / roll_best,
        "python_us_per_tick": 1e6 / env_best - 1e6 / roll_best,
        "realtime_factor_env": env_best / DEFAULT_TICK_HZ,
        "realtime_factor_raw": raw_best / DEFAULT_TICK_HZ,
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
        f"{raw_best / DEFAULT_TICK_HZ:.0f}x |\n"
        f"| raw `mj_step` loop, the env's trajectory replayed | {replay_best:.0f} | "
        f"{replay_best / DEFAULT_TICK_HZ:.0f}x |\n"
        "| `mujoco.rollout` as the twin calls it (a cluster per call), the env's trajectory "
        f"replayed | {roll_best:.0f} | "
        f"{roll_best / DEFAULT_TICK_HZ:.0f}x |\n"
        f"| `RatEnv.step` (time cluster, reward, env) | {env_best:.0f} | "
        f"{env_best / DEFAULT_TICK_HZ:.0f}x |\n\n"
        f"Ratio env / replayed `mj_step` loop: **{env_best / replay_best:.2f}**; env / replayed "
        f"rollout (the physics alone, its substep loop in C as the twin runs it): "
        f"**{env_best / roll_best:.2f}** (the same trajectory: {data['python_us_per_tick']:.0f} "
        f"us of Python per tick); env / standing: {env_best / raw_best:.2f} (a standing "
        f"robot's physics is cheaper than a walking one's). Same model, same run.\n"
        f"All runs: standing {runs(raw)}; replayed loop {runs(replayed)}; replayed rollout "
        f"{runs(rolled)}; env {runs(env)}.\n"
    )
    mode = "" if args.obs_mode == "mean" else f"_{args.obs_mode}"
    path = write_result(f"twin_speed_{args.terrain}{mode}", command, data, md)
    print(md)
    print(f"written to {path}")


if __name__ == "__main__":
    main()
