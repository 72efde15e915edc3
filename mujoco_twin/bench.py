"""Twin speed: ticks per second of Twin.step_tick on one core, with and without noslip.

    /opt/venv/bin/python -m mujoco_twin.bench [--scene plane] [--ticks 6000]

The command is a smooth 1 Hz sweep of all servos (the robot walks about, nothing falls), and
each tick also reads a SensorSample, as a training loop does.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mujoco_twin.twin import Twin


def ticks_per_second(scene: str = "plane", ticks: int = 6000, noslip: int | None = None) -> float:
    twin = Twin(scene)
    if noslip is not None:
        twin.model.opt.noslip_iterations = noslip
    twin.reset(seed=0)
    t = np.arange(ticks) / twin.tick_hz
    phase = np.array([0.0, 0.25, 0.5, 0.75, 0.5, 0.75, 0.0, 0.25])
    cmds = 0.3 * np.sin(2 * np.pi * (t[:, None] + phase)) * (np.pi / 2)
    start = time.perf_counter()
    for k in range(ticks):
        twin.set_servo_targets(cmds[k])
        twin.step_tick()
        twin.read_sample()
    return ticks / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scene", default="plane")
    parser.add_argument("--ticks", type=int, default=6000)
    args = parser.parse_args()
    for noslip in (None, 0):
        label = "as built (noslip 5)" if noslip is None else "noslip off"
        best = max(ticks_per_second(args.scene, args.ticks, noslip) for _ in range(3))
        print(f"{args.scene}, {label}: {best:.0f} ticks/s ({best / 60:.0f}x real time)")


if __name__ == "__main__":
    main()
