"""What the estimator and the foot contact benches share: a SITL that keeps one record of the
twin per cluster tick (the truth a firmware's output is compared with), and lockstep episodes
that pair each cluster state with the records of its own ticks."""

from __future__ import annotations

import threading
from collections.abc import Iterable, Iterator
from typing import Any

import numpy as np

from rat_hil.sim.sitl import Sitl


class TickRecordingSitl(Sitl):
    """The SITL, keeping `record(sample)` of every cluster tick (the physics thread appends,
    the bench takes them between episodes: hence the lock)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._records: list[Any] = []
        self._records_lock = threading.Lock()

    def record(self, sample: Any) -> Any:
        """What to keep of one cluster tick's twin sample."""
        raise NotImplementedError

    def _physics_tick(
        self, enabled: bool, pulse_us: Any, angle_rad: Any = None, in_cluster: bool = False
    ) -> Any:
        sample = super()._physics_tick(enabled, pulse_us, angle_rad, in_cluster)
        if in_cluster:
            item = self.record(sample)
            with self._records_lock:
                self._records.append(item)
        return sample

    def take(self) -> list[Any]:
        """The records since the last take, oldest first."""
        with self._records_lock:
            out, self._records = self._records, []
        return out


def lockstep_episodes(
    robot: Any, sitl: TickRecordingSitl, seeds: Iterable[int], clusters: int, policy: Any
) -> Iterator[tuple[list[Any], list[list[Any]]]]:
    """Per seed an episode of `clusters` steps after the reset (policy None: neutral
    actions): its cluster states, the reset one first, and per cluster the records of its
    ticks (raises RuntimeError when the SITL recorded another number of ticks)."""
    from rat_hil.sim.env import make_state

    n_step = robot.info.n_step
    for seed in seeds:
        sitl.take()
        cs = robot.reset(seed=seed)
        action = np.zeros(8, np.float32)
        if policy is not None:
            policy.reset()
        states = [cs]
        for _ in range(clusters):
            if policy is not None:
                action = np.asarray(policy.act(make_state(action, 0.0, cs)), np.float32)
            cs = robot.step(action)
            states.append(cs)
        ticks = sitl.take()
        if len(ticks) != n_step * (clusters + 1):
            raise RuntimeError(f"{len(ticks)} cluster ticks for {clusters + 1} clusters")
        yield states, [ticks[k * n_step : (k + 1) * n_step] for k in range(clusters + 1)]
