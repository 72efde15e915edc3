"""SITL: the firmware core (libratfw through ctypes) running against the twin's physics.

Each firmware frame (ratfw_tick_begin) yields the servo pulses; the SITL turns them back into
servo angles with the servo model (the default calibration: what the physical servo does with a
pulse), drives the twin one tick, and feeds the tick's sensor sample back (ratfw_tick_end). The
firmware's serial side is a pseudo-terminal in raw mode, so a host talks to it exactly as to a
robot on /dev/ttyUSB0: pyserial, MAVLink, firmware, filter, servos, physics.

The parts, one file each (rat_hil/sim/sitl/):

- clock.py: FrameClock, the host's pty, the byte pump and the frame schedule (docs/timing.md);
- bridge.py: TwinBridge, what the SITL and the HITL (rat_hil.sim.hitl) share on top: the twin
  with its servo model, limp servos, episodes and ground truth, the viewer, the test stand;
- firmware.py: Sitl, the firmware core behind the bridge, with the port's key and
  calibration storage; policy_c_from_onnx for a firmware with an on-board policy;
- options.py: SitlOptions, Event, the test stand's Fixture;
- miscalibration.py: ServoModel and the errors `--miscalibrate` injects;
- process.py: SitlProcess, `rat-hil sitl --events` as a child process;
- can.py: the SITL's CAN bus (`--can`); devices.py: the board's parts as register models
  (`--devices`); view.py: the viewer (`--viewer`); pty_link.py: the `--link` symlink.

The names callers import are re-exported here (`from rat_hil.sim.sitl import Sitl, ...`);
can, devices and view are imported from their modules (they need more than the SITL does).
"""

from __future__ import annotations

from rat_hil.protocol import STATE_NAMES  # re-exported: the bridges' state events name them
from rat_hil.sim.sitl.bridge import TwinBridge
from rat_hil.sim.sitl.clock import FRAME_SLIP_S, FrameClock, fw_active
from rat_hil.sim.sitl.firmware import STORE_FIELDS, Sitl, policy_c_from_onnx
from rat_hil.sim.sitl.miscalibration import (
    MISCAL_ACC_BIAS,
    MISCAL_ACC_SCALE,
    MISCAL_FOOT_GAIN,
    MISCAL_FOOT_OFFSET_N,
    MISCAL_GYRO_BIAS,
    MISCAL_SCALE,
    MISCAL_TILT_DEG,
    MISCAL_ZERO_RAD,
    FootErrors,
    ImuErrors,
    ServoErrors,
    ServoModel,
    miscalibration,
)
from rat_hil.sim.sitl.options import HOLD_MASS_FACTOR, Event, Fixture, SitlOptions
from rat_hil.sim.sitl.process import SitlProcess

__all__ = [
    "FRAME_SLIP_S",
    "HOLD_MASS_FACTOR",
    "MISCAL_ACC_BIAS",
    "MISCAL_ACC_SCALE",
    "MISCAL_FOOT_GAIN",
    "MISCAL_FOOT_OFFSET_N",
    "MISCAL_GYRO_BIAS",
    "MISCAL_SCALE",
    "MISCAL_TILT_DEG",
    "MISCAL_ZERO_RAD",
    "STATE_NAMES",
    "STORE_FIELDS",
    "Event",
    "Fixture",
    "FootErrors",
    "FrameClock",
    "ImuErrors",
    "ServoErrors",
    "ServoModel",
    "Sitl",
    "SitlOptions",
    "SitlProcess",
    "TwinBridge",
    "fw_active",
    "miscalibration",
    "policy_c_from_onnx",
]
