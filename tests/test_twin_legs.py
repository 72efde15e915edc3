"""Leg collision volumes (TwinParams.legs): the realistic legs change only the leg geoms'
collision flags, the hip stops and which touch sensors are the feet; the legacy legs stay bit
for bit; and on the realistic legs less of the ground force bypasses the foot sensors."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from mujoco_twin import Twin, load_model
from mujoco_twin.names import FOOT_NAMES
from mujoco_twin.params import TwinParams
from mujoco_twin.rat_model import REAL_HIP_RANGE
from rat_hil.bench.leg_contact import DEFAULT_POLICY, measure

REALISTIC_LEGS = replace(TwinParams(), legs="realistic")


def arrays(twin: Twin) -> dict[str, bytes]:
    m = twin.model
    return {
        n: getattr(m, n).tobytes()
        for n in dir(m)
        if not n.startswith("_") and isinstance(getattr(m, n), np.ndarray)
    }


def trajectory(twin: Twin, ticks: int = 120) -> bytes:
    twin.reset(seed=5, noise=0.02)
    rng = np.random.default_rng(11)
    out = []
    for _ in range(ticks):
        twin.set_servo_targets(rng.uniform(-1.0, 1.0, 8))
        twin.step_tick()
        out.append(np.concatenate([twin.data.qpos, twin.read_sample().foot_force]))
    return np.array(out).tobytes()


def test_realistic_legs_change_only_the_leg_geoms_and_hip_stops() -> None:
    twin = Twin("plane")
    m, compiled = twin.model, arrays(twin)
    contype = m.geom_contype.copy()
    twin.set_params(REALISTIC_LEGS)
    after = arrays(twin)
    assert {n for n in compiled if compiled[n] != after[n]} == {
        "geom_contype",
        "geom_conaffinity",
        "jnt_range",
    }
    legacy = {m.geom(f"{f}_{p}").id for f in FOOT_NAMES for p in ("upper", "lower", "tip")}
    real = {m.geom(f"{f}_{p}").id for f in FOOT_NAMES for p in ("thigh", "shin", "knee", "sole")}
    assert set(np.flatnonzero(m.geom_contype != contype).tolist()) == legacy | real
    assert all(m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0 for g in legacy)
    assert all(m.geom_contype[g] == 2 and m.geom_conaffinity[g] == 1 for g in real)
    hips = [m.joint(f"{f}_hip").id for f in FOOT_NAMES]
    base = load_model("plane").jnt_range
    moved = np.flatnonzero(np.any(m.jnt_range != base, axis=1)).tolist()
    assert moved == hips
    assert np.all(m.jnt_range[hips] == [-REAL_HIP_RANGE, REAL_HIP_RANGE])
    assert [m.geom(g).name for g in twin.foot_geoms] == [f"{f}_sole" for f in FOOT_NAMES]


def test_legacy_legs_after_realistic_step_bitwise_like_a_fresh_twin() -> None:
    fresh = Twin("plane")
    reference = trajectory(fresh)
    twin = Twin("plane", params=REALISTIC_LEGS)
    assert trajectory(twin) != reference
    twin.set_params(TwinParams())
    assert arrays(twin) == arrays(fresh)
    assert trajectory(twin) == reference


def test_realistic_legs_stand_on_their_soles_and_the_sensors_read_the_weight() -> None:
    twin = Twin("plane", params=REALISTIC_LEGS)
    for _ in range(60):
        twin.set_servo_targets(np.zeros(8))
        twin.step_tick()
    m, d = twin.model, twin.data
    weight = float(m.body_subtreemass[m.body("trunk").id]) * -float(m.opt.gravity[2])
    assert twin.read_sample().foot_force.sum() == pytest.approx(weight, rel=0.02)
    assert twin.read_sample().contact.all()
    touching = {m.geom(g).name for c in d.contact[: d.ncon] for g in (c.geom1, c.geom2)}
    assert touching == {"floor"} | {f"{f}_sole" for f in FOOT_NAMES}
    assert twin.trunk_position()[2] == pytest.approx(Twin("plane").trunk_position()[2], abs=1e-3)


def test_unknown_legs_are_refused() -> None:
    with pytest.raises(ValueError, match="legs"):
        TwinParams(legs="stilts")
    assert TwinParams.realistic().legs == "realistic" and TwinParams().legs == "legacy"


def test_non_foot_share_of_the_ground_force_drops_on_the_realistic_legs() -> None:
    """The shipped plane policy's gait (legacy servo): on the legacy legs about half of the
    ground force goes through the lower legs; the sole pads take most of it. Chaotic physics:
    every seed must drop, and the pooled share by at least 10 points (measured ~22)."""
    seeds = (1, 2, 3)
    for s in seeds:
        old = measure(DEFAULT_POLICY, "plane", "legacy", 1, s, episode_ticks=300)
        new = measure(DEFAULT_POLICY, "plane", "realistic", 1, s, episode_ticks=300)
        assert new.non_foot_force_share < old.non_foot_force_share, s
    old = measure(DEFAULT_POLICY, "plane", "legacy", len(seeds), seeds[0], episode_ticks=300)
    new = measure(DEFAULT_POLICY, "plane", "realistic", len(seeds), seeds[0], episode_ticks=300)
    assert old.non_foot_force_share > 0.35  # the finding, reproduced
    assert new.non_foot_force_share < old.non_foot_force_share - 0.10
    assert 0.0 < new.foot_slip_median_m_s < 0.5 and 0.0 <= new.hip_over_rated_share <= 1.0


def test_reset_noise_keeps_the_sole_pads_out_of_the_floor() -> None:
    twin = Twin("plane", params=REALISTIC_LEGS)
    m, d, g = twin.model, twin.data, twin.foot_geoms
    for seed in range(10):
        twin.reset(seed=seed, noise=0.3)
        low = d.geom_xpos[g, 2] - m.geom_size[g, 1] * np.abs(d.geom_xmat[g, 8]) - m.geom_size[g, 0]
        assert low.min() >= -1e-9, seed
