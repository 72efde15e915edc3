"""Training speed (issue 29 item 4): `rat-hil train` ticks/s on all cores, PPO updates
included, over the single-core raw `mj_step` rate of the same trajectory, in one run.

    python -m rat_hil.bench.train_speed [--updates 4] [--obs-mode estimated] [--envs 16]

Every configuration is the time-cluster learner (its default hyper-parameters: N_B = 2048,
10 epochs of minibatch 64) from the same seed on the nominal twin:
- `default`: what `rat-hil train` runs without options (VecRunner, 2 envs, in-process);
- `processes`: VecRunner with 2 worker processes over --envs envs (pipes);
- `threads-1`, `threads-N`: rat_hil.training.batch, --envs envs in this process stepped as
  one vectorised computation, each env's time cluster one mujoco.rollout call, the physics
  on 1 or N threads (`rat-hil train --threads`).
Every run records every env's per-substep set points and episode start states as it trains
(its twins' run_block and reset wrapped: rat_hil.bench.twin_speed's replay, per env); after
training they are replayed as a Python loop of bare `mj_step` on one core (the raw rate),
and the replay must end in each env's final state bit for bit. ratio = training ticks/s /
raw ticks/s, where a training tick is one of a transition's N_step ticks (the reset
clusters' physics is replayed but not counted as training). Beside the wall clock, each run
reports its CPU time over the learner's clock (all threads), the part of it in the physics
calls and in the PPO update, which say what 2 idle cores would give on a shared machine.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from typing import Any

import numpy as np


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def _cpu() -> tuple[float, float, float]:
    """(wall s, the machine's busy CPU s from /proc/stat, this process's and its waited-for
    children's CPU s): the difference of two, over their wall time, is how many cores other
    work (other users' processes) kept busy meanwhile."""
    import resource

    busy = 0.0
    try:
        with open("/proc/stat") as f:
            fields = [int(v) for v in f.readline().split()[1:]]
        # user nice system idle iowait irq softirq steal: all but idle and iowait
        busy = (sum(fields[:8]) - fields[3] - fields[4]) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        pass
    own = sum(
        resource.getrusage(who).ru_utime + resource.getrusage(who).ru_stime
        for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
    )
    return time.perf_counter(), busy, own


def _own_cpu() -> float:
    """This process's and its waited-for children's CPU s (all their threads), as _cpu()."""
    return _cpu()[2]


def _others(a: tuple[float, float, float], b: tuple[float, float, float]) -> float:
    """Cores other work kept busy between two _cpu() snapshots."""
    return max(0.0, ((b[1] - a[1]) - (b[2] - a[2])) / max(b[0] - a[0], 1e-9))


class _Recorder:
    """Wraps a twin's run_block (the physics of every cluster, Twin.step_ticks' and the
    batched envs' alike) and reset: the inputs of every cluster, every episode's start state
    and the final qpos, as the training ran them, and the CPU time of the physics calls (the
    calling thread's: the rollout runs on it)."""

    def __init__(self, twin: Any) -> None:
        import mujoco

        self.twin = twin
        self.rows: list[np.ndarray] = []
        self.starts: list[tuple[int, np.ndarray]] = []
        self.physics_cpu_s = 0.0
        self.kind = mujoco.mjtState.mjSTATE_INTEGRATION
        real_run, real_reset = twin.run_block, twin.reset

        def run_block(n_ticks: int, runner: Any = None) -> None:
            c0 = time.thread_time()
            real_run(n_ticks, runner)
            self.physics_cpu_s += time.thread_time() - c0
            self.rows.append(twin._block_bufs[n_ticks][2][0].copy())

        def reset(*args: Any, **kwargs: Any) -> None:
            real_reset(*args, **kwargs)
            m, d = twin.model, twin.data
            state = np.empty(mujoco.mj_stateSize(m, self.kind))
            mujoco.mj_getState(m, d, state, self.kind)
            self.starts.append((len(self.rows), state))

        twin.run_block, twin.reset = run_block, reset
        # the state the runner's construction reset left (the first reset was before us)
        state = np.empty(mujoco.mj_stateSize(twin.model, self.kind))
        mujoco.mj_getState(twin.model, twin.data, state, self.kind)
        self.starts.append((0, state))

    def final_qpos(self) -> np.ndarray:
        return self.twin.data.qpos.copy()


def _replay(
    recorders: list[_Recorder], finals: list[np.ndarray], scene: str
) -> tuple[float, int, float]:
    """Bare mj_step along every env's recorded trajectory on one core: (ticks/s, ticks, CPU
    us per tick)."""
    import mujoco

    import mujoco_twin

    twin = mujoco_twin.Twin(scene)  # the nominal model, as the envs' (no randomisation)
    model, data = twin.model, twin.data
    n_sub, nu, step = twin.n_substeps, model.nu, mujoco.mj_step
    ctrl = data.ctrl
    substeps = 0
    t0, c0 = time.perf_counter(), time.process_time()
    for rec, final in zip(recorders, finals, strict=True):
        ends = [first for first, _ in rec.starts[1:]] + [len(rec.rows)]
        for (first, state), end in zip(rec.starts, ends, strict=True):
            mujoco.mj_setState(model, data, state, rec.kind)
            for rows in rec.rows[first:end]:
                for row in rows:
                    ctrl[:] = row[:nu]
                    step(model, data)
                substeps += rows.shape[0]
        if not np.array_equal(data.qpos, final):
            raise AssertionError("the mj_step replay left the training's trajectory")
    elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
    ticks = substeps // n_sub
    return substeps / n_sub / elapsed, ticks, cpu / max(ticks, 1) * 1e6


def _train(
    name: str,
    updates: int,
    obs_mode: str,
    terrain: str,
    n_envs: int,
    n_workers: int,
    threads: int,
    record: bool,
    minibatch: int = 64,
    overlap: bool = False,
) -> dict[str, Any]:
    from rat_hil.training.config import TrainConfig
    from rat_hil.training.learner import Trainer

    cfg = TrainConfig(
        terrain=terrain,
        obs_mode=obs_mode,
        seed=0,
        n_envs=n_envs,
        n_workers=n_workers,
        threads=threads,
        steps=updates * 2048,
        checkpoint_every=10**6,
        minibatch=minibatch,
        overlap=overlap,
    )
    recorders: list[_Recorder] = []
    finals: list[np.ndarray] = []
    # this process's CPU time over the learner's clock: from the envs' first reset to the
    # last update's end (its checkpoint, the curve's plot and the runner's start-up aside),
    # and the update's (the thread that runs it)
    clock = {"start": 0.0, "checkpoint": 0.0, "update": 0.0}

    class Recording(Trainer):
        def make_runner(self) -> Any:
            runner = super().make_runner()
            if record and runner.envs():
                recorders.extend(_Recorder(e.unwrapped.robot.twin) for e in runner.envs())
                real_close = runner.close

                def close() -> None:
                    finals.extend(r.final_qpos() for r in recorders)
                    real_close()

                runner.close = close  # type: ignore[method-assign]
            clock["start"] = _own_cpu()
            return runner

        def _learn(self, buf: Any) -> dict[str, float]:
            c0 = time.thread_time()
            out = super()._learn(buf)
            clock["update"] += time.thread_time() - c0
            return out

        def checkpoint(self) -> None:
            c0 = _own_cpu()
            super().checkpoint()
            clock["checkpoint"] += _own_cpu() - c0

    with tempfile.TemporaryDirectory() as out:
        tr = Recording(cfg, out, resume=False)
        load0, cpu0 = _load(), _cpu()
        t0 = time.perf_counter()
        tr.train()
        wall = time.perf_counter() - t0
        load1, cpu1 = _load(), _cpu()
        train_cpu = cpu1[2] - clock["start"] - clock["checkpoint"]
    ticks = tr.clusters * cfg.n_step
    collect_s = sum(cfg.buffer_size / r["clusters_per_s"] for r in tr.rows)
    # the learner's clock (collection and updates; not the runner's start-up, which for
    # worker processes is seconds of imports): what a long run's rate converges to
    train_s = tr.wall_s
    result = {
        "name": name,
        "n_envs": n_envs,
        "n_workers": n_workers,
        "threads": threads,
        "minibatch": minibatch,
        "overlap": overlap,
        "n_step": cfg.n_step,
        "updates": tr.update,
        "clusters": tr.clusters,
        "ticks": ticks,
        "wall_s": train_s,
        "wall_with_startup_s": wall,
        "ticks_per_s": ticks / train_s,
        "collect_s": collect_s,
        "update_s": train_s - collect_s,
        "collect_ticks_per_s": ticks / collect_s,
        "load_before": load0,
        "load_after": load1,
        "other_work_cores": _others(cpu0, cpu1),
        # this process's CPU time (all its threads, and worker processes once joined) per
        # training tick over the learner's clock (the interval training ticks/s counts): what
        # the run costs, whatever else the machine was doing; and over the whole call, the
        # runner's start-up, the final checkpoint and its plot included
        "cpu_us_per_tick": train_cpu / ticks * 1e6,
        "cpu_us_per_tick_with_startup": (cpu1[2] - cpu0[2]) / ticks * 1e6,
        "update_cpu_us_per_tick": clock["update"] / ticks * 1e6,
    }
    if recorders:  # the physics calls' CPU, every cluster's (the reset clusters' too)
        result["physics_cpu_us_per_tick"] = sum(r.physics_cpu_s for r in recorders) / ticks * 1e6
    if record:
        result["_recorders"], result["_finals"] = recorders, finals
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--updates", type=int, default=4, help="PPO updates per configuration")
    parser.add_argument("--obs-mode", default="estimated")
    parser.add_argument("--terrain", default="plane")
    parser.add_argument("--envs", type=int, default=16)
    parser.add_argument("--threads", type=int, default=os.cpu_count() or 2)
    parser.add_argument(
        "--repeats", type=int, default=2, help="runs of each row, interleaved; the best is kept"
    )
    parser.add_argument(
        "--skip-baselines", action="store_true", help="only the headline run and its replay"
    )
    args = parser.parse_args()
    from rat_hil.bench.common import write_result

    load_start, cpu_start = _load(), _cpu()
    t = args.threads
    # (name, envs, worker processes, threads, minibatch, overlap); the headline: the
    # paper's learner with its default hyper-parameters, batched on every core
    plan = [(f"threads-{t}", args.envs, 1, t, 64, False)]
    if not args.skip_baselines:
        plan = [
            ("default", 2, 1, 0, 64, False),
            ("processes", args.envs, 2, 0, 64, False),
            ("threads-1", args.envs, 1, 1, 64, False),
            *plan,
            (f"threads-{t}, --overlap", args.envs, 1, t, 64, True),
            (f"threads-{t}, minibatch 512", args.envs, 1, t, 512, False),
            (f"threads-{t}, minibatch 512, --overlap", args.envs, 1, t, 512, True),
        ]
    best: dict[str, dict[str, Any]] = {}
    for _ in range(args.repeats):  # interleaved, so that other work hits every row alike
        for name, n_envs, workers, threads, mb, overlap in plan:
            run = _train(
                name,
                args.updates,
                args.obs_mode,
                args.terrain,
                n_envs,
                workers,
                threads,
                True,
                mb,
                overlap,
            )
            # every run against bare mj_step along its own trajectory, replayed right after
            # it (worker processes' envs cannot be recorded: that row uses the headline's)
            recorders, finals = run.pop("_recorders"), run.pop("_finals")
            if recorders:
                (
                    run["raw_mj_step_ticks_per_s"],
                    run["replayed_ticks"],
                    run["raw_cpu_us_per_tick"],
                ) = _replay(recorders, finals, args.terrain)
            keep = best.setdefault(
                name, {**run, "all_ticks_per_s": [], "all_raw": [], "all_raw_cpu": []}
            )
            keep["all_ticks_per_s"].append(run["ticks_per_s"])
            keep["all_raw"].append(run.get("raw_mj_step_ticks_per_s"))
            keep["all_raw_cpu"].append(run.get("raw_cpu_us_per_tick"))
            if run["ticks_per_s"] >= keep["ticks_per_s"]:
                keep.update(run)  # the best training run of the row, with its details
            if run.get("raw_mj_step_ticks_per_s"):  # the best replay, as twin_speed takes it
                keep["raw_mj_step_ticks_per_s"] = max(r for r in keep["all_raw"] if r)
                keep["raw_cpu_us_per_tick"] = min(r for r in keep["all_raw_cpu"] if r)
    runs = list(best.values())
    load_end = _load()
    others = _others(cpu_start, _cpu())
    head = next(r for r in runs if r["name"] == f"threads-{t}")
    for run in runs:
        run.setdefault("raw_mj_step_ticks_per_s", head["raw_mj_step_ticks_per_s"])
        run["ratio_over_raw"] = run["ticks_per_s"] / run["raw_mj_step_ticks_per_s"]
    raw, replay_ticks = head["raw_mj_step_ticks_per_s"], head["replayed_ticks"]
    ratio = head["ratio_over_raw"]
    update_us = head["update_s"] / head["clusters"] * 1e6
    raw_cluster_us = 1e6 / raw * head["n_step"]
    cores = os.cpu_count() or 2
    # collection perfectly parallel and free, the update serial after it
    ceiling = raw_cluster_us / (raw_cluster_us / cores + update_us)
    cpu_bound = cores * head["raw_cpu_us_per_tick"] / head["cpu_us_per_tick"]
    # where the headline run's CPU went: its physics calls (on the threads, in parallel),
    # the update and everything else (on the learner's thread, while the threads wait)
    phys_cpu, upd_cpu = head["physics_cpu_us_per_tick"], head["update_cpu_us_per_tick"]
    serial_cpu = head["cpu_us_per_tick"] - phys_cpu
    design_bound = head["raw_cpu_us_per_tick"] / (phys_cpu / cores + serial_cpu)
    # what the serial part may cost for the goal, the physics on every core
    serial_budget = head["raw_cpu_us_per_tick"] / 1.5 - phys_cpu / cores
    data = {
        "ratio": ratio,
        "goal": 1.5,
        "terrain": args.terrain,
        "obs_mode": args.obs_mode,
        "raw_mj_step_ticks_per_s": raw,
        "replayed_ticks": replay_ticks,
        "training_ticks_per_s": head["ticks_per_s"],
        "runs": runs,
        "update_us_per_cluster": update_us,
        "raw_us_per_cluster": raw_cluster_us,
        "ceiling_ratio_with_serial_updates": ceiling,
        "cpu_bound_ratio": cpu_bound,
        "physics_cpu_us_per_tick": phys_cpu,
        "update_cpu_us_per_tick": upd_cpu,
        "serial_cpu_us_per_tick": serial_cpu,
        "design_bound_ratio": design_bound,
        "serial_budget_us_per_tick_for_goal": serial_budget,
        "load_average_start": load_start,
        "load_average_end": load_end,
        "other_work_cores": others,
    }
    shared = (
        f"**Other work (other agents' sessions) was using this machine's cores during the "
        f"measurement**: {others:.2f} of its {cores} cores on average over the whole "
        f"benchmark, per row in the table (the machine's busy CPU time from /proc/stat "
        f"less this benchmark's own). The multi-core rows lose more to it than the "
        f"single-core replay, so these ratios understate an idle machine's."
        if others > 0.1
        else f"Other work used {others:.2f} cores on average: the machine was otherwise idle."
    )
    skip = " --skip-baselines" if args.skip_baselines else ""
    command = (
        f"python -m rat_hil.bench.train_speed --updates {args.updates} --obs-mode "
        f"{args.obs_mode} --terrain {args.terrain} --envs {args.envs} --threads "
        f"{args.threads} --repeats {args.repeats}{skip}"
    )
    rows = "\n".join(
        f"| {r['name']} | {r['n_envs']} | {r['ticks_per_s']:.0f} | {r['collect_ticks_per_s']:.0f} "
        f"| {r['update_s']:.1f} of {r['wall_s']:.1f} | {r['raw_mj_step_ticks_per_s']:.0f} "
        f"{'' if 'replayed_ticks' in r else ' (the headline run' + chr(39) + 's)'} "
        f"| **{r['ratio_over_raw']:.2f}** | "
        f"{r['cpu_us_per_tick']:.0f} | {r['other_work_cores']:.2f} |"
        for r in runs
    )
    md = (
        f"# Training speed ({args.terrain}, observation mode {args.obs_mode})\n\n"
        f"The time-cluster learner (default hyper-parameters) for {args.updates} PPO updates "
        f"of 2048 clusters per configuration, seed 0, nominal twin; each row run "
        f"{args.repeats} times, interleaved, the best reported (all runs in the JSON). "
        f"Training ticks/s count "
        f"the transitions' ticks over the learner's wall clock (every update's collection, "
        f"policy inference and PPO update; the runner's start-up aside, in the JSON). Each "
        f"run's raw rate is bare `mj_step` on one core along that run's own trajectory "
        f"(every env's, replayed right after the run; it ends in each env's final state bit "
        f"for bit; the best replay of the row); the headline run (`threads-{t}`, default "
        f"hyper-parameters) replayed "
        f"{replay_ticks} ticks at **{raw:.0f} ticks/s**. The last three rows are not the "
        f"paper's learner: `--overlap` runs each update while the next buffer is collected "
        f"by the policy from before it (a one-update lag), minibatch 512 instead of 64 "
        f"takes 8x fewer gradient steps per update; they show what the serial update costs."
        f"\n\n"
        f"| run | envs | training ticks/s | collection ticks/s | update s of wall s | "
        f"raw `mj_step` ticks/s, its trajectory | ratio over raw | CPU us per training tick | "
        f"other work, cores |\n|---|---|---|---|---|---|---|---|---|\n{rows}\n\n"
        f"**ratio = {ratio:.2f}** (goal >= 1.5).\n\n"
        f"CPU time depends far less than wall time on what else the machine runs (it still "
        f"rises under load: shared caches and memory, the hypervisor), and both runs below are "
        f"measured in the same benchmark: over the learner's clock the headline run spent "
        f"{head['cpu_us_per_tick']:.0f} us of CPU per training tick (all its threads; "
        f"{head['cpu_us_per_tick_with_startup']:.0f} with the runner's start-up and the final "
        f"checkpoint), the raw replay {head['raw_cpu_us_per_tick']:.0f} us of CPU per tick, so "
        f"on {cores} idle cores, perfectly parallel, the ratio could be at most "
        f"**{cpu_bound:.2f}** (an upper bound, not a measurement).\n\n"
        f"Where that CPU went: {phys_cpu:.0f} us per tick in the physics calls (one "
        f"`mujoco.rollout` per env and cluster, on the {cores} threads; the episodes' reset "
        f"clusters included), {upd_cpu:.0f} in the PPO update and "
        f"{serial_cpu - upd_cpu:.0f} in the rest (the vectorised env step around the physics: "
        f"set points, IMU model, C estimator, time clusters, reward, state; the learner's "
        f"policy inference, normaliser and buffer), all of it but the physics on one thread "
        f"while the others wait. With the physics spread over {cores} idle cores and the "
        f"rest serial, as the runner runs it, the ratio would be about "
        f"**{design_bound:.2f}**; the goal 1.5 leaves the serial part "
        f"{serial_budget:.0f} us per tick, against {serial_cpu:.0f} us spent "
        f"(the update alone {upd_cpu:.0f}).\n\n"
        f"The PPO update took {update_us:.0f} us of wall time per cluster, serial (10 epochs x "
        f"32 minibatches per 2048 clusters, torch on one thread), against {raw_cluster_us:.0f} "
        f"us of raw physics per cluster: even with collection perfectly parallel on "
        f"{cores} cores and free of overhead, serial updates cap the ratio at "
        f"{ceiling:.2f}.\n\n"
        f"Load average (1, 5, 15 min) at the start {load_start}, at the end {load_end}, "
        f"on {cores} cores. {shared}\n"
    )
    name = "train_speed" if args.obs_mode == "estimated" else f"train_speed_{args.obs_mode}"
    path = write_result(name, command, data, md)
    print(md)
    print(f"written to {path}")


if __name__ == "__main__":
    main()
