"""The open-loop trot: commands in range, diagonal pairs in phase, walks forward in the twin."""

from __future__ import annotations

import numpy as np
import pytest

from rat_hil.policy.gait import TrotGait


def test_commands_in_range_and_shape():
    gait = TrotGait()
    t = np.linspace(0.0, 10.0, 2001)
    a = gait.at(t)
    assert a.shape == (t.size, 8)
    assert np.all(a >= -1.0) and np.all(a <= 1.0)
    assert gait(0.3).shape == (8,)
    np.testing.assert_array_equal(gait(0.3), a[np.searchsorted(t, 0.3)])
    big = TrotGait(hip_amplitude_front=2.0, reel_swing_rear=3.0, hip_offset_rear=-0.5)
    b = big.at(t)
    assert np.all(np.abs(b) <= 1.0)


def test_diagonal_pairs_in_phase_and_soft_start():
    same = dict(
        hip_amplitude_rear=0.34, hip_offset_rear=0.2, reel_swing_rear=0.76, reel_stance_rear=-0.17
    )
    gait = TrotGait(ramp_s=0.0, **same)
    t = np.arange(2400) / 600.0  # the half period (0.8333 s) is 500 samples
    a = gait.at(t)
    fl, fr, rl, rr = (a[:, 2 * k : 2 * k + 2] for k in range(4))
    np.testing.assert_allclose(fl, rr)  # FL + RR together
    np.testing.assert_allclose(fr, rl)  # FR + RL together
    assert not np.allclose(fl, fr)
    # FR is FL half a cycle later
    half = round(0.5 / gait.frequency / (t[1] - t[0]))
    np.testing.assert_allclose(fr[half:], fl[:-half], atol=1e-9)
    # the reel winds (lifts the foot) while the hip swings forward, for every leg
    b = TrotGait(ramp_s=0.0).at(t)
    for leg in range(4):
        d_hip = np.gradient(b[:, 2 * leg])
        assert np.mean(b[d_hip > 0, 2 * leg + 1]) > np.mean(b[d_hip < 0, 2 * leg + 1]) + 0.1
    assert np.all(TrotGait()(0.0) == 0.0)  # starts at the neutral pose


def test_bad_parameters():
    with pytest.raises(ValueError):
        TrotGait(frequency=0.0)
    with pytest.raises(ValueError):
        TrotGait(ramp_s=-1.0)


@pytest.mark.parametrize("hold_ticks", [1, 5])
def test_trot_walks_forward_on_the_plane(hold_ticks):
    """Sampled every tick, and held for a 5-tick time cluster as the gait controller does.
    Over three seeded start poses (chaotic contacts): at least two walk and stay upright."""
    from rat_hil.policy.gait import measure_speed

    runs = [
        measure_speed(TrotGait(), "plane", seconds=15.0, seed=s, hold_ticks=hold_ticks, noise=0.02)
        for s in (0, 1, 2)
    ]

    def walks(r: dict) -> bool:
        return (
            0.005 < r["speed_m_s"] < 0.2
            and r["min_up_z"] > 0.9  # never tilted more than ~25 deg
            and r["final_height_m"] > 0.035  # still standing
            and abs(r["lateral_m"]) < 0.1
        )

    assert sum(walks(r) for r in runs) >= 2, runs
