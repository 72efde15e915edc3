"""Each reward term (eq. 7-11) against hand-computed values; thresholds in seconds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rat_hil.core.cluster import ClusterState
from rat_hil.core.config import RewardConfig, TimingConfig
from rat_hil.core.reward import Reward, forward_velocity, tilt_deg

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def state(vel=(0.0, 0.0, 0.0), quat=IDENTITY, contact=(1, 1, 1, 1), n_air=0) -> ClusterState:
    return ClusterState(
        cluster_id=0,
        vel=np.array(vel, np.float32),
        gyro=np.zeros(3, np.float32),
        quat=np.array(quat, np.float32),
        contact=np.array(contact, bool),
        n_air=n_air,
        n_ticks=5,
    )


ZERO = np.zeros(8)
REWARD = Reward(RewardConfig(), TimingConfig())


def test_forward_term_is_weighted_velocity_below_threshold() -> None:
    terms = REWARD(state(vel=(0.03, 0.01, 0.0)), ZERO, ZERO)
    assert terms.forward == pytest.approx(5.0 * 0.03, abs=1e-7)
    assert terms.trap == 0.0 and terms.energy == 0.0
    assert terms.total == pytest.approx(0.15, abs=1e-7)


def test_forward_term_is_minus_w_vel_above_threshold() -> None:
    assert REWARD(state(vel=(0.75, 0, 0)), ZERO, ZERO).forward == -5.0
    assert REWARD(state(vel=(0.701, 0, 0)), ZERO, ZERO).forward == -5.0


def test_backward_motion_is_negative_forward_reward() -> None:
    assert REWARD(state(vel=(-0.02, 0, 0)), ZERO, ZERO).forward == pytest.approx(-0.1, abs=1e-7)


def test_velocity_is_rotated_to_the_world_frame() -> None:
    # Trunk yawed by 90 deg: its body-x velocity points along world y, not forward.
    yaw90 = [math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)]
    assert forward_velocity(state(vel=(0.05, 0, 0), quat=yaw90), (1, 0, 0)) == pytest.approx(
        0.0, abs=1e-7
    )
    assert forward_velocity(state(vel=(0, -0.05, 0), quat=yaw90), (1, 0, 0)) == pytest.approx(
        0.05, abs=1e-7
    )


def test_energy_term_penalises_action_change() -> None:
    a = np.array([0.5, -0.5, 0, 0, 0, 0, 0, 0.25])
    terms = REWARD(state(), a, ZERO)
    assert terms.energy == pytest.approx(-0.1 * 1.25)


def test_trap_threshold_is_half_a_second_in_clusters() -> None:
    # 0.5 s at 60 Hz is 30 ticks: 6 clusters of 5 ticks, 30 clusters of 1 tick.
    assert RewardConfig().trap_clusters(TimingConfig(n_step=5)) == 6
    assert RewardConfig().trap_clusters(TimingConfig(n_step=1)) == 30
    assert not REWARD(state(contact=(0, 0, 0, 0), n_air=5), ZERO, ZERO).trapped
    terms = REWARD(state(contact=(0, 0, 0, 0), n_air=6), ZERO, ZERO)
    assert terms.trapped and terms.trap == -5.0


def test_fall_is_detected_from_the_quaternion() -> None:
    roll90 = [math.cos(math.pi / 4), math.sin(math.pi / 4), 0, 0]
    assert tilt_deg(state(quat=roll90)) == pytest.approx(90.0, abs=1e-4)
    terms = REWARD(state(quat=roll90), ZERO, ZERO)
    assert terms.fallen and terms.trap == -5.0
    assert not REWARD(state(), ZERO, ZERO).fallen


def test_timing_conversions() -> None:
    t = TimingConfig()
    assert t.episode_clusters == 400
    assert t.seconds_to_ticks(0.5) == 30
    assert t.cluster_s == pytest.approx(5 / 60)
    with pytest.raises(ValueError):
        TimingConfig(n_step=0)


def test_reward_batch_is_the_reward_of_every_row_bit_for_bit() -> None:
    """reward_batch (the batched envs' reward, rat_hil.sim.batched) against Reward on each
    row: random clusters, upside-down and tilted ones near the fall threshold, degenerate
    quaternions (zero, NaN), velocities across T_vel, trapped and not."""
    from rat_hil.core.reward import reward_batch

    rng = np.random.default_rng(0)
    g = 4000
    quat = rng.normal(size=(g, 4)).astype(np.float32)
    quat[:5] = 0.0  # no attitude: the identity matrix
    quat[5:8] = np.nan
    quat[8:200, 1:3] *= 0.2  # near upright: tilts about the 60 degree threshold
    vel = (rng.normal(size=(g, 3)) * rng.choice([0.05, 0.5, 2.0], size=(g, 1))).astype(np.float32)
    n_air = rng.integers(0, 15, g)
    action, prev = rng.uniform(-1, 1, (g, 8)), rng.uniform(-1, 1, (g, 8))
    batch = reward_batch(REWARD, vel, quat, n_air, action, prev)
    want = [
        REWARD(state(vel=vel[i], quat=quat[i], n_air=int(n_air[i])), action[i], prev[i])
        for i in range(g)
    ]
    for name in ("forward", "trap", "energy", "forward_velocity_m_s", "trapped", "fallen"):
        got = getattr(batch, name)
        ref = np.array([getattr(w, name) for w in want], dtype=got.dtype)
        np.testing.assert_array_equal(got, ref, err_msg=name)
    np.testing.assert_array_equal(batch.total, [w.total for w in want])
    assert batch.fallen.any() and not batch.fallen.all() and batch.trapped.any()
