"""Mystery twins (issue 30, item 6): twin parameter sets drawn from a seed, many of them outside
the ranges the deployable policies were trained under (rat_hil/training/randomization.toml),
for testing and benchmarking `rat-hil identify`. The fitter never sees a mystery's
parameters: only the logs of an excitation run on it (rat_hil/identify/excitation.py); the
truth feeds the evaluation of the fit (tests, rat_hil/bench/identify.py), nothing else.

Ranges (each drawn uniformly, log-uniformly where marked, from `numpy.random.default_rng([seed,
STREAM])`, in the fixed order of `draw`):

| parameter | mystery range | training range |
|---|---|---|
| servo stiffness kp | x0.2 .. x40 of 5 N m/rad, log-uniform | x0.5 .. x2 |
| stall torque | 0.10 .. 0.35 N m, log-uniform | 0.15 .. 0.25 |
| servo speed (slew = no-load) | no limit, half (5.24 rad/s) or 8.7 .. 13.1 rad/s | 8.7 .. 13.1 |
| command latency | 0 .. 3 ticks | 0 .. 2 |
| dead band | 0 .. 0.03 rad (1.7 deg) | 0 .. 0.0175 |
| mass | x0.8 .. x1.6 of 0.2314 kg | 0.23 .. 0.34 kg |
| centre of mass fore-aft | -3 .. +3 cm | -2 .. +2 cm |
| friction | x0.4 .. x1.6 | x0.5 .. x1.5 |
| leg collision volumes | legacy or realistic, even odds | legacy |
| IMU bias / noise (tilt 0) | x0 .. x0.25 (calibrated) / x0.5 .. x3 | x0 .. x3 / x0.5 .. x3 |

The IMU is a calibrated one (`rat-hil calibrate` leaves about a quarter of the BMI088's
typical accelerometer offset and no mounting tilt: docs/results/calibration.md). "No limit" is
a servo whose set point jumps to the command (infinite slew) with a flat torque limit (no
back-EMF curve): the stiff, unlimited servo of issue 30's independent model. The others have
the DC-motor curve of the realistic profile (no-load speed = slew speed, kv = 0).
Knows nothing of rat_hil.
"""

from __future__ import annotations

import math

import numpy as np

from mujoco_twin.names import DEFAULT_SERVO_SPEED
from mujoco_twin.params import LEGS, MAX_LATENCY_TICKS, ServoModel, TwinParams
from mujoco_twin.rat_model import SERVO_KP

#: the random stream of the draws (apart from any other use of the same seed)
STREAM = 30
KP_FACTORS = (0.2, 40.0)
STALL_TORQUE_NM = (0.10, 0.35)
#: the datasheet spread of the no-load speed (as the training ranges)
SPEED_SPREAD_RAD_S = (8.7, 13.1)
HALF_SPEED_RAD_S = DEFAULT_SERVO_SPEED / 2.0
SPEED_KINDS = ("unlimited", "half", "datasheet")
DEADBAND_RAD = (0.0, 0.03)
MASS_SCALE = (0.8, 1.6)
COM_SHIFT_X_M = (-0.03, 0.03)
FRICTION_SCALE = (0.4, 1.6)
IMU_BIAS_SCALE = (0.0, 0.25)
IMU_NOISE_SCALE = (0.5, 3.0)


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def draw(seed: int) -> TwinParams:
    """The mystery twin of `seed` (deterministic)."""
    rng = np.random.default_rng([int(seed), STREAM])
    kp = SERVO_KP * _log_uniform(rng, *KP_FACTORS)
    stall = _log_uniform(rng, *STALL_TORQUE_NM)
    kind = SPEED_KINDS[int(rng.integers(len(SPEED_KINDS)))]
    spread = float(rng.uniform(*SPEED_SPREAD_RAD_S))  # drawn for every kind: stable streams
    latency = int(rng.integers(MAX_LATENCY_TICKS + 1))
    deadband = float(rng.uniform(*DEADBAND_RAD))
    mass = float(rng.uniform(*MASS_SCALE))
    com = float(rng.uniform(*COM_SHIFT_X_M))
    friction = float(rng.uniform(*FRICTION_SCALE))
    legs = LEGS[int(rng.integers(len(LEGS)))]
    bias = float(rng.uniform(*IMU_BIAS_SCALE))
    noise = float(rng.uniform(*IMU_NOISE_SCALE))
    if kind == "unlimited":
        speed, no_load = math.inf, None
    else:
        speed = HALF_SPEED_RAD_S if kind == "half" else spread
        no_load = speed
    servo = ServoModel(
        speed_rad_s=speed,
        stall_torque_nm=stall,
        no_load_speed_rad_s=no_load,
        kp=kp,
        kv=0.0,
        latency_ticks=latency,
        deadband_rad=deadband,
    )
    return TwinParams(
        servo=servo,
        friction_scale=friction,
        mass_scale=mass,
        com_shift_x_m=com,
        imu_bias_scale=bias,
        imu_noise_scale=noise,
        legs=legs,
    )
