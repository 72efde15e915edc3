"""What a SITL is started with (SitlOptions: `rat-hil sitl`'s options), the events it reports,
and the SITL-only test stand's Fixture (TwinBridge.hold)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from rat_hil.core.config import DEFAULT_TICK_HZ


@dataclass
class SitlOptions:
    terrain: str = "plane"
    #: pace every tick at the tick rate (a robot's timing); default: lockstep as fast as possible
    realtime: bool = False
    tick_hz: float = DEFAULT_TICK_HZ
    #: "pulse": the twin gets the angle its servo makes of the pulse width (what a robot does);
    #: "angle": the firmware's float angle, without the 1 us pulse quantisation
    servo_input: str = "pulse"
    #: firmware lockstep at start (the host may change it with RAT_CONFIG_SET); None = not realtime
    lockstep: bool | None = None
    watchdog_ticks: int | None = None
    reset_noise: float = 0.0
    #: seed of episode k (k = 0, 1, ...) is seed + k, unless the host sent RAT_CMD_SITL_RESET
    seed: int | None = None
    truth: bool = True
    #: directory with the generated C of an on-board policy (rat-hil export --c): the SITL
    #: runs a libratfw built with it (autonomous mode, RAT_CAP_POLICY)
    policy_c: str | None = None
    #: the SITL's signing key storage (the robot keeps it in flash): 32-byte key + 8-byte
    #: little-endian newest timestamp; missing = unpaired. `rat-hil pair` writes it.
    key_file: str | None = None
    #: apply ServoErrors.draw(miscalibrate) to the twin's servos (a miscalibrated robot)
    miscalibrate: int | None = None
    #: the SITL's calibration storage (the robot keeps it in flash): the firmware's servo
    #: table as JSON, loaded at start and written whenever RAT_CALIB_SET changes it;
    #: missing = the default table
    calibration_store: str | None = None
    #: the firmware's CAN link, and a Lawicel (slcan) adapter on the pty instead of raw
    #: bytes (rat_hil.sim.sitl.can; the host: --port slcan://PATH)
    can: bool = False
    #: more nodes on the SITL's CAN bus, each an slcan adapter on its own pty linked here
    can_nodes: tuple[str, ...] = ()
    #: the firmware's servo model for its estimator, as a robot's port sets it at boot
    #: (ratfw_set_est_servo_model): command latency in ticks, the default slew and joint lag;
    #: None: the firmware's default (the legacy twin's servo, latency 0)
    est_servo_latency: int | None = None
    #: the twin's physics (a mujoco_twin TwinParams, e.g. a robot's fitted profile: `rat-hil
    #: sitl --twin`); None: the legacy twin
    twin_params: Any = None


Event = dict[str, Any]


#: SITL-only test stand: the trunk's mass and inertia are multiplied by this while it is held,
#: so the legs' reactions cannot move it (what a hand holding a robot does)
HOLD_MASS_FACTOR = 1e6


@dataclass(frozen=True)
class Fixture:
    """SITL-only, no firmware has it: the trunk held still in the air at this orientation
    (world, w x y z) and height, as a hand or a jig holds a robot for an IMU calibration or
    lifts it off the floor (TwinBridge.hold; rat_hil/bench/calibration/operator.py uses it)."""

    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    height_m: float = 0.3

    @classmethod
    def facing(cls, up: Any) -> Fixture:
        """Held so that the trunk-frame direction `up` points up: the shortest rotation of
        `up` onto the world's z (calibration's placements say where up is)."""
        u = np.asarray(up, np.float64)
        u = u / np.linalg.norm(u)
        z = np.array([0.0, 0.0, 1.0])
        axis = np.cross(u, z)
        n = float(np.linalg.norm(axis))
        if n < 1e-12:
            return cls((1.0, 0.0, 0.0, 0.0) if u[2] > 0 else (0.0, 1.0, 0.0, 0.0))
        half = 0.5 * float(np.arctan2(n, u @ z))
        axis *= np.sin(half) / n
        return cls((float(np.cos(half)), float(axis[0]), float(axis[1]), float(axis[2])))
