"""Fault timing in wall-clock time: what the fault tests assert in counts, frames and states.

    python -m rat_hil.bench.fault_timing [--repeats 5]

tests/test_link_faults.py, test_deploy_faults.py and test_security.py assert the firmware's
counters, the SITL's frame numbers and the states; how long the same faults take in real time
depends on the machine and lives here:

- watchdog: the host goes silent (LinkRobot, lockstep); seconds from the host's last frame to
  DISARMED (the SITL's clock; wd / 60 s when the waiting frames are paced at 60 Hz);
- link loss: the SITL killed; seconds until the host's step raises LinkClosed;
- recovery: 5 % of the reads lose a byte; per-step seconds (a lost cluster state costs a
  stall and a resend, never the link timeout);
- second Ctrl-C: `rat-hil deploy` ramping to rest gets a second SIGINT; milliseconds from the
  signal to the SITL's DISARMED (both CLOCK_MONOTONIC).
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import time
from typing import Any

import numpy as np

from rat_hil.bench.common import command_line, write_result
from rat_hil.core.config import DEFAULT_TICK_HZ
from rat_hil.link.can_record import RECORD_LEN
from rat_hil.link.transport import Transport, TransportWrapper
from rat_hil.protocol.limits import WATCHDOG_TICKS_DEFAULT, WATCHDOG_TICKS_MAX


def _stats(x: list[float], scale: float = 1.0) -> dict[str, float]:
    a = np.asarray(x, float) * scale
    return {
        "n": int(a.size),
        "median": round(float(np.median(a)), 4),
        "max": round(float(a.max()), 4),
    }


def watchdog_trip(repeats: int) -> list[float]:
    from rat_hil.robot.link import LinkRobot
    from rat_hil.sim.sitl import SitlProcess

    out = []
    with SitlProcess("plane") as sitl:
        for _ in range(repeats):
            robot = LinkRobot(sitl.path).connect()
            robot.reset()
            for _ in range(5):
                robot.step(np.zeros(8))
            seen = len(sitl.events)  # silent from here
            event = sitl.wait_event(
                lambda e: e["event"] == "state" and e["state"] == "DISARMED", 5.0, after=seen
            )
            out.append(float(event["seconds_since_host"]))
            robot.close()
    return out


def link_loss(repeats: int) -> list[float]:
    from rat_hil.link.errors import LinkClosed
    from rat_hil.robot.link import LinkRobot
    from rat_hil.sim.sitl import SitlProcess

    out = []
    for _ in range(repeats):
        with SitlProcess("plane") as sitl:
            robot = LinkRobot(sitl.path, timeout_s=1.0).connect()
            robot.reset()
            robot.step(np.zeros(8))
            assert sitl.proc is not None
            sitl.proc.kill()
            sitl.proc.wait(5)
            t0 = time.monotonic()
            try:
                robot.step(np.zeros(8))
            except LinkClosed:
                out.append(time.monotonic() - t0)
            robot.close()
    return out


class CorruptingReads(TransportWrapper):
    """Delegates to a transport and damages a share of the reads (seeded): lost or damaged
    cluster states. Serial: one byte flipped, as a noisy cable does. CAN: one frame lost (a
    corrupted frame never reaches a CAN receiver, its CRC-15 drops it; what an adapter loses
    in an overrun is gone). `corrupted` counts the damaged reads."""

    def __init__(self, inner: Transport, share: float, seed: int) -> None:
        from rat_hil.link.can_transport import CanTransport

        super().__init__(inner)
        self.share = share
        self.rng = np.random.default_rng(seed)
        self.frames = isinstance(inner, CanTransport)
        self.corrupted = 0

    def read(self, timeout_s: float) -> bytes:
        data = self.inner.read(timeout_s)
        if data and self.rng.random() < self.share:
            b = bytearray(data)
            if self.frames:
                k = int(self.rng.integers(0, len(b) // RECORD_LEN)) * RECORD_LEN
                del b[k : k + RECORD_LEN]
            else:
                b[int(self.rng.integers(0, len(b)))] ^= 0x5A
            self.corrupted += 1
            data = bytes(b)
        return data


def recovery(clusters: int, seed: int = 11) -> dict[str, Any]:
    from rat_hil.link.transport import transport_for
    from rat_hil.robot.link import LinkRobot
    from rat_hil.sim.sitl import SitlProcess

    with SitlProcess("plane") as sitl:
        transport = CorruptingReads(transport_for(sitl.path), 0.0, seed)
        robot = LinkRobot(transport, timeout_s=2.0, watchdog_ticks=WATCHDOG_TICKS_MAX).connect()  # type: ignore[arg-type]
        rng = np.random.default_rng(seed)
        robot.reset()
        transport.share = 0.05
        steps, recovered = [], []
        for _ in range(clusters):
            resent = robot.resent_actions
            t0 = time.perf_counter()
            robot.step(rng.uniform(-0.3, 0.3, 8))
            dt = time.perf_counter() - t0
            (recovered if robot.resent_actions > resent else steps).append(dt)
        transport.share = 0.0
        robot.close()
    return {"clean_steps_ms": _stats(steps, 1e3), "recovered_steps_ms": _stats(recovered, 1e3)}


def second_ctrl_c(repeats: int) -> list[float]:
    from rat_hil.sim.sitl import SitlProcess

    def state(e: dict, name: str) -> bool:
        return e["event"] == "state" and e["state"] == name

    out = []
    for _ in range(repeats):
        with SitlProcess("plane") as sitl:
            dep = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "rat_hil.cli.main",
                    "deploy",
                    "--gait",
                    "--port",
                    sitl.path,
                    "--ramp",
                    "2.0",
                    "--json",
                    "--quiet",
                ],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            try:
                sitl.wait_event(lambda e: state(e, "RUNNING"), 30)
                time.sleep(0.5)  # a run to interrupt (scenario, not synchronisation)
                seen = len(sitl.events)
                dep.send_signal(signal.SIGINT)
                time.sleep(0.3)  # inside the 2 s ramp
                dep.send_signal(signal.SIGINT)
                t2 = time.monotonic()
                disarm = sitl.wait_event(lambda e: state(e, "DISARMED"), 5, after=seen)
                out.append(float(disarm["t"]) - t2)
                dep.communicate(timeout=30)
            finally:
                if dep.poll() is None:
                    dep.kill()
                    dep.communicate()
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--clusters", type=int, default=600)
    args = ap.parse_args(argv)
    wd = watchdog_trip(args.repeats)
    loss = link_loss(args.repeats)
    rec = recovery(args.clusters)
    ctrl_c = second_ctrl_c(args.repeats)
    data = {
        "watchdog_trip_s": _stats(wd),
        "watchdog_expected_s": round(WATCHDOG_TICKS_DEFAULT / DEFAULT_TICK_HZ, 4),
        "link_loss_s": _stats(loss),
        "recovery_5pc_lossy_reads": rec,
        "second_ctrl_c_to_disarmed_ms": _stats(ctrl_c, 1e3),
    }
    md = (
        "# Fault timing (wall clock)\n\n"
        "The fault tests assert counts, frames and states; these are the same faults in real "
        "time on this machine (serial link, SITL on a pty).\n\n"
        "| fault | median | max | n |\n|---|---|---|---|\n"
        f"| watchdog trip after the host's last frame (s; {WATCHDOG_TICKS_DEFAULT} ticks = "
        f"{data['watchdog_expected_s']} s) | "
        f"{data['watchdog_trip_s']['median']} | {data['watchdog_trip_s']['max']} | "
        f"{data['watchdog_trip_s']['n']} |\n"
        f"| SITL killed -> LinkClosed (s) | {data['link_loss_s']['median']} | "
        f"{data['link_loss_s']['max']} | {data['link_loss_s']['n']} |\n"
        f"| step, 5 % lossy reads, no recovery (ms) | {rec['clean_steps_ms']['median']} | "
        f"{rec['clean_steps_ms']['max']} | {rec['clean_steps_ms']['n']} |\n"
        f"| step with a recovery (stall + resend, ms) | "
        f"{rec['recovered_steps_ms']['median']} | {rec['recovered_steps_ms']['max']} | "
        f"{rec['recovered_steps_ms']['n']} |\n"
        f"| second Ctrl-C -> DISARMED (ms) | {data['second_ctrl_c_to_disarmed_ms']['median']} |"
        f" {data['second_ctrl_c_to_disarmed_ms']['max']} | "
        f"{data['second_ctrl_c_to_disarmed_ms']['n']} |\n"
    )
    path = write_result("fault_timing", command_line(), data, md)
    print(md)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
