"""bench.estimator_servo_model: the estimator's velocity error follows the servo model.

The realistic twin's servo acts on a command one tick late (mujoco_twin.params,
ServoModel.realistic); the legacy twin's in the same tick. The sweep's claim, over three
seeds: the leg odometry fed the commands one tick late is clearly better on the realistic
twin and clearly worse on the legacy one (margins 10 % of the shipped model's error)."""

from __future__ import annotations

import pytest

from rat_hil.bench.estimator_servo_model import forward_rmse
from rat_hil.estimation.params import DEFAULT_PARAMS


@pytest.mark.parametrize("profile, late_is_better", [("realistic", True), ("legacy", False)])
def test_one_tick_late_commands_match_the_twin_servo(profile, late_is_better):
    from mujoco_twin.params import PROFILES
    from rat_hil.sim.estimator_traces import record

    params = None if profile == "legacy" else PROFILES[profile]
    tau = DEFAULT_PARAMS.joint_tau
    for seed in (1, 2, 3):
        trace = record("plane", 1000, seed, params=params)
        now, late = forward_rmse(trace, 0, tau), forward_rmse(trace, 1, tau)
        if late_is_better:
            assert late < 0.9 * now, (seed, now, late)
        else:
            assert now < 0.9 * late, (seed, now, late)
