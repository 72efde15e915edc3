"""Batched env stepping: many envs in this process, their physics on several threads.

BatchRunner is VecRunner's drop-in (same reset / step / episodes / close and the same
per-env seeds), for `rat-hil train --threads N`. Each env is an ordinary RatEnv from the
same factory, and the transitions are the single env's bit for bit (tests/test_batch.py).
Plain twin envs step as one computation (rat_hil.sim.batched.BatchedEnvs): the servo set
points, the IMU model, the time clusters, the reward and the state vectorised over all the
envs, the C estimator of all of them in one ctypes call, on the calling thread; each env's
physics one `mujoco.rollout` call (Twin.run_block, in C without the GIL), env i on thread
i % N (one thread per core, each with its own rollout object). One batch of all envs rather
than one per thread: numpy's cost is mostly per call, not per env, so the Python of one
batch of 16 costs little more than that of one of 8, and two Python threads would take
turns at the GIL anyway. Resets (and the envs the vectorised step cannot take, e.g. a robot
with its own commanded angles, then stepped env by env, each thread its envs) run the single
env's code. No processes, no pipes: observations and actions stay numpy arrays of this
process. Policy inference is batched by the learner (one forward pass for all envs per
step).

Threads rather than worker processes (VecRunner's n_workers): measured on this 2-core
machine in rat_hil.bench.train_speed (docs/results/train_speed.md).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import numpy as np
from mujoco import rollout

from rat_hil.sim.batched import BatchedEnvs, batchable
from rat_hil.training.vec import EnvFn, StepResult, _Slot


class _Pool:
    """`n` persistent threads; run(fn) calls fn(i) on thread i for every i and waits."""

    def __init__(self, n: int) -> None:
        self.n = n
        self._fn: Callable[[int], Any] | None = None
        self._out: list[Any] = [None] * n
        self._err: list[BaseException | None] = [None] * n
        self._go = threading.Barrier(n + 1)
        self._done = threading.Barrier(n + 1)
        self._stop = False
        self._threads = [
            threading.Thread(target=self._loop, args=(i,), daemon=True, name=f"rat-batch-{i}")
            for i in range(n)
        ]
        for t in self._threads:
            t.start()

    def _loop(self, i: int) -> None:
        while True:
            self._go.wait()
            if self._stop:
                return
            try:
                assert self._fn is not None
                self._out[i] = self._fn(i)
            except BaseException as exc:  # handed to the caller of run()
                self._err[i] = exc
            self._done.wait()

    def run(self, fn: Callable[[int], Any]) -> list[Any]:
        self._fn = fn
        self._err = [None] * self.n
        self._go.wait()
        self._done.wait()
        for exc in self._err:
            if exc is not None:
                raise exc
        return list(self._out)

    def close(self) -> None:
        if not self._stop:
            self._stop = True
            self._go.wait()
            for t in self._threads:
                t.join(timeout=5)


class BatchRunner:
    """Steps n_envs envs of this process on `threads` threads (VecRunner's interface)."""

    def __init__(
        self,
        env_fn: EnvFn,
        n_envs: int,
        threads: int,
        run_seed: int,
        episodes: list[int] | None = None,
    ) -> None:
        if threads < 1:
            raise ValueError(f"threads must be at least 1, got {threads}")
        self.n_envs, self.threads = n_envs, min(threads, n_envs)
        episodes = episodes or [0] * n_envs
        self._slots = [_Slot(env_fn, run_seed, i, episodes[i]) for i in range(n_envs)]
        # env i on thread i % threads, each thread with its own rollout object (nthread 0:
        # the physics on that thread; a reset's cluster runs on the caller's with it, the
        # threads idle then); one thread needs no pool
        self._groups = [list(range(t, n_envs, self.threads)) for t in range(self.threads)]
        self._runners = [rollout.Rollout(nthread=0) for _ in range(self.threads)]
        for t, group in enumerate(self._groups):
            for i in group:
                robot = getattr(self._slots[i].env.unwrapped, "robot", None)
                if robot is not None and hasattr(robot, "rollout_runner"):
                    robot.rollout_runner = self._runners[t]
        # a group of plain twin envs steps as one vectorised computation (rat_hil.sim.
        # batched); any other group env by env
        # plain twin envs step as one vectorised computation (rat_hil.sim.batched), its
        # physics on the threads; any others env by env, each thread its group
        envs = [s.env for s in self._slots]
        self._batch = BatchedEnvs(envs) if batchable(envs) else None
        self._pool = _Pool(self.threads) if self.threads > 1 else None

    def _each(self, fn: Callable[[_Slot, int], Any]) -> list[Any]:
        """fn(slot, env index) for every env, in env order, the groups on their threads."""
        out: list[Any] = [None] * self.n_envs

        def group(t: int) -> None:
            for i in self._groups[t]:
                out[i] = fn(self._slots[i], i)

        if self._pool is None:
            group(0)
        else:
            self._pool.run(group)
        return out

    def reset(self) -> np.ndarray:
        return np.stack(self._each(lambda s, _: s.reset()))

    def step(self, actions: np.ndarray) -> list[StepResult]:
        batch = self._batch
        if batch is None:
            return self._each(lambda s, i: s.step(actions[i]))
        batch.begin(actions)

        def physics(t: int) -> None:  # one rollout call per env, without the GIL
            runner = self._runners[t]
            for i in self._groups[t]:
                batch.run(i, runner)

        if self._pool is None:
            physics(0)
        else:
            self._pool.run(physics)
        return [s.finish(*r) for s, r in zip(self._slots, batch.end(), strict=True)]

    def episodes(self) -> list[int]:
        return [s.episode for s in self._slots]

    def envs(self) -> list[Any]:
        """The envs, in index order (the train_speed benchmark records their twins)."""
        return [s.env for s in self._slots]

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None
        for s in self._slots:
            s.env.close()
        self._slots = []
        for r in self._runners:
            r.close()
        self._runners = []
