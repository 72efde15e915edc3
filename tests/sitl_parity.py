"""SimRobot made the SITL's parity reference (a test helper): its twin gets, for each action,
the servo targets the SITL's twin gets from the firmware (the firmware's own limit on the
action, its servo map, the SITL's servo model), so that SimRobot's cluster states must equal
LinkRobot+SITL's bitwise (tests/test_sitl_link.py, docs/timing.md)."""

from __future__ import annotations

from typing import Any

import numpy as np

from rat_hil.core.config import N_SERVOS, TimingConfig
from rat_hil.protocol.limits import MAX_DELTA_PER_TICK_MILLI
from rat_hil.robot.sim import SimRobot, firmware_angles
from rat_hil.sim.sitl import ServoModel


def sim_robot_with_servo_chain(
    terrain: str = "plane", obs_mode: str = "mean", estimator_params: Any = None, chain: Any = None
) -> SimRobot:
    """A SimRobot whose twin gets the SITL's servo targets for each action (ServoModel.chain).

    SimRobot sets q = a * pi/2; the SITL sets the angle its servo makes of the firmware's
    pulse for a. Routing SimRobot's targets through the same chain removes the only physical
    difference, so its cluster states must equal LinkRobot+SITL's (the parity reference).
    """
    sim = SimRobot(terrain, TimingConfig(obs_mode=obs_mode), estimator_params=estimator_params)
    chain = chain or ServoModel().chain  # (sitl --devices: rat_hil.sim.sitl.devices' chain)
    limit = FirmwareActionLimit(sim.timing.n_step)
    set_targets = sim.twin.set_servo_targets
    limited: list[np.ndarray] = []  # the action as the firmware executes it, this cluster

    def set_limited_targets(q: np.ndarray) -> None:
        limited[:] = [limit(np.asarray(q) / (np.pi / 2))]
        set_targets(chain(limited[0]))

    sim.twin.set_servo_targets = set_limited_targets
    # the estimator's servo angles are the firmware's too: of the limited action
    sim.commanded_angles = lambda action: firmware_angles(limited[0])  # type: ignore[method-assign]
    reset = sim.reset

    def reset_both(seed: int | None = None) -> Any:
        limit.reset()  # an arm: the firmware's previous action is neutral
        return reset(seed)

    sim.reset = reset_both  # type: ignore[method-assign]
    return sim


class FirmwareActionLimit:
    """The firmware's own limit on a host action (ratfw.c limit_host_action), in float32 as
    there: clamp to [-1, 1], then to within 0.2 * n_step of the previous cluster's action."""

    def __init__(self, n_step: int) -> None:
        per_tick = np.float32(MAX_DELTA_PER_TICK_MILLI) / np.float32(1000.0)
        self.delta = np.float32(per_tick * np.float32(n_step))
        self.prev = np.zeros(N_SERVOS, np.float32)

    def reset(self) -> None:
        self.prev[:] = 0.0

    def __call__(self, action: np.ndarray) -> np.ndarray:
        a = np.clip(np.asarray(action, np.float32), np.float32(-1.0), np.float32(1.0))
        a = np.clip(a, self.prev - self.delta, self.prev + self.delta).astype(np.float32)
        self.prev = a
        return a
