"""The CAN link (issue 13): bus load, latency over slcan vs serial, an independent reader.

    python -m rat_hil.bench.can [--clusters 300] [--rounds 2]

1. Bus load per cluster from the DBC (firmware/protocol/rat_hil.dbc): every frame a cluster
   puts on the bus (host action, firmware cluster state, SITL truth, per-tick telemetry when
   on, RAT_AUTH and the firmware's RAT_FW_AUTH after each message when paired, issue 26),
   as classic CAN 2.0A bits with worst-case bit stuffing, at
   500 kbit/s and 1 Mbit/s.
2. Latency over slcan vs serial, alternating in the same run: `rat-hil deploy --gait
   --lockstep` against `rat-hil sitl` and `rat-hil sitl --can` (the deploy's own timing:
   state -> action on the host, action -> state round trip).
3. An independent reader: python-can's slcan interface on a second node of the SITL's bus
   (--can-node) decodes every frame of a deploy with cantools and the DBC, nothing of rat_hil.
4. The files adding CAN touched (git, against the merge base with main).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

from rat_hil.bench.common import run_deploy, write_result
from rat_hil.core.config import DEFAULT_N_STEP, DEFAULT_TICK_HZ

BITRATES = (500_000, 1_000_000)
#: the deploy both measurements run: the open-loop trot, the firmware waiting for each action
GAIT_DEPLOY = ("--gait", "--lockstep", "--quiet")
REPO = Path(__file__).resolve().parents[2]


def frame_bits(dlc: int) -> int:
    """Bits of a classic CAN 2.0A data frame with dlc bytes, worst-case stuffing: SOF, 11-bit
    id, RTR, IDE, r0, DLC, data and CRC-15 (34 + 8 dlc bits) are stuffed, at worst one bit
    per 4 after the first; CRC delimiter, ACK, EOF and the 3-bit interframe space are not."""
    stuffed = 34 + 8 * dlc
    return stuffed + (stuffed - 1) // 4 + 13


def bus_load(n_step: int = DEFAULT_N_STEP, tick_hz: float = DEFAULT_TICK_HZ) -> dict[str, Any]:
    """Frames and worst-case bits per cluster, and the bus load at each bit rate."""
    from rat_hil.link import messages as lm
    from rat_hil.link.can_codec import AUTH, FIRMWARE, FW_AUTH, HOST, SITL, layouts, load_dbc

    lays = layouts()
    auth_bits = frame_bits(load_dbc().get_message_by_name(AUTH).length)
    fw_auth_bits = frame_bits(load_dbc().get_message_by_name(FW_AUTH).length)

    def entry(cls: type, sender: str, per_cluster: float) -> dict[str, Any]:
        lay = lays[(cls, sender)]
        bits = sum(frame_bits(m.length) for m in lay.segments)
        return {
            "message": cls.__name__,
            "sender": sender,
            "frames": len(lay.segments),
            "bytes": sum(m.length for m in lay.segments),
            "bits": bits,
            "per_cluster": per_cluster,
            "ids": f"{lay.ids[0]:#05x}-{lay.ids[-1]:#05x}",
        }

    rows = [
        entry(lm.Action, HOST, 1),
        entry(lm.ClusterReport, FIRMWARE, 1),
        entry(lm.SitlTruth, SITL, 1),
        entry(lm.TickTelemetry, FIRMWARE, n_step),
    ]
    clusters_hz = tick_hz / n_step
    cases = {
        "robot (action + cluster state)": ["Action", "ClusterReport"],
        "robot, paired (+ RAT_AUTH, RAT_FW_AUTH)": ["Action", "ClusterReport", "auth", "fw_auth"],
        "SITL (+ truth)": ["Action", "ClusterReport", "SitlTruth"],
        "robot + tick telemetry": ["Action", "ClusterReport", "TickTelemetry"],
        "robot + tick telemetry, paired": [
            "Action",
            "ClusterReport",
            "TickTelemetry",
            "auth",
            "fw_auth",
            *["fw_auth"] * n_step,
        ],
        "SITL + truth + telemetry, paired": [
            "Action",
            "ClusterReport",
            "SitlTruth",
            "TickTelemetry",
            "auth",
            "fw_auth",
            *["fw_auth"] * n_step,
        ],
    }
    by_name = {r["message"]: r for r in rows}
    loads = []
    for case, parts in cases.items():
        bits = frames = 0.0
        for p in parts:
            if p in ("auth", "fw_auth"):
                bits += auth_bits if p == "auth" else fw_auth_bits
                frames += 1
            else:
                r = by_name[p]
                bits += r["bits"] * r["per_cluster"]
                frames += r["frames"] * r["per_cluster"]
        loads.append(
            {
                "case": case,
                "frames": frames,
                "bits": bits,
                **{f"load_{b // 1000}k": bits * clusters_hz / b for b in BITRATES},
                **{
                    f"cluster_state_ms_{b // 1000}k": by_name["ClusterReport"]["bits"] / b * 1e3
                    for b in BITRATES
                },
            }
        )
    return {
        "n_step": n_step,
        "tick_hz": tick_hz,
        "clusters_hz": clusters_hz,
        "rows": rows,
        "auth_bits": auth_bits,
        "fw_auth_bits": fw_auth_bits,
        "cases": loads,
    }


def deploy_timing(link: str, clusters: int) -> dict[str, Any]:
    """One `rat-hil deploy --gait --lockstep` against a fresh SITL of the link."""
    from rat_hil.sim.sitl import SitlProcess

    args = ("--can",) if link == "slcan" else ()
    with SitlProcess("plane", *args) as sitl:
        proc, report = run_deploy(sitl.port, clusters, *GAIT_DEPLOY, timeout_s=600)
    if proc.returncode != 0:
        raise RuntimeError(f"deploy on {link} failed ({proc.returncode}): {proc.stderr}")
    t = report["timing"]
    return {
        "state_to_action": t["state_to_action"],
        "roundtrip": t["roundtrip"],
        "late_clusters": t["late_clusters"],
    }


def independent_reader(clusters: int) -> dict[str, Any]:
    """python-can (slcan) + cantools on a second node of the SITL's bus, during a deploy."""
    import can
    import cantools

    from rat_hil.sim.sitl import SitlProcess

    db = cantools.database.load_file(str(REPO / "firmware" / "protocol" / "rat_hil.dbc"))
    counts: Counter[str] = Counter()
    undecoded = [0]
    last: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        node = str(Path(tmp) / "node")
        with SitlProcess("plane", "--can", "--can-node", node) as sitl:
            bus = can.Bus(interface="slcan", channel=node, bitrate=500_000, sleep_after_open=0)
            stop = threading.Event()

            def read() -> None:
                while not stop.is_set():
                    msg = bus.recv(0.05)
                    if msg is None:
                        continue
                    try:
                        dbc = db.get_message_by_frame_id(msg.arbitration_id)
                        last[dbc.name] = dbc.decode(bytes(msg.data))
                        counts[dbc.name] += 1
                    except (KeyError, ValueError):
                        undecoded[0] += 1

            thread = threading.Thread(target=read, daemon=True)
            thread.start()
            _, report = run_deploy(sitl.port, clusters, *GAIT_DEPLOY, timeout_s=600)
            time.sleep(0.5)
            stop.set()
            thread.join(2)
            bus.shutdown()
    return {
        "frames": dict(sorted(counts.items())),
        "undecoded": undecoded[0],
        "deploy_forward_m": report.get("forward_distance_m"),
        "reader_forward_m": last.get("RAT_SITL_TRUTH_3", {}).get("forward_distance"),
        "deploy_clusters": report.get("clusters", 0) + report.get("ramp_clusters", 0),
    }


def touched_files() -> tuple[str, list[str]]:
    """(base, changes): what changed from the commit before docs/can.md (the CAN design, the
    first commit of issue 13's CAN work) to HEAD: both halves, firmware and host."""

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", *args], cwd=REPO, text=True, capture_output=True, check=True
        ).stdout.strip()

    try:
        first = git("log", "--diff-filter=A", "--format=%h", "--", "docs/can.md").split()[-1]
        out = git("diff", "--name-status", f"{first}^", "HEAD")
    except (OSError, subprocess.CalledProcessError, IndexError):
        return "", []
    return f"{first}^", [line.replace("\t", " ") for line in out.splitlines() if line.strip()]


def _ms(d: dict[str, float]) -> str:
    return f"{d['p50_ms']:.2f} / {d['p99_ms']:.2f}"


def markdown(data: dict[str, Any]) -> str:
    load = data["bus_load"]
    lines = [
        "# The CAN link: bus load, latency, an independent reader",
        "",
        "How the numbers are made: rat_hil/bench/can.py (docstring). Design: docs/can.md. "
        + ", ".join(f"{k} {v}" for k, v in data["can_versions"].items())
        + ".",
        "",
        f"## Bus load per cluster (N_step {load['n_step']}, {load['tick_hz']:g} Hz: "
        f"{load['clusters_hz']:g} clusters/s)",
        "",
        "Classic CAN 2.0A, worst-case bit stuffing: a frame of n data bytes is "
        "34 + 8n stuffed bits + (33 + 8n) // 4 stuff bits + 13 (CRC delimiter, ACK, EOF, "
        f"interframe space); 8 bytes: {frame_bits(8)} bits.",
        "",
        "| message | sender | ids | frames | bytes | worst-case bits | per cluster |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in load["rows"]:
        lines.append(
            f"| {r['message']} | {r['sender']} | {r['ids']} | {r['frames']} | "
            f"{r['bytes']} | {r['bits']} | {r['per_cluster']:g} |"
        )
    lines.append(f"| RAT_AUTH | HOST | 0x17f | 1 | 8 | {load['auth_bits']} | 1 (paired) |")
    lines.append(
        f"| RAT_FW_AUTH | FIRMWARE | 0x2ff | 1 | 8 | {load['fw_auth_bits']} | 1 per "
        "firmware message (paired) |"
    )
    lines += [
        "",
        "| traffic | frames/cluster | bits/cluster | load at 500 kbit/s | load at 1 Mbit/s |",
        "|---|---|---|---|---|",
    ]
    for c in load["cases"]:
        lines.append(
            f"| {c['case']} | {c['frames']:g} | {c['bits']:g} | "
            f"{100 * c['load_500k']:.1f} % | {100 * c['load_1000k']:.1f} % |"
        )
    c0 = load["cases"][0]
    lines += [
        "",
        f"The cluster state alone occupies the bus for {c0['cluster_state_ms_500k']:.2f}"
        f" ms at 500 kbit/s ({c0['cluster_state_ms_1000k']:.2f} ms at 1 Mbit/s): that "
        "much of the state -> action budget (one tick, 16.7 ms at 60 Hz, free running) "
        "is the bus's on a robot. The SITL's bus has no bit timing (docs/can.md), so "
        "the latency below is the host's and the pty's, not the bus's.",
        "",
    ]
    lat = data["latency"]
    lines += [
        "## State -> action and round trip, slcan vs serial (same run)",
        "",
        f"`rat-hil deploy --gait --lockstep --clusters {data['clusters']}` against a "
        "fresh `rat-hil sitl` (serial) and `rat-hil sitl --can` (slcan://), alternating, "
        f"{data['rounds']} rounds each. p50 / p99 in ms. 1-min load average "
        f"{data['loadavg'][0]:g} before, {data['loadavg'][1]:g} after, on "
        f"{os.cpu_count()} cores"
        + (
            ": the machine was shared, the p99s are mostly scheduling, compare the p50s."
            if max(data["loadavg"]) > 1.5
            else " (this bench's own processes)."
        ),
        "",
        "| round | link | state -> action (host) | action -> state (round trip) | late |",
        "|---|---|---|---|---|",
    ]
    for r in lat:
        lines.append(
            f"| {r['round']} | {r['link']} | {_ms(r['state_to_action'])} | "
            f"{_ms(r['roundtrip'])} | {r['late_clusters']} |"
        )
    rd = data["reader"]
    lines += [
        "",
        "## An independent reader",
        "",
        "python-can's `slcan` interface on a second node of the SITL's bus "
        "(`rat-hil sitl --can --can-node PATH`) and cantools with "
        "firmware/protocol/rat_hil.dbc, nothing of rat_hil, during a "
        f"{rd['deploy_clusters']}-cluster deploy: frames decoded per DBC message "
        f"({rd['undecoded']} not decodable):",
        "",
        "| DBC message | frames |",
        "|---|---|",
    ]
    for name, n in rd["frames"].items():
        lines.append(f"| {name} | {n} |")
    lines += [
        "",
        f"Forward distance: the deploy reported {rd['deploy_forward_m']} m; the "
        f"reader's last RAT_SITL_TRUTH_3 said {rd['reader_forward_m']} m.",
        "",
        "## Files that adding CAN touched",
        "",
        f"`git diff --name-status {data['files_base']} HEAD`, from the commit before "
        "docs/can.md (A added, M modified):",
        "",
        *[f"- {f}" for f in data["files"]],
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    from importlib.metadata import version

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--clusters", type=int, default=300)
    p.add_argument("--rounds", type=int, default=2)
    args = p.parse_args()
    load_before = os.getloadavg()[0]
    latency = []
    for k in range(args.rounds):
        for link in ("serial", "slcan"):
            latency.append({"round": k + 1, "link": link, **deploy_timing(link, args.clusters)})
            print(latency[-1], file=sys.stderr)
    data = {
        "clusters": args.clusters,
        "rounds": args.rounds,
        "bus_load": bus_load(),
        "latency": latency,
        "reader": independent_reader(120),
    }
    data["files_base"], data["files"] = touched_files()
    data["loadavg"] = [round(load_before, 2), round(os.getloadavg()[0], 2)]
    data["can_versions"] = {n: version(n) for n in ("python-can", "cantools", "pyserial")}
    command = f"python -m rat_hil.bench.can --clusters {args.clusters} --rounds {args.rounds}"
    print(write_result("can", command, data, markdown(data)))


if __name__ == "__main__":
    main()
