"""The ports with the drivers at run time: the Linux port's tick jitter (`linux_jitter`) and
deploys through `sitl --devices` and `hitl --board linux-aarch64` (`deploys`)."""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any


def _stats(values: Sequence[float]) -> dict[str, float]:
    import numpy as np

    a = np.asarray(values, float)
    return {
        "n": int(a.size),
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
    }


def linux_jitter(board: str = "linux-native", seconds: float = 30.0) -> dict[str, Any] | None:
    """ratfw-linux's frames against the device models (rat_hil.sim.hitl_linux, disarmed: every
    frame runs the drivers' full I/O over the socket and a twin tick): how late each timerfd
    wake-up is after its slot, and the frame's work, in microseconds."""
    from rat_hil.sim.hitl_linux import LinuxHitl, LinuxHitlUnavailable, check_tools
    from rat_hil.sim.sitl import SitlOptions

    try:
        check_tools(board)
    except LinuxHitlUnavailable:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "jitter.txt"
        h = LinuxHitl(SitlOptions(realtime=True), board=board, jitter_log=str(log))
        try:
            h.open_pty()
            h.run(duration_s=seconds)
        finally:
            h.close()
        rows = [
            tuple(int(v) for v in line.split())
            for line in log.read_text().splitlines()
            if line.strip()
        ]
    rows = [r for r in rows if len(r) == 2][30:]  # the first half second: start-up
    late = _stats([r[0] / 1e3 for r in rows])
    work = _stats([r[1] / 1e3 for r in rows])
    return {
        "board": board,
        "seconds": seconds,
        "frames": len(rows),
        "sched": "SCHED_OTHER",
        "wake_late_us": late,
        "frame_work_us": work,
        "real_figure": board == "linux-native",
    }


def deploys(clusters: int = 100, seed: int = 3) -> list[dict[str, Any]]:
    """A `clusters`-cluster `rat-hil deploy` of the deployable plane policy through `sitl
    --devices` and `hitl --board linux-aarch64`, with what the pulse trace shows."""
    from rat_hil.bench.common import run_deploy
    from rat_hil.policies import RANDOMIZED_DIR
    from rat_hil.sim.hitl_linux import LinuxHitlUnavailable, check_tools
    from rat_hil.sim.sitl import SitlProcess
    from rat_hil.sim.sitl.devices import full_off_outside_arm, read_pulse_trace

    policy = RANDOMIZED_DIR / "plane.onnx"
    runs: list[tuple[str, str, tuple[str, ...]]] = [("sitl --devices", "sitl", ("--devices",))]
    try:
        check_tools("linux-aarch64")
        runs.append(("hitl --board linux-aarch64", "hitl", ("--board", "linux-aarch64")))
    except LinuxHitlUnavailable:
        pass
    out = []
    for name, verb, extra in runs:

        class Proc(SitlProcess):
            pass

        Proc.verb = verb
        with tempfile.TemporaryDirectory() as tmp:
            trace = Path(tmp) / "pulses.jsonl"
            with Proc(
                "plane",
                *extra,
                "--pulse-trace",
                str(trace),
                "--seed",
                str(seed),
                start_timeout_s=240,
            ) as proc:
                _, rep = run_deploy(proc.path, clusters, str(policy), timeout_s=300)
            shown = full_off_outside_arm(read_pulse_trace(str(trace)))
        out.append(
            {
                "run": name,
                "command": f"rat-hil {verb} {' '.join(extra)} --seed {seed} "
                f"--pulse-trace PATH; rat-hil deploy rat_hil/policies/randomized/plane.onnx "
                f"--port PTY --clusters {clusters}",
                "exit_code": rep["exit_code"],
                "termination": rep["termination"],
                "clusters": rep["clusters"],
                "forward_distance_m": rep["forward_distance_m"],
                "late_clusters": rep["timing"]["late_clusters"],
                "pulse_trace": shown,
            }
        )
    return out
