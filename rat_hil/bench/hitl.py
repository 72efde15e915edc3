"""HITL on QEMU's netduinoplus2: cost on the chip, SITL vs HITL parity, a 200-cluster deploy.

    python -m rat_hil.bench.hitl [--clusters 200] [--seeds 3] [--parity-clusters 60]

Builds the HITL image (firmware/ports/qemu-netduinoplus2, arm-none-eabi-gcc -Os) without and
with the shipped plane policy on board and measures, in `rat-hil hitl` processes:

- flash and static RAM of both images (arm-none-eabi-size, rat_hil.bench.firmware_footprint);
- instructions on the chip (QEMU -icount shift=0, TIM2 read around each call by the board,
  self-checked at boot on a 2000-instruction loop): per tick (ratfw_tick_begin +
  ratfw_tick_end), per tick that closes a cluster, per cluster, per on-board policy step
  (ratfw_auto_step: state, reward, MLP), per estimator step (ratfw_est_step), per host frame
  parsed (ratfw_rx, by message type), unsigned and signed (after `rat-hil pair`);
- SITL vs HITL: the plane policy on the host, lockstep, the same seeds, and the open-loop trot
  in the estimated observation mode: cluster states compared bit for bit; wall time per
  cluster of each;
- `rat-hil deploy plane.onnx --clusters 200 --lockstep` against `rat-hil hitl`, and against
  `rat-hil sitl` as the baseline of the same run;
- an on-board policy episode (autonomous mode, free running) in HITL.

Writes docs/results/hitl.{md,json}.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from rat_hil.bench.common import run_deploy, write_result
from rat_hil.core.cluster import ClusterState

RESET_NOISE = "0.02"


def recorded_episode(robot: Any, act: Any, seed: int, clusters: int) -> list[ClusterState]:
    """`act` (state -> action) driving `robot` through RatEnv seeded with `seed`, up to
    `clusters` steps; the cluster states of its steps."""
    from rat_hil.sim.env import RatEnv

    states: list[ClusterState] = []
    step = robot.step
    robot.step = lambda a: states.append(step(a)) or states[-1]  # type: ignore[method-assign]
    env = RatEnv(robot=robot)
    obs, _ = env.reset(seed=seed)
    for _ in range(clusters):
        obs, _, terminated, truncated, _ = env.step(act(obs))
        if terminated or truncated:
            break
    env.close()
    return states


def policy_episode(port: str, policy: Path, seed: int, clusters: int) -> list[ClusterState]:
    """An ONNX policy on the host against a firmware on `port` (lockstep, RatEnv seeded with
    `seed`); the cluster states of its steps."""
    from rat_hil.policy.runtime import OnnxPolicy
    from rat_hil.robot.link import LinkRobot

    return recorded_episode(LinkRobot(port).connect(), OnnxPolicy(policy).act, seed, clusters)


def estimated_episode(port: str, seed: int, clusters: int) -> list[ClusterState]:
    """The open-loop trot against a firmware on `port` configured for the on-board estimator
    (RAT_OBS_MODE_ESTIMATED: the twin sends the IMU model's samples); its cluster states."""
    from rat_hil.policy.runtime import GaitController
    from rat_hil.robot.link import LinkRobot

    gait = GaitController()  # starts at t = 0, as after reset()
    robot = LinkRobot(port, obs_mode="estimated").connect()
    return recorded_episode(robot, gait.act, seed, clusters)


def compare(a: list[ClusterState], b: list[ClusterState]) -> dict[str, Any]:
    """Bitwise comparison of two episodes' cluster states."""
    same = len(a) == len(b)
    worst = 0.0
    for x, y in zip(a, b, strict=False):
        for name in ("vel", "gyro", "quat"):
            u, v = getattr(x, name), getattr(y, name)
            same &= bool(np.array_equal(u.view(np.uint32), v.view(np.uint32)))
            worst = max(worst, float(np.abs(u.astype(np.float64) - v).max()))
        same &= bool(np.array_equal(x.contact, y.contact)) and x.n_air == y.n_air
        same &= x.flags == y.flags and x.cluster_id == y.cluster_id
        same &= bool(np.array_equal(x.truth.get("position"), y.truth.get("position")))
    return {"clusters": [len(a), len(b)], "bitwise_equal": bool(same), "max_abs_diff": worst}


def deploy(
    port: str, policy: Path, clusters: int, env: dict[str, str] | None = None
) -> dict[str, Any]:
    t0 = time.monotonic()
    proc, rep = run_deploy(
        port, clusters, str(policy), "--lockstep", "--quiet", timeout_s=900, env=env
    )
    wall = time.monotonic() - t0
    return {
        "exit_code": proc.returncode,
        "termination": rep.get("termination"),
        "clusters": rep.get("clusters"),
        "ramp_clusters": rep.get("ramp_clusters"),
        "forward_distance_m": rep.get("forward_distance_m"),
        "wall_s": round(wall, 2),
        "state_to_action": rep.get("timing", {}).get("state_to_action"),
        "stderr": proc.stderr[-500:] if proc.returncode else "",
    }


def costs_of(proc: Any) -> dict[str, Any]:
    found = [e for e in proc.events if e["event"] == "costs"]
    if not found:
        raise RuntimeError("the hitl process reported no costs")
    return {k: v for k, v in found[-1].items() if k not in ("event", "t")}


def run(args: argparse.Namespace) -> dict[str, Any]:
    from rat_hil.bench.firmware_footprint import elf_sizes, symbol_size
    from rat_hil.deploy.supervise import supervise_run
    from rat_hil.link.keys import DATA_DIR_ENV
    from rat_hil.policies import shipped_policy
    from rat_hil.sim import hitl
    from rat_hil.sim.sitl import SitlProcess, policy_c_from_onnx

    hitl.check_tools()
    policy = shipped_policy("plane")
    if policy is None:
        raise RuntimeError("no shipped plane policy (rat_hil/policies/plane.onnx)")
    out: dict[str, Any] = {"policy": "rat_hil/policies/plane.onnx"}
    tmp = Path(policy_c_from_onnx(policy))  # firmware/build/policies/<its hash>
    images = {
        "core + board": hitl.build_image(),
        "core + board + plane policy": hitl.build_image(tmp),
    }
    out["images"] = {
        name: {**elf_sizes(elf), "ratfw_t": symbol_size(elf, "g_fw")}
        for name, elf in images.items()
    }
    qemu = hitl.Qemu(images["core + board"])
    out["counter_check"] = {
        "loop_instructions": 2000,
        "measured": int(qemu.boot.insn_begin),
        "read_overhead": int(qemu.boot.insn_end),
    }
    qemu.close()

    # parity: the same seeded episodes in the SITL and in the HITL
    seeds = list(range(1, args.seeds + 1))
    episodes: dict[str, dict[int, list[ClusterState]]] = {}
    wall: dict[str, float] = {}
    for name, cls in (("sitl", SitlProcess), ("hitl", hitl.HitlProcess)):
        with cls("plane", "--reset-noise", RESET_NOISE) as proc:
            t0 = time.monotonic()
            episodes[name] = {
                s: policy_episode(proc.path, policy, s, args.parity_clusters) for s in seeds
            }
            n = sum(len(v) for v in episodes[name].values())
            wall[name] = (time.monotonic() - t0) / max(1, n)
        if name == "hitl":
            out["costs_parity_run"] = costs_of(proc)
    out["parity"] = {
        "seeds": seeds,
        "reset_noise": float(RESET_NOISE),
        "per_seed": {s: compare(episodes["sitl"][s], episodes["hitl"][s]) for s in seeds},
        "wall_ms_per_cluster": {k: round(1e3 * v, 2) for k, v in wall.items()},
    }

    # the on-board estimator: the same seeded trot in both, estimated observation mode
    estimated: dict[str, list[ClusterState]] = {}
    for name, cls in (("sitl", SitlProcess), ("hitl", hitl.HitlProcess)):
        with cls("plane", "--reset-noise", RESET_NOISE) as proc:
            estimated[name] = estimated_episode(proc.path, 1, args.parity_clusters)
        if name == "hitl":
            out["costs_estimated"] = costs_of(proc)
    out["parity_estimated"] = compare(estimated["sitl"], estimated["hitl"])

    # the deploy, HITL and the SITL baseline
    out["deploy"] = {}
    for name, cls in (("hitl", hitl.HitlProcess), ("sitl", SitlProcess)):
        with cls("plane") as proc:
            out["deploy"][name] = deploy(proc.path, policy, args.clusters)
        if name == "hitl":
            out["costs"] = costs_of(proc)

    # signing on the chip: the same deploy after `rat-hil pair` (every host frame signed, the
    # core checks SHA-256 signatures and timestamps); keys in a temporary data dir
    with tempfile.TemporaryDirectory() as keys:
        env = {**os.environ, DATA_DIR_ENV: keys}
        with hitl.HitlProcess("plane") as proc:
            subprocess.run(
                [sys.executable, "-m", "rat_hil.cli.main", "pair", "--port", proc.path],
                env=env,
                check=True,
                capture_output=True,
                timeout=120,
            )
            out["deploy_signed"] = deploy(proc.path, policy, args.clusters, env=env)
        out["costs_signed"] = costs_of(proc)

    # the on-board policy in the image (autonomous mode, free running at 60 Hz)
    with hitl.HitlProcess("plane", "--policy-c", str(tmp)) as proc:
        rep = supervise_run(proc.path, policy, clusters=args.onboard_clusters)
    out["onboard"] = {
        "exit_code": rep.exit_code,
        "clusters": rep.clusters,
        "onboard_vs_onnxruntime": rep.onboard_vs_onnxruntime,
        "state_vs_host": rep.state_vs_host,
        "forward_distance_m": rep.forward_distance_m,
        "costs": costs_of(proc),
    }
    return out


def _s(stat: dict[str, Any] | None) -> str:
    if not stat:
        return "-"
    return f"{stat['mean']:,.0f} (p50 {stat['p50']:,}, min {stat['min']:,}, max {stat['max']:,})"


def _signing_text(c: dict[str, Any], signed: dict[str, Any], dep: dict[str, Any]) -> str:
    plain, sig = c["rx_by_type"].get("RAT_ACTION"), signed["rx_by_type"].get("RAT_ACTION")
    if not plain or not sig:
        return "(no RAT_ACTION frame attributable in one of the deploys: no signing cost)"
    extra = sig["p50"] - plain["p50"]
    return (
        f"Signing on the chip: the same deploy after `rat-hil pair` (exit {dep['exit_code']}, "
        f"{dep['clusters']} clusters) costs {sig['p50']:,} instead of {plain['p50']:,} "
        f"instructions per RAT_ACTION (p50): **{extra:,} instructions per signed frame**, "
        f"{extra / 168e6 * 1e6:.0f} us at 168 MHz; at 12 host frames a second "
        f"{12 * extra / 168e6 * 100:.2f} % of the chip (docs/results/signing_cost.md has the "
        "x86 callgrind count of the same code)."
    )


def markdown(r: dict[str, Any], args: argparse.Namespace) -> str:
    c, pc, ec = r["costs"], r["onboard"]["costs"], r["costs_estimated"]
    cc = r["counter_check"]
    lines = [
        "# HITL: the firmware image on an emulated Cortex-M4F",
        "",
        "`rat-hil hitl` (rat_hil/sim/hitl.py) runs the image of firmware/ports/qemu-netduinoplus2 "
        "(the unchanged core + a board whose servo and sensor drivers are the simulator; "
        "arm-none-eabi-gcc `-Os`, `-ffp-contract=off`, `-Werror`) on QEMU's `netduinoplus2` "
        "(STM32F405) and the twin on the host. Host link: USART1 relayed to a pty. Simulator "
        "bus: RAT_HIL_CLOCK / RAT_HIL_FRAME / RAT_HIL_SERVO / RAT_HIL_SENSOR, in lockstep over "
        "semihosting named pipes (QEMU's USART model moves one byte per main-loop round trip, "
        "80-120 us per byte on this machine; a semihosting call moves a message).",
        "",
        "## Cost on the chip (instructions)",
        "",
        "QEMU `-icount shift=0`: the virtual clock advances 1 ns per guest instruction; the board "
        "reads TIM2 (1 GHz) before and after each call and subtracts the cost of a read. "
        f"Self-check at boot: a loop of exactly 2000 instructions measures {cc['measured']} "
        f"(read overhead {cc['read_overhead']}), so the counts are exact to about 3 "
        "instructions. Instructions, not cycles: a Cortex-M4 at 168 MHz needs roughly 1.1-1.5 "
        "cycles per instruction plus flash wait states (no cycle model in QEMU; DWT CYCCNT is "
        "not emulated).",
        "",
        f"From the {args.clusters}-cluster deploy (plane policy on the host, lockstep) and the "
        f"on-board episode ({r['onboard']['clusters']} clusters):",
        "",
        "| what | instructions: mean (p50, min, max) |",
        "|---|---|",
        f"| tick inside a cluster (ratfw_tick_begin + ratfw_tick_end) | {_s(c['tick'])} |",
        f"| tick that closes a cluster (+ filter close, RAT_CLUSTER_STATE) | "
        f"{_s(c['tick_closing_cluster'])} |",
        f"| cluster (N_step = 5 ticks) | {_s(c['cluster'])} |",
        f"| idle tick (disarmed / armed) | {_s(c['idle_tick'])} |",
        f"| on-board policy step (ratfw_auto_step: s_t, reward, MLP) | {_s(pc['policy_step'])} |",
        f"| on-board cluster (policy step included) | {_s(pc['cluster'])} |",
        f"| on-board estimator step (ratfw_est_step: attitude + velocity KF; on every tick "
        f"from power-up, disarmed or armed, whatever the observation mode), the trot in "
        f"estimated mode (IMU model samples) | {_s(ec['estimator_step'])} |",
        f"| the same, the deploy above (mean mode, the twin's exact acc/gyro) | "
        f"{_s(c['estimator_step'])} |",
        f"| cluster in estimated mode (estimator included) | {_s(ec['cluster'])} |",
    ]
    for kind, stat in c["rx_by_type"].items():
        lines.append(f"| parse + handle one host frame, {kind} (ratfw_rx) | {_s(stat)} |")
    sc = r["costs_signed"]["rx_by_type"]
    for kind in ("RAT_ACTION", "RAT_HEARTBEAT"):
        if kind in sc:
            lines.append(
                f"| the same, {kind}, signed (paired robot: SHA-256 and timestamp "
                f"checked) | {_s(sc[kind])} |"
            )
    lines += [
        f"| ratfw_rx per valid host frame, all | {c['rx_per_frame']:,.0f} |",
        "",
        "At 168 MHz a cluster of host-driven ticks is "
        f"{c['cluster']['mean'] / 168e6 * 1e6:.0f} us of instructions per 83.3 ms; with the "
        f"on-board policy {pc['cluster']['mean'] / 168e6 * 1e6:.0f} us. The per-tick maxima are "
        "the 1 Hz heartbeat + RAT_STATUS frames.",
        "",
        _signing_text(c, r["costs_signed"], r["deploy_signed"]),
        "",
        f"The state estimator is most of a cluster tick: {c['estimator_step']['mean']:,.0f} of "
        f"the {c['tick']['mean']:,.0f} instructions (mean) in the deploy; it runs on every "
        "tick from power-up (ratfw_tick_end), disarmed too, so that its attitude has "
        "converged when the robot is armed (docs/estimation.md), which is most of an idle "
        "tick, and whatever the observation mode, also in the mean mode where nothing reads "
        "its output: a saving of that size is open for a port that never estimates.",
        "",
        "## Image size",
        "",
        "| image | flash | static RAM | sizeof(ratfw_t) |",
        "|---|---|---|---|",
    ]
    for name, s in r["images"].items():
        lines.append(f"| {name} | {s['flash']:,} B | {s['ram_static']:,} B | {s['ratfw_t']:,} B |")
    p = r["parity"]
    lines += [
        "",
        "(The board adds its simulator-bus codec and a 2 KiB second RX ring to the footprint of "
        "ports/cortex-m: docs/results/firmware_footprint.md.)",
        "",
        "## SITL vs HITL",
        "",
        f"The plane policy on the host, lockstep, `--reset-noise {p['reset_noise']}`, "
        f"`RatEnv.reset(seed)` with seeds {p['seeds']}, up to {args.parity_clusters} clusters "
        "each; cluster states (vel, gyro, quat as float32 bit patterns, contacts, n_air, flags) "
        "and the ground-truth position compared:",
        "",
        "| seed | clusters (SITL, HITL) | bitwise equal | max abs diff |",
        "|---|---|---|---|",
    ]
    for seed, v in p["per_seed"].items():
        equal = "yes" if v["bitwise_equal"] else "NO"
        lines.append(
            f"| {seed} | {v['clusters'][0]}, {v['clusters'][1]} | {equal} | {v['max_abs_diff']:g} |"
        )
    pe = r["parity_estimated"]
    lines += [
        f"| 1, the open-loop trot, estimated observation mode (on-board estimator, IMU model) "
        f"| {pe['clusters'][0]}, {pe['clusters'][1]} | "
        f"{'yes' if pe['bitwise_equal'] else 'NO'} | {pe['max_abs_diff']:g} |",
    ]
    w = p["wall_ms_per_cluster"]
    lines += [
        "",
        "Bitwise is what the design gives: the core's float32 filter and servo mapping without "
        "FMA contraction on both CPUs (IEEE single, no flush-to-zero on the M4F), the board "
        "feeds the host's bytes between the same frames as the SITL (RAT_HIL_CLOCK.host_bytes), "
        "and the twin and the servo model are the same code.",
        "",
        f"Wall time per cluster (policy on the host, lockstep): SITL {w['sitl']} ms, HITL "
        f"{w['hitl']} ms ({w['hitl'] / w['sitl']:.1f}x).",
        "",
        f"## {args.clusters}-cluster deploy",
        "",
        f"`rat-hil deploy plane.onnx --clusters {args.clusters} --lockstep` against each:",
        "",
        "| against | exit | termination | clusters (+ ramp) | forward (m) | wall (s) | "
        "state -> action p50 / p99 (ms) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, d in r["deploy"].items():
        sa = d["state_to_action"] or {}
        fwd = d["forward_distance_m"]
        lines.append(
            f"| rat-hil {name} | {d['exit_code']} | {d['termination']} | {d['clusters']} "
            f"(+{d['ramp_clusters']}) | {fwd if fwd is None else round(fwd, 3)} | {d['wall_s']} |"
            f" {sa.get('p50_ms')} / {sa.get('p99_ms')} |"
        )
    o = r["onboard"]
    lines += [
        "",
        "## On-board policy in HITL",
        "",
        f"`rat-hil hitl --policy-c DIR` (the plane policy compiled into the image), "
        f"`python -m rat_hil.deploy.supervise`: exit {o['exit_code']}, {o['clusters']} on-board "
        f"clusters, forward {o['forward_distance_m']:.3f} m, on-board action vs onnxruntime on "
        f"the same states {o['onboard_vs_onnxruntime']:.2g}, on-board state vs the host's "
        f"{o['state_vs_host']:.2g}. Free running: the firmware's frames are paced at 60 Hz by "
        "the host (as `rat-hil sitl`), so this episode is not bitwise repeatable (nor is it in "
        "the SITL).",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--clusters", type=int, default=200, help="clusters of the deploy")
    p.add_argument("--seeds", type=int, default=3, help="seeds of the parity episodes")
    p.add_argument("--parity-clusters", type=int, default=60)
    p.add_argument("--onboard-clusters", type=int, default=60)
    args = p.parse_args(argv)
    results = run(args)
    command = "python -m rat_hil.bench.hitl" + (
        "" if argv is None and len(sys.argv) == 1 else " " + " ".join(argv or sys.argv[1:])
    )
    path = write_result("hitl", command, {"args": vars(args), **results}, markdown(results, args))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
