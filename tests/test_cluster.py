"""The time cluster: eq. 5 == eq. 4, contact OR, n_air, the "last" ablation mode."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from rat_hil.core.cluster import TimeCluster


@dataclass
class Reading:
    vel: np.ndarray
    gyro: np.ndarray
    quat: np.ndarray
    contact: np.ndarray


def random_readings(rng: np.random.Generator, n: int, p_contact: float = 0.5) -> list[Reading]:
    return [
        Reading(
            vel=rng.normal(0, 0.2, 3),
            gyro=rng.normal(0, 3.0, 3),
            quat=rng.normal(0, 1, 4),
            contact=rng.random(4) < p_contact,
        )
        for _ in range(n)
    ]


@pytest.mark.parametrize("n_step", [1, 2, 5, 7, 16])
def test_incremental_mean_equals_batch_mean(n_step: int) -> None:
    rng = np.random.default_rng(n_step)
    cluster = TimeCluster("mean")
    for trial in range(50):
        readings = random_readings(rng, n_step)
        for r in readings:
            cluster.add(r)
        state = cluster.close(trial)
        for name in ("vel", "gyro", "quat"):
            batch = np.mean([getattr(r, name) for r in readings], axis=0)  # eq. 4
            np.testing.assert_allclose(getattr(state, name), batch, atol=2e-6, rtol=1e-6)
        assert state.n_ticks == n_step
        assert state.cluster_id == trial


def test_contact_is_or_over_the_cluster() -> None:
    cluster = TimeCluster()
    pattern = [
        [0, 0, 0, 0],
        [0, 1, 0, 0],
        [0, 0, 0, 0],
        [0, 0, 0, 1],
        [0, 0, 0, 0],
    ]
    for c in pattern:
        cluster.add(Reading(np.zeros(3), np.zeros(3), np.zeros(4), np.array(c, bool)))
    state = cluster.close(0)
    # c_F = 0 only for the feet whose every reading was 0.
    assert state.contact.tolist() == [False, True, False, True]
    assert state.contact_bits == 0b1010
    assert state.n_air == 0


def feed(cluster: TimeCluster, contacts: list[list[int]], cid: int) -> int:
    for c in contacts:
        cluster.add(Reading(np.zeros(3), np.zeros(3), np.zeros(4), np.array(c, bool)))
    return cluster.close(cid).n_air


def test_n_air_counts_consecutive_airborne_clusters_and_resets_on_contact() -> None:
    cluster = TimeCluster()
    air = [[0, 0, 0, 0]] * 5
    one_touch = [[0, 0, 0, 0]] * 4 + [[1, 0, 0, 0]]
    assert [feed(cluster, air, i) for i in range(3)] == [1, 2, 3]
    assert feed(cluster, one_touch, 3) == 0  # eq. 10: any contact resets n_air
    assert feed(cluster, air, 4) == 1
    cluster.reset()
    assert cluster.n_air == 0
    assert feed(cluster, air, 0) == 1


def test_last_mode_keeps_only_the_last_tick() -> None:
    rng = np.random.default_rng(3)
    readings = random_readings(rng, 5)
    readings[-1].contact = np.zeros(4, bool)
    readings[0].contact = np.ones(4, bool)
    cluster = TimeCluster("last")
    for r in readings:
        cluster.add(r)
    state = cluster.close(0)
    np.testing.assert_allclose(state.vel, readings[-1].vel, atol=1e-7)
    np.testing.assert_allclose(state.quat, readings[-1].quat, atol=1e-7)
    assert not state.contact.any()  # no OR: the first tick's contacts are not seen
    assert state.n_air == 1


def test_closing_an_empty_cluster_is_an_error() -> None:
    with pytest.raises(RuntimeError):
        TimeCluster().close(0)


def test_unknown_mode_is_refused() -> None:
    with pytest.raises(ValueError, match="mode"):
        TimeCluster("median")


@pytest.mark.parametrize("mode", ["mean", "last", "estimated"])
def test_close_clusters_is_add_ticks_and_close_of_each_filter(mode: str) -> None:
    """The batched envs' time clusters (close_clusters, one row of ticks per filter) against
    add_ticks and close of each filter: states, n_air and the filters left empty."""
    from rat_hil.core.cluster import close_clusters

    rng = np.random.default_rng(1)
    a, b = [TimeCluster(mode) for _ in range(6)], [TimeCluster(mode) for _ in range(6)]
    for step in range(20):
        vel, gyro = rng.normal(size=(6, 5, 3)), rng.normal(size=(6, 5, 3)).astype(np.float32)
        quat, contact = rng.normal(size=(6, 5, 4)), rng.random((6, 5, 4)) < 0.1
        got, mean, ors = close_clusters(a, [step] * 6, vel, gyro, quat, contact)
        for f, s, i in zip(b, got, range(6), strict=True):
            f.add_ticks(vel[i], gyro[i], quat[i], contact[i])
            want = f.close(step)
            for k in ("vel", "gyro", "quat", "contact"):
                np.testing.assert_array_equal(getattr(s, k), getattr(want, k), err_msg=k)
                assert getattr(s, k).dtype == getattr(want, k).dtype
            assert (s.n_air, s.n_ticks, s.cluster_id) == (want.n_air, want.n_ticks, step)
        np.testing.assert_array_equal(mean[:, 6:10], np.stack([s.quat for s in got]))
        np.testing.assert_array_equal(ors, np.stack([s.contact for s in got]))
    assert [f.n_air for f in a] == [f.n_air for f in b] and any(f.n_air for f in a)
    assert all(f.k == 0 for f in a)
