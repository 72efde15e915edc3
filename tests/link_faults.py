"""What the link fault tests share (tests/test_link_faults.py, tests/test_link_faults_can.py):
the reference run, the comparison of cluster states, a run with a fault injected before every
step, a record of the host's writes, and what a doubled action may leave behind."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from sitl_parity import sim_robot_with_servo_chain

from rat_hil.core.cluster import ClusterState
from rat_hil.robot.link import LinkRobot
from rat_hil.sim.sitl import SitlProcess

N_STEPS = 40

Reference = tuple[np.ndarray, list[ClusterState]]

#: (repeated_actions, rx_timeouts) after the tests' two doubled actions. A doubled write's
#: second copy is dropped either as a repeat (parsed whole) or, when the pty hands its bytes
#: over in two reads with the lockstep SITL's eager frames between them (each frame ages a
#: partial frame: RATFW_RX_PARTIAL_FRAMES), as a partial that timed out; neither moves a
#: servo. Seen once in a full run; a 3 ms gap inside the copy gives it every time.
DOUBLED_ACTIONS_DROPPED = ((2, 0), (1, 1))


def reference_run() -> Reference:
    """The reference actions and SimRobot's cluster states for them (with the SITL's servo
    chain: bitwise LinkRobot+SITL's on a clean link)."""
    rng = np.random.default_rng(5)
    actions = rng.uniform(-1, 1, (N_STEPS, 8)).astype(np.float32).astype(np.float64)
    sim = sim_robot_with_servo_chain("plane")
    states = [sim.reset()] + [sim.step(a) for a in actions]
    return actions, states


def same(a: ClusterState, b: ClusterState) -> bool:
    return (
        a.cluster_id == b.cluster_id
        and all(np.array_equal(getattr(a, n), getattr(b, n)) for n in ("vel", "gyro", "quat"))
        and np.array_equal(a.contact, b.contact)
        and a.n_air == b.n_air
    )


def run_with_injection(
    sitl: SitlProcess, reference: Reference, inject: Callable[[LinkRobot, int], None]
) -> tuple[LinkRobot, list[ClusterState], list[int]]:
    """Reset and step the reference actions, calling inject(robot, k) before each step."""
    actions, _ = reference
    robot = LinkRobot(sitl.port).connect()
    robot.request_status()
    robot._command(7, "RESET_COUNTERS")  # counters of this run only
    states = [robot.reset()]
    fw_flags = [robot.last_firmware_flags]
    for k, a in enumerate(actions):
        inject(robot, k)
        states.append(robot.step(a))
        fw_flags.append(robot.last_firmware_flags)
    return robot, states, fw_flags


def record_writes(robot: LinkRobot) -> list[bytes]:
    """Every write the robot's transport makes from now on, in order (it still sends)."""
    sent: list[bytes] = []
    write = robot.transport.write

    def recording_write(data: bytes) -> None:
        sent.append(data)
        write(data)

    robot.transport.write = recording_write  # type: ignore[method-assign]
    return sent
