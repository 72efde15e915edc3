"""An IMU as a board driver delivers it: accelerometer and gyro sampled every physics substep.

The twin's `imu_acc` / `imu_gyro` sensors are exact (noise-free, unbounded, aligned with the
imu site). A MEMS part is not. Per physics substep (480 Hz at the default timestep, the part's
output data rate in this model) each axis reads

    y = clip((1 + scale) * (M^T x) + bias + noise, -range, +range)

with x the exact site-frame value, M the mounting rotation (sensor axes in the site frame),
`scale` a per-axis sensitivity error and `bias` the turn-on offset (drawn at reset) plus a
random walk; noise is white with the datasheet's noise density N (one-sided, units/sqrt(Hz)),
so one sample has sigma = N * sqrt(fs / 2). The per-tick sample the firmware gets is what its
driver makes of the FIFO since the last tick: the mean of that tick's substep samples.

Numbers: ImuSpec defaults, mujoco_twin/README.md "IMU model" (Bosch BMI088 datasheet,
BST-BMI088-DS001). One numpy Generator per reset seed: the same seed gives the same readings.
Knows nothing of rat_hil.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

G = 9.80665  # standard gravity, m/s^2 (the datasheet's "g")


@dataclass(frozen=True)
class ImuSpec:
    """Error model of one 6-axis IMU; defaults: a BMI088 (README "IMU model")."""

    #: accelerometer white noise density, (m/s^2)/sqrt(Hz)
    acc_noise_density: float = 175e-6 * G
    #: gyro white noise density, (rad/s)/sqrt(Hz)
    gyro_noise_density: float = math.radians(0.014)
    #: one-sigma turn-on offset per axis (drawn at every reset)
    acc_bias_sigma: float = 0.020 * G
    gyro_bias_sigma: float = math.radians(1.0)
    #: bias random walk, (units/s)/sqrt(Hz): the bias diffuses by this * sqrt(t)
    acc_bias_walk: float = 1e-3
    gyro_bias_walk: float = 1e-4
    #: one-sigma sensitivity (scale factor) error per axis, fraction
    acc_scale_sigma: float = 0.005
    gyro_scale_sigma: float = 0.01
    #: full-scale ranges (the part's widest settings: +-24 g, +-2000 deg/s)
    acc_range: float = 24.0 * G
    gyro_range: float = math.radians(2000.0)
    #: mounting rotation of the sensor axes in the imu site frame, roll-pitch-yaw in degrees
    #: (extrinsic x, y, z); readings are in the sensor frame (the board's mounting matrix is
    #: calibration, calibration/)
    mount_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: a fixed part of the gyro bias (rad/s per axis), added to the turn-on draw at every
    #: reset: what a calibration can measure once (`rat-hil sitl --miscalibrate` injects it)
    gyro_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: the same for the accelerometer: a fixed bias (m/s^2 per axis) and a fixed scale error
    #: (fraction per axis), added to the turn-on draws at every reset
    acc_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    acc_scale_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @staticmethod
    def ideal() -> ImuSpec:
        """No error at all (for tests of everything but the IMU): readings = the exact ones."""
        return ImuSpec(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, math.inf, math.inf)

    def mount_matrix(self) -> np.ndarray:
        """M: columns are the sensor axes in the site frame (R_z(yaw) R_y(pitch) R_x(roll))."""
        r, p, y = (math.radians(a) for a in self.mount_rpy_deg)
        rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
        ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
        rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
        return rz @ ry @ rx


class ImuModel:
    """Turns exact substep readings (n, 6: acc xyz, gyro xyz) into the driver's tick sample."""

    def __init__(self, spec: ImuSpec, sample_hz: float) -> None:
        if sample_hz <= 0:
            raise ValueError(f"sample_hz must be positive, got {sample_hz}")
        self.spec = spec
        self.sample_hz = float(sample_hz)
        dt = 1.0 / self.sample_hz
        s = spec
        self._white = np.array([s.acc_noise_density] * 3 + [s.gyro_noise_density] * 3)
        self._white *= math.sqrt(self.sample_hz / 2.0)
        self._walk = np.array([s.acc_bias_walk] * 3 + [s.gyro_bias_walk] * 3) * math.sqrt(dt)
        self._range = np.array([s.acc_range] * 3 + [s.gyro_range] * 3)
        self._neg_range = -self._range
        m = spec.mount_matrix()
        self._mount_t = np.zeros((6, 6))
        self._mount_t[:3, :3] = m.T
        self._mount_t[3:, 3:] = m.T
        self.bias = np.zeros(6)
        self.scale = np.zeros(6)
        self._rng = np.random.default_rng(0)
        self.reset(None)

    def reset(self, seed: int | None) -> None:
        """New turn-on offsets and scale errors, drawn from `seed` (None: fresh entropy)."""
        s = self.spec
        # a stream of its own, so that the IMU draws never shift the twin's start-pose draws
        self._rng = np.random.default_rng(None if seed is None else [int(seed), 0x1A0])
        self.bias = self._rng.standard_normal(6) * np.array(
            [s.acc_bias_sigma] * 3 + [s.gyro_bias_sigma] * 3
        )
        self.bias[:3] += np.asarray(s.acc_offset, np.float64)
        self.bias[3:] += np.asarray(s.gyro_offset, np.float64)
        self.scale = self._rng.standard_normal(6) * np.array(
            [s.acc_scale_sigma] * 3 + [s.gyro_scale_sigma] * 3
        )
        self.scale[:3] += np.asarray(s.acc_scale_offset, np.float64)

    def sample(self, exact: np.ndarray) -> np.ndarray:
        """Readings of the substeps (n, 6) for exact values (n, 6); advances the bias walk."""
        n = exact.shape[0]
        z = self._rng.standard_normal((2, n, 6))
        bias = self.bias + np.cumsum(z[0] * self._walk, axis=0)
        self.bias = bias[-1].copy()
        y = (exact @ self._mount_t.T) * (1.0 + self.scale) + bias + z[1] * self._white
        np.maximum(y, self._neg_range, out=y)  # the clip to the full-scale range, unwrapped
        return np.minimum(y, self._range, out=y)

    def sample_ticks(self, exact: np.ndarray) -> np.ndarray:
        """sample() of k ticks at once, exact (k, n, 6) -> (k, n, 6): the same draws in the
        same order and the bias walk chained tick to tick as k sample() calls make them,
        bit for bit (tests/test_batch.py), in a handful of array operations."""
        k, n = exact.shape[:2]
        z = self._rng.standard_normal((k, 2, n, 6))  # one stream: the k calls' draws in turn
        steps = np.cumsum(z[:, 0] * self._walk, axis=1)  # each tick's own running sum
        bias = np.empty((k, n, 6))
        prev = self.bias
        for i in range(k):  # each tick starts from the last substep's bias, as sample() does
            np.add(prev, steps[i], out=bias[i])
            prev = bias[i, -1]
        self.bias = prev.copy()
        y = (exact.reshape(k * n, 6) @ self._mount_t.T).reshape(k, n, 6)
        y *= 1.0 + self.scale
        y += bias
        y += z[:, 1] * self._white
        np.maximum(y, self._neg_range, out=y)
        return np.minimum(y, self._range, out=y)
