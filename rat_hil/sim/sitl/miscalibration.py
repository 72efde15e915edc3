"""What the twin's parts do that a calibration has to undo: the servo model (a pulse to the
angle the physical servo turns to) and the known errors `rat-hil sitl --miscalibrate SEED`
injects into the servos, the IMU and the foot sensors."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from rat_hil.core.config import N_FEET, N_SERVOS
from rat_hil.native.binding import servo_cal, servo_map, us_to_angle

#: --miscalibrate: the largest injected servo zero error (rad) and scale error (fraction)
MISCAL_ZERO_RAD = 0.3
MISCAL_SCALE = 0.10


@dataclass(frozen=True)
class ServoErrors:
    """Known errors of the twin's servos (`rat-hil sitl --miscalibrate SEED`): servo k turns
    to direction[k] * scale[k] * q_nominal + zero_rad[k] for a pulse whose nominal (default
    calibration) angle is q_nominal, as a servo mounted off by a spline tooth, reversed, or
    with another gear ratio would."""

    seed: int
    zero_rad: tuple[float, ...]
    direction: tuple[int, ...]
    scale: tuple[float, ...]

    @classmethod
    def draw(cls, seed: int) -> ServoErrors:
        rng = np.random.default_rng(seed)
        n = N_SERVOS
        zero = rng.uniform(-MISCAL_ZERO_RAD, MISCAL_ZERO_RAD, n)
        direction = rng.choice([-1, 1], n)
        scale = rng.uniform(1.0 - MISCAL_SCALE, 1.0 + MISCAL_SCALE, n)
        return cls(
            int(seed), tuple(map(float, zero)), tuple(map(int, direction)), tuple(map(float, scale))
        )

    def ideal_calibration(self) -> list[dict[str, float]]:
        """Per servo, the calibration that makes the commanded angle the servo's angle:
        direction d, us_per_rad = k0 / s, neutral_us = 1500 - z * d * us_per_rad (k0, 1500:
        the default's us per rad and centre)."""
        nominal = servo_cal()
        out = []
        for z, d, s in zip(self.zero_rad, self.direction, self.scale, strict=True):
            per_rad = float(nominal.us_per_rad) / s
            out.append(
                {
                    "neutral_us": float(nominal.centre_us) - z * d * per_rad,
                    "direction": d,
                    "us_per_rad": per_rad,
                }
            )
        return out

    def as_dict(self) -> dict[str, Any]:
        import mujoco_twin

        ideal = self.ideal_calibration()
        return {
            "seed": self.seed,
            "servos": [
                {
                    "servo": k,
                    "name": name,
                    "zero_rad": self.zero_rad[k],
                    "direction": self.direction[k],
                    "scale": self.scale[k],
                    "ideal": ideal[k],
                }
                for k, name in enumerate(mujoco_twin.ACTUATOR_NAMES)
            ],
        }


#: --miscalibrate: the largest injected fixed gyro bias (rad/s per axis), accelerometer bias
#: (m/s^2 per axis) and scale error (fraction per axis), and IMU mounting tilt (deg)
MISCAL_GYRO_BIAS = 0.05
MISCAL_ACC_BIAS = 0.3
MISCAL_ACC_SCALE = 0.03
MISCAL_TILT_DEG = 5.0
#: --miscalibrate: the largest foot-sensor offset (N) and gain error (fraction)
MISCAL_FOOT_OFFSET_N = 0.1
MISCAL_FOOT_GAIN = 0.2


@dataclass(frozen=True)
class ImuErrors:
    """Known IMU errors of a miscalibrated twin, fixed parts on top of the IMU model's own
    (mujoco_twin.ImuSpec: turn-on bias and scale drawn at every episode, as a real part's):
    a gyro bias, an accelerometer bias and scale error per axis, and a mounting tilt of the
    sensor axes (roll and pitch, yaw 0: only the tilt is what a level robot shows). Drawn
    from its own stream of the seed, so the servo errors of a seed are the same with or
    without it (and the gyro bias is drawn first, as it was before the others existed)."""

    seed: int
    gyro_bias: tuple[float, float, float]
    acc_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    acc_scale: tuple[float, float, float] = (0.0, 0.0, 0.0)  # fraction: reads (1 + s) x
    mount_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @classmethod
    def draw(cls, seed: int) -> ImuErrors:
        rng = np.random.default_rng([int(seed), 1])
        gyro = rng.uniform(-MISCAL_GYRO_BIAS, MISCAL_GYRO_BIAS, 3)
        acc = rng.uniform(-MISCAL_ACC_BIAS, MISCAL_ACC_BIAS, 3)
        scale = rng.uniform(-MISCAL_ACC_SCALE, MISCAL_ACC_SCALE, 3)
        # uniform on the disk of roll^2 + pitch^2 <= tilt^2: the tilt is then <= MISCAL_TILT_DEG
        rho = MISCAL_TILT_DEG * np.sqrt(rng.uniform())
        phi = rng.uniform(0.0, 2.0 * np.pi)
        return cls(
            int(seed),
            _vec3(gyro),
            _vec3(acc),
            _vec3(scale),
            (float(rho * np.cos(phi)), float(rho * np.sin(phi)), 0.0),
        )

    def spec(self, base: Any) -> Any:
        """The twin's ImuSpec `base` with these errors."""
        return dataclasses.replace(
            base,
            gyro_offset=self.gyro_bias,
            acc_offset=self.acc_bias,
            acc_scale_offset=self.acc_scale,
            mount_rpy_deg=self.mount_rpy_deg,
        )

    def tilt_deg(self) -> float:
        """The angle between the sensor's z axis and the trunk's (what a level robot shows)."""
        import mujoco_twin

        m = mujoco_twin.ImuSpec(mount_rpy_deg=self.mount_rpy_deg).mount_matrix()
        return float(np.degrees(np.arccos(np.clip(m[2, 2], -1.0, 1.0))))

    def as_dict(self) -> dict[str, Any]:
        return {
            "gyro_bias_rad_s": list(self.gyro_bias),
            "acc_bias_m_s2": list(self.acc_bias),
            "acc_scale_error": list(self.acc_scale),
            "mount_rpy_deg": list(self.mount_rpy_deg),
            "tilt_deg": self.tilt_deg(),
            "note": "fixed parts, added to the IMU model's turn-on bias and scale draws "
            "of every episode (mujoco_twin.ImuSpec)",
        }


@dataclass(frozen=True)
class FootErrors:
    """Known foot-sensor errors: foot k reports gain[k] * force + offset[k] (N).

    The contact bits the SITL's port gives the firmware are then what an uncalibrated board
    makes of these readings: reading > the twin's threshold (mujoco_twin's
    DEFAULT_CONTACT_THRESHOLD, the one the twin applies to the true force). So a miscalibrated
    robot's contacts are wrong (a positive offset above the threshold: a foot always "on the
    ground"; a negative one or a low gain: late touch-downs, early lift-offs) until
    `rat-hil calibrate --only feet` uploads a threshold per foot (RAT_CALIB_FEET_SET), with
    which the firmware makes the bits itself from the same readings. Without --miscalibrate
    the sample, contacts included, is the twin's, bitwise."""

    seed: int
    offset_n: tuple[float, ...]
    gain: tuple[float, ...]

    @classmethod
    def draw(cls, seed: int) -> FootErrors:
        rng = np.random.default_rng([int(seed), 2])
        offset = rng.uniform(-MISCAL_FOOT_OFFSET_N, MISCAL_FOOT_OFFSET_N, N_FEET)
        gain = rng.uniform(1.0 - MISCAL_FOOT_GAIN, 1.0 + MISCAL_FOOT_GAIN, N_FEET)
        return cls(int(seed), tuple(map(float, offset)), tuple(map(float, gain)))

    def reading(self, force: np.ndarray) -> np.ndarray:
        return np.asarray(self.gain) * np.asarray(force, np.float64) + np.asarray(self.offset_n)

    def as_dict(self) -> dict[str, Any]:
        return {"offset_n": list(self.offset_n), "gain": list(self.gain)}


def _vec3(v: Any) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def miscalibration(seed: int) -> dict[str, Any]:
    """What `--miscalibrate SEED` injects, as its JSON file holds it."""
    return {
        **ServoErrors.draw(seed).as_dict(),
        "imu": ImuErrors.draw(seed).as_dict(),
        "feet": FootErrors.draw(seed).as_dict(),
    }


class ServoModel:
    """What the twin's (physical) servos do with a pulse: the default calibration, inverted
    (and, with errors, turned by them).

    Deliberately not the firmware's current calibration: a wrong calibration uploaded to the
    firmware moves the twin wrongly, as it would move a real robot wrongly.
    """

    def __init__(self, errors: ServoErrors | None = None) -> None:
        self.cal = servo_cal()
        self.errors = errors

    def angles(self, pulse_us: Any) -> np.ndarray:
        q = np.array([us_to_angle(float(us), self.cal) for us in pulse_us])
        if self.errors is None:
            return q
        e = self.errors
        return np.asarray(e.direction) * np.asarray(e.scale) * q + np.asarray(e.zero_rad)

    def chain(self, action: np.ndarray) -> np.ndarray:
        """Host action -> firmware servo map (float32, 1 us pulses) -> servo angle.

        The twin targets that the SITL applies for an action: with these, SimRobot's physics
        can be made bitwise identical to the SITL's (tests/test_sitl_link.py).
        """
        pulses = [servo_map(float(a), self.cal)[1] for a in np.asarray(action, np.float32)]
        return self.angles(pulses)
