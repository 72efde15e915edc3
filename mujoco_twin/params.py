"""The twin's physical parameters that are not in the MJCF: the servo model, scales of the
model's masses and friction, IMU error scales, the start heading and which leg collision
volumes are live.

Two named profiles (README "Twin parameters"):

* `TwinParams.legacy()` (= `TwinParams()`, the default): the twin the shipped policies were
  trained on, bit for bit (tests/test_robustness.py compares every model array);
* `TwinParams.realistic()`: a 9 g MG90S/SG90-class micro servo (torque falling with speed,
  1 tick of command latency, the datasheet's dead band) and the legs' real collision volumes
  (a sole pad along each foot, shin and knee, hip stops at the servo's travel). It becomes
  the default when the policies retrained on it ship (issue 10).

Every perturbation of the robustness benchmark and every domain-randomisation sample is a
TwinParams: applied by `Twin.set_params`, never by editing the policy. Knows nothing of rat_hil.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from mujoco_twin.imu import ImuSpec
from mujoco_twin.names import DEFAULT_SERVO_SPEED
from mujoco_twin.rat_model import SERVO_FORCE, SERVO_KP, SERVO_KV

#: Tower Pro MG90S datasheet at 4.8 V (the SG90 has the same figures): stall torque
#: 1.8 kgf cm, operating speed 0.1 s / 60 deg, dead band width 5 us.
MG90S_STALL_TORQUE_NM = 1.8e-2 * 9.80665  # 1.8 kgf cm = 0.1765 N m
MG90S_NO_LOAD_SPEED = math.radians(60.0) / 0.1  # 10.47 rad/s
#: 5 us dead band at about 11.1 us per degree (180 deg over a 500-2500 us pulse)
MG90S_DEADBAND_RAD = math.radians(5.0 / (2000.0 / 180.0))  # 0.45 deg


#: the longest command latency a ServoModel takes, ticks (issue 30's mystery twins reach 3)
MAX_LATENCY_TICKS = 3

#: the leg geometries of TwinParams.legs
LEGS = ("legacy", "realistic")


@dataclass(frozen=True)
class ServoModel:
    """One hobby servo, all eight alike. Defaults: the legacy twin (rat.xml's numbers)."""

    #: the internal set point slews towards the command at this speed (rad/s)
    speed_rad_s: float = DEFAULT_SERVO_SPEED
    #: torque limit at zero speed, N m (the actuator's forcerange)
    stall_torque_nm: float = SERVO_FORCE
    #: None: the torque limit is +-stall at every speed (legacy). A number: the torque falls
    #: linearly with speed like a DC motor at full voltage, tau = clip(kp*err - kv*omega,
    #: +-stall) - (stall / no_load) * omega (the back-EMF, outside the clip)
    no_load_speed_rad_s: float | None = None
    #: position-loop stiffness (N m/rad) and velocity damping inside the torque clip
    #: (N m s/rad; the legacy twin's stand-in for the back-EMF, 0 with the DC-motor curve)
    kp: float = SERVO_KP
    kv: float = SERVO_KV
    #: a command takes effect this many ticks after it is set (0 .. MAX_LATENCY_TICKS)
    latency_ticks: int = 0
    #: command changes smaller than this (rad) are ignored
    deadband_rad: float = 0.0

    def __post_init__(self) -> None:
        if not self.speed_rad_s > 0:
            raise ValueError(f"servo speed must be positive, got {self.speed_rad_s}")
        if not self.stall_torque_nm > 0:
            raise ValueError(f"stall torque must be positive, got {self.stall_torque_nm}")
        if self.no_load_speed_rad_s is not None and not self.no_load_speed_rad_s > 0:
            raise ValueError(f"no-load speed must be positive, got {self.no_load_speed_rad_s}")
        if not self.kp > 0 or self.kv < 0:
            raise ValueError(f"need kp > 0 and kv >= 0, got kp {self.kp}, kv {self.kv}")
        if self.latency_ticks not in range(MAX_LATENCY_TICKS + 1):
            raise ValueError(
                f"latency_ticks must be 0 .. {MAX_LATENCY_TICKS}, got {self.latency_ticks}"
            )
        if self.deadband_rad < 0:
            raise ValueError(f"dead band must be >= 0, got {self.deadband_rad}")

    @staticmethod
    def legacy() -> ServoModel:
        return ServoModel()

    @staticmethod
    def realistic() -> ServoModel:
        """An MG90S/SG90-class 9 g servo at 4.8 V (README "Twin parameters")."""
        return ServoModel(
            speed_rad_s=MG90S_NO_LOAD_SPEED,
            stall_torque_nm=MG90S_STALL_TORQUE_NM,
            no_load_speed_rad_s=MG90S_NO_LOAD_SPEED,
            kp=SERVO_KP,
            kv=0.0,  # the back-EMF is the curve's (no_load_speed_rad_s)
            latency_ticks=1,
            deadband_rad=MG90S_DEADBAND_RAD,
        )


@dataclass(frozen=True)
class TwinParams:
    """Everything a perturbation or a randomisation sample may change. Defaults: legacy."""

    servo: ServoModel = field(default_factory=ServoModel)
    #: multiplies every geom's friction coefficients (robot and terrain: MuJoCo takes the
    #: larger of the two geoms', so scaling only one side would not scale the contact)
    friction_scale: float = 1.0
    #: multiplies every robot body's mass and inertia (0.2314 kg nominal)
    mass_scale: float = 1.0
    #: moves the trunk's centre of mass forward (+x, m)
    com_shift_x_m: float = 0.0
    #: multiply the IMU's turn-on offsets and bias walk / its noise densities (ImuSpec);
    #: no effect on a twin without the IMU model (the privileged observation)
    imu_bias_scale: float = 1.0
    imu_noise_scale: float = 1.0
    #: added to the IMU's mounting roll and pitch (degrees)
    imu_tilt_deg: tuple[float, float] = (0.0, 0.0)
    #: yaw of the robot at reset (degrees; 0 = facing the course, +x)
    initial_heading_deg: float = 0.0
    #: leg collision volumes and hip stops (README "Leg collision volumes"): "legacy", thin
    #: 1.5 mm segments, feet touching only through the toe spheres, hips stopping at +-1.75
    #: rad; "realistic", the leg parts' own thickness, a knee boss, a sole pad along the foot
    #: segment (what the foot sensor reads) and the hips stopping at the servo's travel
    legs: str = "legacy"

    def __post_init__(self) -> None:
        for name in ("friction_scale", "mass_scale"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.imu_bias_scale < 0 or self.imu_noise_scale < 0:
            raise ValueError("IMU error scales must be >= 0")
        if len(self.imu_tilt_deg) != 2:
            raise ValueError("imu_tilt_deg is (roll, pitch)")
        if self.legs not in LEGS:
            raise ValueError(f"legs must be one of {', '.join(LEGS)}, got {self.legs!r}")

    @staticmethod
    def legacy() -> TwinParams:
        return TwinParams()

    @staticmethod
    def realistic() -> TwinParams:
        return TwinParams(servo=ServoModel.realistic(), legs="realistic")

    def imu_spec(self, base: ImuSpec) -> ImuSpec:
        """`base` with this sample's IMU errors (equal to `base` at the defaults)."""
        b, n = self.imu_bias_scale, self.imu_noise_scale
        if (b, n, tuple(self.imu_tilt_deg)) == (1.0, 1.0, (0.0, 0.0)):
            return base
        r, p, y = base.mount_rpy_deg
        return replace(
            base,
            acc_noise_density=base.acc_noise_density * n,
            gyro_noise_density=base.gyro_noise_density * n,
            acc_bias_sigma=base.acc_bias_sigma * b,
            gyro_bias_sigma=base.gyro_bias_sigma * b,
            acc_bias_walk=base.acc_bias_walk * b,
            gyro_bias_walk=base.gyro_bias_walk * b,
            mount_rpy_deg=(r + self.imu_tilt_deg[0], p + self.imu_tilt_deg[1], y),
        )


PROFILES: dict[str, TwinParams] = {
    "legacy": TwinParams.legacy(),
    "realistic": TwinParams.realistic(),
}
