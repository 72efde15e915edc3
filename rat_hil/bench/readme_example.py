"""The README's no-hardware example, run as written, N times: does it reach its clusters?

    python -m rat_hil.bench.readme_example [--runs 10] [--terrain logs] [--clusters 200]

Each run starts `rat-hil sitl --terrain T --link PATH` (as the README says: no flags, so the
SITL starts in lockstep and deploy switches the firmware to free running) and then
`rat-hil deploy rat_hil/policies/T.onnx --port PATH --clusters N --json` (not --quiet: the
progress lines are printed as in the README), both as separate
processes. Per run: exit code, termination, clusters, late clusters (held by the firmware
because the action came after the boundary), the host's state -> action latency and the
largest trunk tilt. Writes docs/results/readme_example.{md,json}.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from rat_hil.bench.common import run_deploy


def one_run(terrain: str, clusters: int, work: Path, index: int) -> dict[str, Any]:
    from rat_hil.policies import shipped_policy
    from rat_hil.sim.sitl import SitlProcess

    policy = shipped_policy(terrain)
    if policy is None:
        raise SystemExit(f"no shipped policy for {terrain}")
    link = work / f"rat{index}"
    t0 = time.perf_counter()
    with SitlProcess(terrain, link=str(link)):
        proc, report = run_deploy(str(link), clusters, str(policy), timeout_s=clusters + 120)
    timing = report.get("timing", {})
    return {
        "run": index,
        "exit_code": proc.returncode,
        "termination": report.get("termination"),
        "clusters": report.get("clusters"),
        "late_clusters": timing.get("late_clusters"),
        "state_to_action_p99_ms": timing.get("state_to_action", {}).get("p99_ms"),
        "state_to_action_max_ms": timing.get("state_to_action", {}).get("max_ms"),
        "max_tilt_deg": report.get("max_tilt_deg"),
        "forward_distance_m": report.get("forward_distance_m"),
        "wall_s": round(time.perf_counter() - t0, 1),
        "stderr_tail": proc.stderr.strip().splitlines()[-1:] if proc.returncode else [],
    }


def main(argv: list[str] | None = None) -> int:
    from rich.progress import Progress

    from mujoco_twin import physics_version
    from rat_hil.bench.common import write_result

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=10, help="runs (default: 10)")
    p.add_argument("--terrain", default="logs", help="scene of the example (default: logs)")
    p.add_argument("--clusters", type=int, default=200, help="clusters per run (default: 200)")
    args = p.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory(prefix="rat_readme_") as tmp, Progress() as progress:
        task = progress.add_task("README example", total=args.runs)
        for i in range(args.runs):
            rows.append(one_run(args.terrain, args.clusters, Path(tmp), i))
            progress.advance(task)
    ok = sum(r["exit_code"] == 0 and r["clusters"] == args.clusters for r in rows)
    command = (
        f"python -m rat_hil.bench.readme_example --runs {args.runs} "
        f"--terrain {args.terrain} --clusters {args.clusters}"
    )
    lines = [
        f"# The README's no-hardware example, {args.runs} runs\n",
        f"`rat-hil sitl --terrain {args.terrain} --link PATH` + `rat-hil deploy "
        f"rat_hil/policies/{args.terrain}.onnx --port PATH --clusters {args.clusters}` "
        f"(free running), MuJoCo {physics_version()}.\n",
        f"**{ok} of {args.runs} runs reached {args.clusters} clusters without a safety stop.**\n",
        "| run | exit | termination | late clusters | p99 ms | max ms | max tilt deg | forward m |",
        "|---:|---:|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['run']} | {r['exit_code']} | {r['termination']} | {r['late_clusters']} | "
            f"{r['state_to_action_p99_ms']} | {r['state_to_action_max_ms']} | "
            f"{r['max_tilt_deg']} | {r['forward_distance_m']:.3f} |"
            if r["forward_distance_m"] is not None
            else f"| {r['run']} | {r['exit_code']} | {r['termination']} | | | | | |"
        )
    path = write_result(
        "readme_example",
        command,
        {"mujoco": physics_version(), "ok": ok, "runs": rows},
        "\n".join(lines) + "\n",
    )
    print(f"{ok}/{args.runs} ok; wrote {path}")
    return 0 if ok == args.runs else 1


if __name__ == "__main__":
    sys.exit(main())
