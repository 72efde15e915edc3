"""The estimator's constants: the one owner of every number in ratfw_estimator_params.h.

`python -m rat_hil.estimation.gen_c` writes the C header from this module and
leg_geometry.py; tests/test_estimator_parity.py fails if the checked-in header is stale.
docs/estimation.md explains each number.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from mujoco_twin.names import DEFAULT_SERVO_SPEED

if TYPE_CHECKING:
    from mujoco_twin.params import TwinParams

#: Longest command latency the servo model holds (ticks; the C core's history length).
SERVO_LATENCY_MAX = 3
#: Bounds of the servo model the firmware takes (RATFW_EST_SERVO_SPEED_MAX, rad/s: a 60 degree
#: move in 1 ms, a slew that never binds, what a servo without a speed limit is configured
#: with; RATFW_EST_JOINT_TAU_MAX, s: a joint lag of a second is no servo of this robot)
SERVO_SPEED_MAX = 1000.0
JOINT_TAU_MAX = 1.0
#: Largest share of the linear acceleration compensation (RATFW_EST_LIN_ACC_COMP_MAX)
LIN_ACC_COMP_MAX = 1.0
#: Shape of a leg table (legs FL FR RL RR, axes x y z, the cubic's 10 terms) and the largest
#: |coefficient| the firmware takes (RATFW_EST_LEG_COEF_MAX)
LEG_TABLE_SHAPE = (4, 3, 10)
LEG_COEF_MAX = 1.0
#: a leg table as EstimatorParams keeps it (hashable)
LegTable = tuple[tuple[tuple[float, ...], ...], ...]


def as_leg_table(coef: Any) -> LegTable:
    """A (4, 3, 10) array of foot-tip polynomial coefficients as a checked LegTable: every
    value finite with |c| <= LEG_COEF_MAX, the bounds the firmware holds them to."""
    a = np.asarray(coef, float)
    if a.shape != LEG_TABLE_SHAPE:
        raise ValueError(
            f"a leg table is {LEG_TABLE_SHAPE} (legs, axes, terms), got shape {a.shape}"
        )
    if not (np.isfinite(a).all() and (np.abs(a) <= LEG_COEF_MAX).all()):
        raise ValueError(
            f"a leg table's coefficients must be finite with |c| <= {LEG_COEF_MAX} m "
            f"(the firmware's bound), got up to {float(np.nanmax(np.abs(a))):g}"
        )
    return tuple(tuple(tuple(float(v) for v in axis) for axis in leg) for leg in a)


@dataclass(frozen=True)
class EstimatorParams:
    """Tuning of the attitude filter and the velocity Kalman filter (SI units)."""

    #: local gravity the velocity filter removes (the twin's: MuJoCo's default 9.81)
    gravity: float = 9.81
    #: Mahony proportional gain on the accelerometer's tilt error, rad/s per unit error
    mahony_kp: float = 0.5
    #: Mahony integral gain (gyro-bias estimation), rad/s^2 per unit error
    mahony_ki: float = 0.4
    #: velocity process noise density: accelerometer noise plus what the tick average of the
    #: foot impacts leaves, (m/s^2)^2 per Hz (tuned on twin traces, docs/estimation.md)
    q_vel: float = 0.3
    #: accelerometer-bias random walk of the filter, (m/s^2)^2 per second
    q_acc_bias: float = 1e-4
    #: stance-foot velocity measurement noise (one foot), m/s: passive knee compliance,
    #: servo lag behind the set point model, foot roll and slip
    r_leg: float = 0.5
    #: initial sigmas of the velocity (m/s) and the accelerometer bias (m/s^2)
    p0_vel: float = 0.05
    p0_acc_bias: float = 0.3
    # The servo model: the robot's servos as the leg odometry predicts them from the
    # commands (hobby servos report no angle). A property of the robot, set at run time
    # (ratfw_est_set_servo_model); these defaults are the legacy twin's servo.
    #: the servos' no-load speed (the twin's slew), rad/s
    servo_speed: float = DEFAULT_SERVO_SPEED
    #: time constant of the joints' first-order lag behind the slewed set point, s (the twin's
    #: servo position loop and the tendon stretch; fitted on twin traces, docs/estimation.md)
    joint_tau: float = 0.017
    #: ticks between a command and the servo acting on it (the legacy twin's: 0; an MG90S
    #: behind a 50 Hz PWM frame: 1, mujoco_twin.params ServoModel.realistic)
    servo_latency_ticks: int = 0
    #: share of the filter's own linear acceleration (its world velocity's change over the
    #: last tick, rotated into the trunk frame) taken out of the accelerometer before the
    #: Mahony error: 0 the shipped tuning (off), 1 all of it (ratfw_est_set_lin_acc_comp; run
    #: time, so that the shipped estimated policy keeps observing what it was trained on;
    #: docs/estimation.md "Taking the walk's acceleration out of the tilt")
    lin_acc_comp: float = 0.0
    #: the robot's leg table (as_leg_table: foot tip polynomials in leg_geometry's LEG_POLY
    #: order), uploaded to the firmware (RAT_EST_LEGS_SET); None: the twin's generated one
    legs: LegTable | None = None

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            if name == "legs":
                continue
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if self.lin_acc_comp > LIN_ACC_COMP_MAX:
            raise ValueError(
                f"lin_acc_comp must be in 0..{LIN_ACC_COMP_MAX:g}, got {self.lin_acc_comp!r}"
            )
        if not 0.0 < self.servo_speed <= SERVO_SPEED_MAX:
            raise ValueError(
                f"servo_speed must be in (0, {SERVO_SPEED_MAX:g}] rad/s (the firmware's bound),"
                f" got {self.servo_speed!r}"
            )
        if self.joint_tau > JOINT_TAU_MAX:
            raise ValueError(
                f"joint_tau must be in 0..{JOINT_TAU_MAX:g} s (the firmware's bound), got "
                f"{self.joint_tau!r}"
            )
        lat = self.servo_latency_ticks
        if not (isinstance(lat, int) and 0 <= lat <= SERVO_LATENCY_MAX):
            raise ValueError(
                f"servo_latency_ticks must be a whole number of ticks 0.."
                f"{SERVO_LATENCY_MAX}, got {lat!r}"
            )
        if self.legs is not None:
            object.__setattr__(self, "legs", as_leg_table(self.legs))

    def leg_table(self) -> np.ndarray:
        """The leg table in use, (4, 3, 10) float64: `legs`, or the twin's LEG_POLY."""
        if self.legs is not None:
            return np.asarray(self.legs, float)
        from rat_hil.estimation.leg_geometry import LEG_POLY

        return np.asarray(LEG_POLY, float)

    def with_legs(self, coef: Any) -> EstimatorParams:
        """These parameters with a robot's leg table (e.g. fitted on its twin profile:
        rat_hil.sim.fit_legs.fit_profile)."""
        return replace(self, legs=as_leg_table(coef))

    def with_servo_of(self, twin: TwinParams) -> EstimatorParams:
        """These parameters with the servo model of a twin's servo (what a robot with those
        servos would be configured with): its set point slew and command latency; the joint
        lag stays the one fitted on the legacy twin (with one tick of latency it is also the
        best of the sweep's lags on four of the realistic twin's five scenes:
        docs/results/estimator_servo_model_realistic.md). A servo without a speed limit (or
        one faster than the firmware's bound) slews at SERVO_SPEED_MAX, a slew that never
        binds."""
        servo = twin.servo
        return replace(
            self,
            servo_speed=min(float(servo.speed_rad_s), SERVO_SPEED_MAX),
            servo_latency_ticks=int(servo.latency_ticks),
        )

    def servo_model(self) -> tuple[float, float, int]:
        """(speed rad/s, joint lag s, latency ticks): what RAT_EST_SERVO_SET carries (its hash:
        rat_hil.protocol.servo_model_hash of these)."""
        return (self.servo_speed, self.joint_tau, self.servo_latency_ticks)


DEFAULT_PARAMS = EstimatorParams()
