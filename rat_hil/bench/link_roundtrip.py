"""Link round trip: action -> cluster state over the SITL's pty in lockstep, and link budget.

    python -m rat_hil.bench.link_roundtrip [--clusters 2000] [--terrain plane]

Round trip = LinkRobot.step(): encode RAT_ACTION, write to the pty, SITL reads it, firmware
runs N_step ticks against the twin (physics included), RAT_CLUSTER_STATE back, decoded. The
same actions through SimRobot in this process give the physics + filter share, so the rest is
what the link, the firmware and the SITL's loop cost. A pty has no baud rate; the budget part
adds what a UART costs: bytes per cluster from the measured frames, 10 bits per byte (8N1).
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from rat_hil.core.config import DEFAULT_N_STEP, DEFAULT_TICK_HZ

BAUDS = (115_200, 1_000_000)


def _percentiles(x: list[float]) -> dict[str, float]:
    a = np.asarray(x) * 1e3
    return {
        "p50_ms": float(np.percentile(a, 50)),
        "p99_ms": float(np.percentile(a, 99)),
        "mean_ms": float(a.mean()),
        "max_ms": float(a.max()),
    }


def _actions(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-0.3, 0.3, (n, 8))


def measure_link(terrain: str, clusters: int, telemetry: bool = False) -> dict[str, Any]:
    from rat_hil.robot.link import LinkRobot
    from rat_hil.sim.sitl import SitlProcess

    with SitlProcess(terrain) as sitl:
        robot = LinkRobot(sitl.path, telemetry=telemetry).connect()
        robot.reset()
        stats = robot.codec.stats
        t_start = time.monotonic()
        in0, out0 = dict(stats.bytes_by_type), dict(stats.bytes_out_by_type)
        rtt = []
        for a in _actions(clusters):
            t0 = time.perf_counter()
            robot.step(a)
            rtt.append(time.perf_counter() - t0)
        wall = time.monotonic() - t_start
        flushes = robot.flushes
        robot.close()
    got = {k: v - in0.get(k, 0) for k, v in stats.bytes_by_type.items()}
    sent = {k: v - out0.get(k, 0) for k, v in stats.bytes_out_by_type.items()}
    return {"rtt": rtt, "received": got, "sent": sent, "wall_s": wall, "flushes": flushes}


def measure_sim(terrain: str, clusters: int) -> list[float]:
    from rat_hil.robot.sim import SimRobot

    sim = SimRobot(terrain)
    sim.reset()
    out = []
    for a in _actions(clusters):
        t0 = time.perf_counter()
        sim.step(a)
        out.append(time.perf_counter() - t0)
    return out


def budget(
    n: int,
    received: dict[str, int],
    sent: dict[str, int],
    n_step: int,
    tick_hz: float,
    telemetry: dict[str, int] | None = None,
) -> dict[str, Any]:
    """Bytes per cluster and link utilisation per direction at each baud rate."""
    per_s_clusters = tick_hz / n_step
    down = sent.get("RAT_ACTION", 0) / n  # host -> firmware
    up = received.get("RAT_CLUSTER_STATE", 0) / n  # firmware -> host
    truth = received.get("RAT_SITL_TRUTH", 0) / n  # SITL only (ground truth)
    # 1 Hz heartbeats (the standard one and RAT_HEARTBEAT) + RAT_STATUS from the firmware,
    # amortised over a second's clusters
    housekeeping = sum(received.get(k, 0) for k in ("HEARTBEAT", "RAT_HEARTBEAT", "RAT_STATUS"))
    rows = {}
    for baud in BAUDS:
        cap = baud / 10.0  # bytes/s, 8N1
        row = {
            "down_utilisation": down * per_s_clusters / cap,
            "up_utilisation": (up * per_s_clusters + housekeeping / max(n / per_s_clusters, 1e-9))
            / cap,
            "wire_ms_per_cluster": (down + up) * 10.0 / baud * 1e3,
        }
        if telemetry:
            tel = telemetry["bytes_per_tick"] * tick_hz
            row["up_utilisation_with_telemetry"] = row["up_utilisation"] + tel / cap
        rows[str(baud)] = row
    return {
        "action_bytes_per_cluster": down,
        "cluster_state_bytes_per_cluster": up,
        "sitl_truth_bytes_per_cluster": truth,
        "housekeeping_bytes_per_s": housekeeping / max(n / per_s_clusters, 1e-9),
        "clusters_per_s": per_s_clusters,
        "by_baud": rows,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--clusters", type=int, default=2000)
    parser.add_argument("--terrain", default="plane")
    parser.add_argument("--telemetry-clusters", type=int, default=200)
    args = parser.parse_args()
    from rat_hil.bench.common import write_result

    link = measure_link(args.terrain, args.clusters)
    sim = measure_sim(args.terrain, args.clusters)
    tel = measure_link(args.terrain, args.telemetry_clusters, telemetry=True)
    n_step, tick_hz = DEFAULT_N_STEP, DEFAULT_TICK_HZ  # what the SITL and LinkRobot default to
    tel_ticks = args.telemetry_clusters * n_step
    tel_bytes = {"bytes_per_tick": tel["received"].get("RAT_TICK_TELEMETRY", 0) / tel_ticks}
    b = budget(args.clusters, link["received"], link["sent"], n_step, tick_hz, tel_bytes)
    rt, sm = _percentiles(link["rtt"]), _percentiles(sim)
    data = {
        "terrain": args.terrain,
        "clusters": args.clusters,
        "n_step": n_step,
        "round_trip": rt,
        "sim_step_same_actions": sm,
        "link_overhead_p50_ms": rt["p50_ms"] - sm["p50_ms"],
        "stall_flushes": link["flushes"],
        "bytes_received_by_type": link["received"],
        "bytes_sent_by_type": link["sent"],
        "telemetry_bytes_per_tick": tel_bytes["bytes_per_tick"],
        "budget": b,
    }
    command = (
        f"python -m rat_hil.bench.link_roundtrip --clusters {args.clusters} "
        f"--terrain {args.terrain} --telemetry-clusters {args.telemetry_clusters}"
    )
    lines = [
        f"# Link round trip over the SITL pty, lockstep ({args.terrain}, N_step {n_step})\n",
        f"{args.clusters} clusters, actions uniform in [-0.3, 0.3]; time of `LinkRobot.step()`"
        " (action out, firmware + twin for 5 ticks, cluster state back).\n",
        "| | p50 ms | p99 ms | mean ms | max ms |",
        "|---|---|---|---|---|",
        f"| LinkRobot + SITL round trip | {rt['p50_ms']:.2f} | {rt['p99_ms']:.2f} | "
        f"{rt['mean_ms']:.2f} | {rt['max_ms']:.2f} |",
        f"| SimRobot.step, same actions (physics + Python filter) | {sm['p50_ms']:.2f} | "
        f"{sm['p99_ms']:.2f} | {sm['mean_ms']:.2f} | {sm['max_ms']:.2f} |",
        "",
        f"Link + firmware + SITL loop overhead at p50: **{data['link_overhead_p50_ms']:.2f} ms**"
        f" per cluster; stall flushes during the run: {link['flushes']}.\n",
        "## Bytes per cluster (MAVLink 2 frames as sent; zero-trimmed payloads vary a little)\n",
        "| direction | message | bytes/cluster |",
        "|---|---|---|",
        f"| host -> firmware | RAT_ACTION | {b['action_bytes_per_cluster']:.1f} |",
        f"| firmware -> host | RAT_CLUSTER_STATE | {b['cluster_state_bytes_per_cluster']:.1f} |",
        f"| firmware -> host | HEARTBEAT + RAT_HEARTBEAT + RAT_STATUS (1 Hz) | "
        f"{b['housekeeping_bytes_per_s'] / b['clusters_per_s']:.1f} (amortised) |",
        f"| SITL -> host | ground truth (RAT_SITL_TRUTH, SITL only) | "
        f"{b['sitl_truth_bytes_per_cluster']:.1f} |",
        f"| firmware -> host | RAT_TICK_TELEMETRY (opt-in, per tick) | "
        f"{tel_bytes['bytes_per_tick'] * n_step:.1f} ({tel_bytes['bytes_per_tick']:.1f}/tick) |",
        "",
        f"## Link utilisation at {b['clusters_per_s']:.0f} clusters/s (60 Hz, N_step 5; "
        "8N1 = 10 bits/byte; full duplex, per direction; robot traffic only, no SITL truth)\n",
        "| baud | host -> firmware | firmware -> host | firmware -> host with telemetry "
        "| wire time per cluster (both frames) |",
        "|---|---|---|---|---|",
    ]
    for baud, row in b["by_baud"].items():
        lines.append(
            f"| {int(baud):,} | {row['down_utilisation']:.1%} | {row['up_utilisation']:.1%} | "
            f"{row['up_utilisation_with_telemetry']:.1%} | {row['wire_ms_per_cluster']:.2f} ms |"
        )
    lines.append(
        "\nA pty has no baud rate: on a UART add the wire time to the round trip (plus the "
        "USB-serial adapter's latency timer, often 1-16 ms)."
    )
    md = "\n".join(lines) + "\n"
    path = write_result("link_roundtrip", command, data, md)
    print(md)
    print(f"written to {path}")


if __name__ == "__main__":
    main()
