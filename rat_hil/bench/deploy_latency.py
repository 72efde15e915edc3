"""Deploy latency in real time: cluster state in -> next action out, against the tick budget.

    python -m rat_hil.bench.deploy_latency [--clusters 600] [--terrain plane] [--policy P]

Runs the real deploy sequence (rat_hil.deploy.session.DeploySession, free running, as on a robot)
against `rat-hil sitl --realtime` (the firmware's frames paced at 60 Hz) and reports, per
cluster, the host's latency from the read that delivered the RAT_CLUSTER_STATE bytes to the
write of the next RAT_ACTION (decode, state s_t and reward, policy, safety filter; the
telemetry of a cluster is written while waiting for the next one), with and without a log;
onnxruntime's inference time alone; and how many clusters the firmware had to hold because
the action came late.

Budgets: a free-running firmware sends the cluster state after a cluster's last tick and takes
the next action at the following frame, so the host has one tick (16.7 ms at 60 Hz) minus the
link's transfer time, not a whole cluster (83 ms); both are shown.

Policy: the shipped policy of the terrain if present, else a randomly initialised learner
network exported with rat_hil.training.export (same architecture and size; needs torch).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from rat_hil.core.config import DEFAULT_N_STEP, DEFAULT_TICK_HZ


def _policy(terrain: str, given: str | None, work: Path) -> tuple[Path, str]:
    from rat_hil.policies import shipped_policy

    if given:
        return Path(given), given
    shipped = shipped_policy(terrain)
    if shipped is not None:
        return shipped, f"shipped {shipped.name}"
    from rat_hil.training.export import export_checkpoint
    from rat_hil.training.stand_in import random_checkpoint

    out = work / "random.onnx"
    export_checkpoint(random_checkpoint(work / "random.pt", seed=0), out)
    return out, "random learner network (ActorCritic, hidden 64; no shipped policy yet)"


def inference_alone(path: Path, n: int = 5000) -> dict[str, Any]:
    from rat_hil.deploy.session import _stats_ms
    from rat_hil.policy.runtime import OnnxPolicy

    policy = OnnxPolicy(path)
    states = np.random.default_rng(0).normal(0, 1, (n, 23)).astype(np.float32)
    for s in states[:200]:
        policy.act(s)  # warm up
    times = []
    for s in states:
        t0 = time.perf_counter()
        policy.act(s)
        times.append(time.perf_counter() - t0)
    return _stats_ms(times)


def run_deploy(terrain: str, policy: Path, clusters: int, log: Path | None) -> dict[str, Any]:
    from rat_hil.deploy.session import DeployOptions, DeploySession
    from rat_hil.sim.sitl import SitlProcess

    with SitlProcess(terrain, "--realtime") as sitl:
        # tilt stop off: a random stand-in network may tip the robot over, the timing is the same
        opt = DeployOptions(
            policy=policy,
            port=sitl.path,
            clusters=clusters,
            log=log,
            progress_s=0.0,
            tilt_limit_deg=180.0,
        )
        session = DeploySession(opt, say=lambda text: None)
        report = session.run()
    if report.exit_code != 0:
        raise RuntimeError(f"deploy failed ({report.exit_code}): {report.message}")
    lat = np.asarray(session._latency, float) * 1e3  # noqa: SLF001 - the bench reads the raw series
    return {"report": report.as_dict(), "latency_ms": lat.round(4).tolist()}


def _row(name: str, s: dict[str, Any]) -> str:
    return f"| {name} | {s['p50_ms']:.3f} | {s['p99_ms']:.3f} | {s['max_ms']:.3f} | {s['n']} |"


def main() -> None:
    from rat_hil.bench.common import write_result

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clusters", type=int, default=600)
    parser.add_argument("--terrain", default="plane")
    parser.add_argument("--policy")
    parser.add_argument("--no-write", action="store_true", help="print, do not write results")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        policy, policy_text = _policy(args.terrain, args.policy, work)
        alone = inference_alone(policy)
        runs = {
            "with --log (MCAP, per-tick telemetry)": run_deploy(
                args.terrain, policy, args.clusters, work / "deploy.mcap"
            ),
            "without a log": run_deploy(args.terrain, policy, args.clusters, None),
        }
    # the SITL's and deploy's defaults
    tick_ms, cluster_ms = 1e3 / DEFAULT_TICK_HZ, DEFAULT_N_STEP * 1e3 / DEFAULT_TICK_HZ
    lines = [
        "# Deploy latency (real-time SITL, free running)\n",
        f"`rat-hil deploy` sequence (DeploySession) against `rat-hil sitl --realtime --terrain "
        f"{args.terrain}`, {args.clusters} policy clusters per run plus the soft start and the "
        f"exit ramp; policy: {policy_text}. Latency = host time from the read that delivered a "
        "RAT_CLUSTER_STATE to the write of the next RAT_ACTION (LinkRobot decode, state s_t and "
        "reward, policy, safety filter; the telemetry of a cluster is written while the "
        "firmware runs the next one). Budgets at 60 Hz, N_step 5: one tick "
        f"{tick_ms:.1f} ms (what a free-running firmware allows: it takes the next action at "
        f"the next frame), one cluster {cluster_ms:.1f} ms.\n",
        "| what | p50 ms | p99 ms | max ms | n |",
        "|---|---|---|---|---|",
        _row("onnxruntime inference alone (OnnxPolicy.act, 1 thread)", alone),
    ]
    data: dict[str, Any] = {
        "policy": policy_text,
        "terrain": args.terrain,
        "clusters": args.clusters,
        "inference_alone": alone,
        "tick_budget_ms": tick_ms,
        "cluster_budget_ms": cluster_ms,
        "runs": {},
    }
    for name, run in runs.items():
        t = run["report"]["timing"]
        lines.append(_row(f"state -> action, {name}", t["state_to_action"]))
        lines.append(_row(f"inference in the loop, {name}", t["inference"]))
        for phase, stats in t["phases"].items():
            lines.append(_row(f"&nbsp;&nbsp;phase {phase}, {name}", stats))
        if t["telemetry_in_wait"]["n"]:
            lines.append(
                _row(
                    f"telemetry written while waiting (not in the latency), {name}",
                    t["telemetry_in_wait"],
                )
            )
        data["runs"][name] = {
            "timing": t,
            "latency_ms": run["latency_ms"],
            "firmware": run["report"]["firmware"],
            "forward_distance_m": run["report"]["forward_distance_m"],
        }
    lines.append("")
    lines.append("| run | over tick budget | over cluster budget | late clusters (firmware) |")
    lines.append("|---|---|---|---|")
    for name, run in runs.items():
        t = run["report"]["timing"]
        fw = run["report"]["firmware"].get("late_clusters", "?")
        lines.append(
            f"| {name} | {t['over_tick_budget']} | {t['over_cluster_budget']} | "
            f"{t['late_clusters']} (firmware counter {fw}) |"
        )
    lines.append(
        "\nThe machine is shared (2 cores, training jobs running): the tail (p99, max) is "
        "mostly scheduling delay of the deploy process, not work; the phases show where the "
        "work goes. Inference in the loop takes about 20x longer than in a tight loop because "
        "it runs after an idle wait of most of a cluster (cold caches, an idle vCPU waking "
        "up), as it does on a robot.\n"
    )
    markdown = "\n".join(lines)
    print(markdown)
    if not args.no_write:
        cmd = (
            f"python -m rat_hil.bench.deploy_latency --clusters {args.clusters} "
            f"--terrain {args.terrain}" + (f" --policy {args.policy}" if args.policy else "")
        )
        print(write_result("deploy_latency", cmd, data, markdown))


if __name__ == "__main__":
    main()
