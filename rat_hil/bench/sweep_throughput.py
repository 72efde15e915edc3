"""Training throughput of each sweep method (simulated ticks per second of wall-clock).

    python -m rat_hil.bench.sweep_throughput [--methods ours,last,sb3_ppo,sb3_a2c,sb3_sac]

Runs one short sweep trial per method (rat_hil.sweep.trial.run_trial, the code a sweep
runs; plane, seed 0, no evaluation) in this process, one after the other, with budgets sized
to about a minute each on a loaded 2-core machine. From the rates it estimates how long a
sweep config (default docs/sweeps/comparison.toml) takes on N cores: trials are packed
longest first onto the cores (what Ray's one-CPU-per-trial scheduling gives), evaluation
episodes counted at their worst case (every episode runs the full E_ts). Writes
docs/results/sweep_throughput.{md,json}.
"""

from __future__ import annotations

import argparse
import heapq
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

from rat_hil.core.config import DEFAULT_EPISODE_TICKS, DEFAULT_N_STEP

#: ticks per method for the measurement: about one minute each at load average ~4 on 2 cores
MEASURE_TICKS = {
    "ours": 61_440,
    "last": 61_440,
    "sb3_ppo": 20_480,
    "sb3_a2c": 40_960,
    "sb3_sac": 2_048,
}
DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "docs" / "sweeps" / "comparison.toml"


def measure(method: str, ticks: int) -> dict[str, Any]:
    from rat_hil.sweep.config import Trial
    from rat_hil.sweep.trial import run_trial

    trial = Trial(
        "plane", 0, method, "none", ticks, eval_episodes=0, episode_ticks=DEFAULT_EPISODE_TICKS
    )
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        res = run_trial(trial, tmp)
    return {
        "method": method,
        "ticks": res["trained_ticks"],
        "wall_s": res["train_wall_s"],
        "ticks_per_s": res["trained_ticks"] / res["train_wall_s"],
        "load_average_before": load_before,
        "load_average_after": os.getloadavg()[0],
    }


def eval_ticks_per_s(method: str) -> float:
    """Evaluation runs the env alone (no learning): measured once on the cluster env."""
    import time

    import numpy as np

    from rat_hil.sim.env import RatEnv

    env = RatEnv("plane", n_step=DEFAULT_N_STEP if method in ("ours", "last") else 1)
    env.reset(seed=0)
    t0, ticks = time.perf_counter(), 0
    while time.perf_counter() - t0 < 5.0:
        _, _, term, trunc, _ = env.step(np.zeros(8))
        ticks += env.timing.n_step
        if term or trunc:
            env.reset(seed=ticks)
    env.close()
    return ticks / (time.perf_counter() - t0)


def estimate(
    config: Path, rates: dict[str, float], eval_rates: dict[str, float], cores: int
) -> dict[str, Any]:
    """Wall-clock of a sweep config on `cores` cores, longest trials first."""
    from rat_hil.sweep.config import load

    cfg = load(config)
    durations = []
    for t in cfg.trials():
        if t.method not in rates:
            continue
        durations.append(
            t.ticks / rates[t.method] + t.eval_episodes * t.episode_ticks / eval_rates[t.method]
        )
    busy = [0.0] * cores
    heapq.heapify(busy)
    for d in sorted(durations, reverse=True):
        heapq.heappush(busy, heapq.heappop(busy) + d)
    return {
        "config": "docs/sweeps/" + config.name,
        "trials": len(durations),
        "cores": cores,
        "cpu_hours": sum(durations) / 3600,
        "wall_hours": max(busy) / 3600,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--methods", default=",".join(MEASURE_TICKS))
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG)
    p.add_argument("--cores", type=int, default=2)
    p.add_argument("--no-write", action="store_true")
    p.add_argument(
        "--rates-from",
        type=Path,
        help="re-estimate from the rates of an earlier run's JSON (no training)",
    )
    args = p.parse_args(argv)
    runs = []
    if args.rates_from:
        import json

        old = json.loads(args.rates_from.read_text())
        runs, eval_rates = old["runs"], old["eval_ticks_per_s"]
    for m in [] if args.rates_from else args.methods.split(","):
        r = measure(m, MEASURE_TICKS[m])
        print(
            f"{m:8s} {r['ticks']:7d} ticks in {r['wall_s']:6.1f} s = "
            f"{r['ticks_per_s']:7.1f} ticks/s (load {r['load_average_before']:.1f})",
            file=sys.stderr,
        )
        runs.append(r)
    rates = {r["method"]: r["ticks_per_s"] for r in runs}
    if not args.rates_from:
        eval_rates = {m: eval_ticks_per_s(m) for m in rates}
    est = estimate(args.config, rates, eval_rates, args.cores)
    print(
        f"estimate for {est['config']}: {est['trials']} trials, {est['cpu_hours']:.1f} CPU-h, "
        f"{est['wall_hours']:.1f} h on {est['cores']} cores at these rates",
        file=sys.stderr,
    )
    if args.no_write:
        return 0
    from rat_hil.bench.common import write_result

    lines = [
        "| method | ticks | wall-clock (s) | ticks/s | load average before / after |",
        "|---|---|---|---|---|",
    ]
    for r in runs:
        lines.append(
            f"| {r['method']} | {r['ticks']} | {r['wall_s']:.1f} | "
            f"{r['ticks_per_s']:.0f} | {r['load_average_before']:.1f} / "
            f"{r['load_average_after']:.1f} |"
        )
    ev = ", ".join(f"{m} {v:.0f}" for m, v in eval_rates.items())
    md = (
        "# Sweep throughput: simulated ticks per second of wall-clock, per method\n\n"
        "One trial per method, plane, seed 0, one after the other in one process; the machine "
        "was shared with other jobs (load averages in the table), so these rates are lower "
        "than on idle cores.\n\n" + "\n".join(lines) + "\n\n"
        f"Evaluation (env only, ticks/s): {ev}.\n\n"
        f"Estimate for {est['config']} ({est['trials']} trials) at these rates: "
        f"{est['cpu_hours']:.1f} CPU-hours, {est['wall_hours']:.1f} h on {est['cores']} cores "
        "(trials packed longest first, evaluation at its worst case).\n"
    )
    command = "python -m rat_hil.bench.sweep_throughput " + " ".join(argv or sys.argv[1:])
    write_result(
        "sweep_throughput",
        command,
        {"runs": runs, "eval_ticks_per_s": eval_rates, "estimate": est},
        md,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
