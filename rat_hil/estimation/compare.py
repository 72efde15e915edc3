"""Comparing attitudes: tilt errors, and an independent attitude filter (imufusion)."""

from __future__ import annotations

from typing import Any

import numpy as np

from rat_hil.core.config import DEFAULT_TICK_HZ


def up_in_body(quat: np.ndarray) -> np.ndarray:
    """World up (R^T e_z) in the trunk frame, per row of (w, x, y, z) quaternions."""
    w, x, y, z = np.asarray(quat, float).T
    up = np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z], axis=1)
    return up / np.linalg.norm(up, axis=1, keepdims=True)


def tilt_error_deg(quat: np.ndarray, true_quat: np.ndarray) -> np.ndarray:
    """Angle between two attitudes' up directions (heading does not count), per row."""
    c = (up_in_body(quat) * up_in_body(true_quat)).sum(axis=1)
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def imufusion_quats(
    acc: np.ndarray,
    gyro: np.ndarray,
    episode_start: np.ndarray,
    tick_hz: float = DEFAULT_TICK_HZ,
    gain: float = 0.5,
) -> np.ndarray | None:
    """x-io's Fusion AHRS (imufusion) on the same IMU samples, restarted with each episode;
    None without imufusion. gyro rad/s, acc m/s^2 (trunk frame). Settings: Fusion's
    defaults for the gain (0.5) and acceleration rejection (10 deg), recovery after 5 s."""
    try:
        import imufusion
    except ImportError:
        return None
    ahrs: Any = None
    out = []
    for t in range(acc.shape[0]):
        if ahrs is None or episode_start[t]:
            ahrs = imufusion.Ahrs()
            s = imufusion.AhrsSettings()
            s.convention = imufusion.CONVENTION_NWU
            s.gain = gain
            s.gyroscope_range = 2000.0
            s.acceleration_rejection = 10.0
            s.magnetic_rejection = 0.0
            s.rejection_timeout = int(5 * tick_hz)
            s.sample_rate = int(round(tick_hz))
            ahrs.set_settings(s)
            # Fusion starts with 3 s of high gain that trusts the accelerometer: an episode
            # starts level and settled, so begin with the steady-state gain
            ahrs.skip_startup()
        ahrs.update_no_magnetometer(np.degrees(gyro[t]), acc[t] / 9.81)
        out.append(np.array(ahrs.get_quaternion(), float))
    return np.array(out)
