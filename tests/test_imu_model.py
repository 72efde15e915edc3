"""The twin's IMU model (mujoco_twin/imu.py): its statistics match the spec, the twin's tick
sample is the driver's average of the substep samples, and the default twin is unchanged.

Statistical asserts hold over many seeds with stated margins (the estimates' own spread is
far below them: e.g. 200 seeds give the bias sigma to about +-5 % (one sigma)).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import welch

import mujoco_twin
from mujoco_twin.imu import G, ImuModel, ImuSpec

FS = 480.0
GRAVITY_AT_REST = np.array([0.0, 0.0, G, 0.0, 0.0, 0.0])


def quiet(**changes: float) -> ImuSpec:
    """A spec with every error off except `changes`."""
    base = dict(
        acc_noise_density=0.0,
        gyro_noise_density=0.0,
        acc_bias_sigma=0.0,
        gyro_bias_sigma=0.0,
        acc_bias_walk=0.0,
        gyro_bias_walk=0.0,
        acc_scale_sigma=0.0,
        gyro_scale_sigma=0.0,
    )
    base.update(changes)
    return ImuSpec(**base)


def test_white_noise_density_matches_the_spec_over_seeds() -> None:
    spec = quiet(acc_noise_density=175e-6 * G, gyro_noise_density=math.radians(0.014))
    want = np.array([spec.acc_noise_density] * 3 + [spec.gyro_noise_density] * 3)
    for seed in range(5):
        imu = ImuModel(spec, FS)
        imu.reset(seed)
        y = imu.sample(np.tile(GRAVITY_AT_REST, (48_000, 1)))  # 100 s
        _, psd = welch(y - GRAVITY_AT_REST, fs=FS, nperseg=1024, axis=0)
        density = np.sqrt(psd[1:-1].mean(axis=0))  # one-sided, flat for white noise
        np.testing.assert_allclose(density, want, rtol=0.10)
        # the per-sample sigma follows from the one-sided density and the Nyquist band
        np.testing.assert_allclose(
            np.std(y - GRAVITY_AT_REST, axis=0), want * math.sqrt(FS / 2), rtol=0.03
        )


def test_turn_on_bias_and_scale_are_drawn_with_the_spec_sigma() -> None:
    spec = ImuSpec()
    biases, scales = [], []
    for seed in range(200):
        imu = ImuModel(
            quiet(
                acc_bias_sigma=spec.acc_bias_sigma,
                gyro_bias_sigma=spec.gyro_bias_sigma,
                acc_scale_sigma=spec.acc_scale_sigma,
                gyro_scale_sigma=spec.gyro_scale_sigma,
            ),
            FS,
        )
        imu.reset(seed)
        y = imu.sample(np.tile([1.0, 2.0, G, 0.5, -0.5, 1.0], (10, 1)))
        # no noise: every sample is (1 + scale) * x + bias exactly
        np.testing.assert_allclose(
            y,
            np.tile((1 + imu.scale) * [1.0, 2.0, G, 0.5, -0.5, 1.0] + imu.bias, (10, 1)),
            atol=1e-12,
        )
        biases.append(imu.bias)
        scales.append(imu.scale)
    b, s = np.array(biases), np.array(scales)
    np.testing.assert_allclose(b[:, :3].std(), spec.acc_bias_sigma, rtol=0.15)
    np.testing.assert_allclose(b[:, 3:].std(), spec.gyro_bias_sigma, rtol=0.15)
    np.testing.assert_allclose(s[:, :3].std(), spec.acc_scale_sigma, rtol=0.15)
    np.testing.assert_allclose(s[:, 3:].std(), spec.gyro_scale_sigma, rtol=0.15)
    assert abs(b.mean()) < 0.3 * spec.acc_bias_sigma


def test_bias_random_walk_grows_with_sqrt_time() -> None:
    spec = quiet(acc_bias_walk=2e-3, gyro_bias_walk=3e-4)
    t = 20.0
    drift = []
    for seed in range(200):
        imu = ImuModel(spec, FS)
        imu.reset(seed)
        b0 = imu.bias.copy()
        imu.sample(np.zeros((int(t * FS), 6)))
        drift.append(imu.bias - b0)
    d = np.array(drift)
    np.testing.assert_allclose(d[:, :3].std(), spec.acc_bias_walk * math.sqrt(t), rtol=0.15)
    np.testing.assert_allclose(d[:, 3:].std(), spec.gyro_bias_walk * math.sqrt(t), rtol=0.15)


def test_saturation_and_mounting_rotation() -> None:
    imu = ImuModel(quiet(mount_rpy_deg=(0.0, 0.0, 90.0)), FS)
    imu.reset(0)
    # sensor x axis = site +y, sensor y axis = site -x (a board turned 90 deg about z)
    y = imu.sample(np.array([[1.0, 2.0, 3.0, 0.1, 0.2, 0.3]]))[0]
    np.testing.assert_allclose(y, [2.0, -1.0, 3.0, 0.2, -0.1, 0.3], atol=1e-12)
    sat = ImuModel(quiet(), FS)
    y = sat.sample(np.array([[30 * G, -30 * G, 0.0, 50.0, -50.0, 1.0]]))[0]
    np.testing.assert_allclose(
        y, [24 * G, -24 * G, 0.0, math.radians(2000), -math.radians(2000), 1.0]
    )


def test_tick_sample_is_the_mean_of_the_substep_samples() -> None:
    twin = mujoco_twin.Twin("plane", imu=ImuSpec())
    plain = mujoco_twin.Twin("plane")
    rng = np.random.default_rng(1)
    for t in (twin, plain):
        t.reset(seed=3)
    for _ in range(30):
        q = rng.uniform(-1, 1, 8)
        for t in (twin, plain):
            t.set_servo_targets(q)
            t.step_tick()
        s, p = twin.read_sample(), plain.read_sample()
        sub = twin.imu_substep_samples()
        assert sub is not None and sub.shape == (twin.n_substeps, 6)
        np.testing.assert_allclose(s.imu_acc, sub[:, :3].mean(axis=0), atol=1e-12)
        np.testing.assert_allclose(s.imu_gyro, sub[:, 3:].mean(axis=0), atol=1e-12)
        # the exact channels and the physics are those of the twin without an IMU
        np.testing.assert_array_equal(s.acc, p.acc)
        np.testing.assert_array_equal(s.vel, p.vel)
        assert p.imu_acc is None and p.imu_gyro is None


def test_ideal_imu_reads_the_substep_average_of_the_exact_sensors() -> None:
    twin = mujoco_twin.Twin("plane", imu=ImuSpec.ideal())
    twin.reset(seed=0)
    twin.set_servo_targets(np.full(8, 0.5))
    twin.step_tick()
    s = twin.read_sample()
    # not a point sample: the average differs from the last substep's exact reading
    assert not np.allclose(s.imu_acc, s.acc, atol=1e-3)
    np.testing.assert_allclose(s.imu_acc, twin._imu_exact[:, :3].mean(axis=0), atol=1e-12)


def test_same_seed_same_readings_other_seed_other_readings() -> None:
    def run(seed: int) -> np.ndarray:
        twin = mujoco_twin.Twin("plane", imu=ImuSpec())
        twin.reset(seed=seed)
        out = []
        for _ in range(10):
            twin.step_tick()
            s = twin.read_sample()
            out.append(np.concatenate([s.imu_acc, s.imu_gyro]))
        return np.array(out)

    np.testing.assert_array_equal(run(5), run(5))
    assert not np.allclose(run(5), run(6))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_standing_reading_is_gravity_plus_bias(seed: int) -> None:
    twin = mujoco_twin.Twin("plane", imu=ImuSpec())
    twin.reset(seed=seed)
    assert twin.imu is not None
    bias, scale = twin.imu.bias.copy(), twin.imu.scale.copy()
    acc = []
    for _ in range(300):
        twin.step_tick()
        acc.append(twin.read_sample().imu_acc)
    mean = np.mean(acc, axis=0)
    exact = twin.read_sample().acc
    # 5 s standing: white noise averages to < 1 mg; walk 1e-3 * sqrt(5) ~ 2 mm/s^2
    np.testing.assert_allclose(mean, exact * (1 + scale[:3]) + bias[:3], atol=0.02)
