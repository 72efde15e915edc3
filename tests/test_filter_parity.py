"""The C time-cluster filter (libratfw through ctypes) vs the Python reference on twin traces.

Traces: every scene, TICKS ticks each, recorded once per session from the twin driven by a
trot with per-cluster noise (so that feet touch down and lift off all the time), flailing at
the end of each episode (all feet off: n_air counts), reset to the start pose every
EPISODE_TICKS. Both filters get the identical float64 samples and must agree to ATOL on the
means (they are specified to agree bitwise in float32) and exactly on the contacts, n_air and
the tick counts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

import mujoco_twin
from rat_hil.core.cluster import ClusterState, TimeCluster
from rat_hil.native.binding import CCluster
from rat_hil.policy.gait import TrotGait

pytestmark = pytest.mark.timeout(180)

#: three episodes per scene (3,400-4,500 contact changes each, the assertion wants 1,000)
TICKS = 6_000
EPISODE_TICKS = 2_000
ATOL = 1e-6


@dataclass
class Trace:
    scene: str
    vel: np.ndarray  # (TICKS, 3)
    gyro: np.ndarray
    quat: np.ndarray  # (TICKS, 4)
    contact: np.ndarray  # (TICKS, 4) bool
    episode_start: np.ndarray  # (TICKS,) bool: the twin was reset before this tick


@dataclass
class Reading:
    vel: np.ndarray
    gyro: np.ndarray
    quat: np.ndarray
    contact: np.ndarray


def record(scene: str, seed: int, n_step: int = 5) -> Trace:
    twin = mujoco_twin.Twin(scene)
    gait = TrotGait()
    rng = np.random.default_rng(seed)
    out = {k: [] for k in ("vel", "gyro", "quat", "contact")}
    start = np.zeros(TICKS, bool)
    for tick in range(TICKS):
        k = tick % EPISODE_TICKS
        if k == 0:
            twin.reset(seed=int(rng.integers(1 << 30)), noise=0.05)
            start[tick] = True
        if k % n_step == 0:
            # a noisy trot, then flailing for the last quarter of the episode: feet leave the
            # ground together, so n_air counts up too
            sigma = 0.1 if k < EPISODE_TICKS * 3 // 4 else 0.45
            action = np.clip(gait(k / 60.0) + rng.normal(0.0, sigma, 8), -1, 1)
            twin.set_servo_targets(action * np.pi / 2)
        twin.step_tick()
        s = twin.read_sample()
        for name in out:
            out[name].append(getattr(s, name))
    return Trace(scene, *(np.array(out[n]) for n in ("vel", "gyro", "quat", "contact")), start)


@pytest.fixture(scope="session")
def traces() -> dict[str, Trace]:
    return {scene: record(scene, i) for i, scene in enumerate(mujoco_twin.SCENES)}


def run_filter(flt: TimeCluster | CCluster, trace: Trace, n_step: int) -> list[ClusterState]:
    states: list[ClusterState] = []
    cid = 0
    for t in range(TICKS):
        if trace.episode_start[t]:
            flt.reset()  # the open cluster (if any) is dropped with n_air
        flt.add(Reading(trace.vel[t], trace.gyro[t], trace.quat[t], trace.contact[t]))
        if flt.k == n_step:
            states.append(flt.close(cid))
            cid += 1
    return states


def compare(py: list[ClusterState], c: list[ClusterState]) -> float:
    assert len(py) == len(c)
    worst = 0.0
    for a, b in zip(py, c, strict=True):
        assert a.cluster_id == b.cluster_id and a.n_ticks == b.n_ticks
        for name in ("vel", "gyro", "quat"):
            d = float(np.abs(getattr(a, name).astype(np.float64) - getattr(b, name)).max())
            assert d <= ATOL, f"cluster {a.cluster_id}: {name} differs by {d}"
            worst = max(worst, d)
        assert np.array_equal(a.contact, b.contact), f"cluster {a.cluster_id}: contacts"
        assert a.n_air == b.n_air, f"cluster {a.cluster_id}: n_air {a.n_air} != {b.n_air}"
    return worst


@pytest.mark.parametrize("scene", mujoco_twin.SCENES)
def test_c_filter_matches_python_on_twin_trace(traces: dict[str, Trace], scene: str) -> None:
    trace = traces[scene]
    # the trace is a real test of the OR and of n_air: contacts change and feet leave the ground
    changes = np.count_nonzero(np.diff(trace.contact.astype(np.int8), axis=0))
    assert changes > 1000, f"{scene}: only {changes} contact changes"
    py = run_filter(TimeCluster("mean"), trace, 5)
    c = run_filter(CCluster("mean"), trace, 5)
    worst = compare(py, c)
    air = max(s.n_air for s in py)
    assert air >= 1 and any(not s.contact.all() for s in py)
    print(
        f"{scene}: {len(py)} clusters, {changes} contact changes, max n_air {air}, "
        f"worst |C - Python| {worst:g}"
    )


@pytest.mark.parametrize(("mode", "n_step"), [("last", 5), ("mean", 3), ("mean", 1)])
def test_c_filter_matches_python_other_settings(
    traces: dict[str, Trace], mode: str, n_step: int
) -> None:
    trace = traces["logs"]
    compare(run_filter(TimeCluster(mode), trace, n_step), run_filter(CCluster(mode), trace, n_step))
