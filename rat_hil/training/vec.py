"""Vectorised env runner: n_envs envs, stepped in-process or spread over worker processes.

Own workers rather than gymnasium's AsyncVectorEnv: each worker returns only what the
learner needs (obs, reward, done flags, the final obs of an episode and a small episode
record), which keeps the pipe traffic to a few hundred bytes per step.

Every episode is reset with a seed derived from (run seed, env index, episode index), so a
run's data depends on n_envs and the seed but not on n_workers, and a resumed run restarts
its in-flight episodes with fresh, still deterministic seeds.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

import gymnasium as gym
import numpy as np

EnvFn = Callable[[], gym.Env]


def episode_seed(run_seed: int, env_index: int, episode: int) -> int:
    return int(np.random.SeedSequence([run_seed, env_index, episode]).generate_state(1)[0])


@dataclass
class EpisodeRecord:
    env_index: int
    episode: int
    reward: float
    clusters: int
    sim_time_s: float
    forward_distance_m: float
    termination: str

    @property
    def forward_velocity_cm_s(self) -> float:
        return 100.0 * self.forward_distance_m / self.sim_time_s if self.sim_time_s > 0 else 0.0


StepResult = tuple[np.ndarray, float, bool, bool, "np.ndarray | None", "EpisodeRecord | None"]


class _Slot:
    """One env with auto-reset and episode bookkeeping."""

    def __init__(self, env_fn: EnvFn, run_seed: int, index: int, episode: int) -> None:
        self.env = env_fn()
        self.run_seed, self.index, self.episode = run_seed, index, episode
        self.ret, self.len = 0.0, 0

    def reset(self) -> np.ndarray:
        obs, _ = self.env.reset(seed=episode_seed(self.run_seed, self.index, self.episode))
        self.ret, self.len = 0.0, 0
        return np.asarray(obs, np.float32)

    def step(self, action: np.ndarray) -> StepResult:
        return self.finish(*self.env.step(action))

    def finish(
        self, obs: np.ndarray, rew: float, term: bool, trunc: bool, info: dict[str, Any] | None
    ) -> StepResult:
        """The bookkeeping of one env step (its return, the episode record, the auto-reset);
        `info` is read only at an episode's end."""
        self.ret += float(rew)
        self.len += 1
        final, record = None, None
        if term or trunc:
            assert info is not None
            final = np.asarray(obs, np.float32)
            record = EpisodeRecord(
                self.index,
                self.episode,
                self.ret,
                self.len,
                float(info.get("sim_time_s", 0.0)),
                float(info.get("forward_distance_m", float("nan"))),
                str(info.get("termination", "")),
            )
            self.episode += 1
            obs = self.reset()
        return np.asarray(obs, np.float32), float(rew), bool(term), bool(trunc), final, record


def _worker(
    conn: Connection, env_fn: EnvFn, run_seed: int, indices: list[int], episodes: list[int]
) -> None:
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    slots = [_Slot(env_fn, run_seed, i, e) for i, e in zip(indices, episodes, strict=True)]
    try:
        while True:
            cmd, payload = conn.recv()
            if cmd == "step":
                conn.send([s.step(a) for s, a in zip(slots, payload, strict=True)])
            elif cmd == "reset":
                conn.send([s.reset() for s in slots])
            elif cmd == "episodes":
                conn.send([s.episode for s in slots])
            elif cmd == "close":
                break
    except (EOFError, KeyboardInterrupt):
        pass
    finally:
        for s in slots:
            s.env.close()
        conn.close()


class VecRunner:
    """Steps n_envs envs; n_workers = 1 runs them in this process, otherwise in workers."""

    def __init__(
        self,
        env_fn: EnvFn,
        n_envs: int,
        n_workers: int,
        run_seed: int,
        episodes: list[int] | None = None,
    ) -> None:
        self.n_envs, self.n_workers = n_envs, n_workers
        episodes = episodes or [0] * n_envs
        self._slots: list[_Slot] = []
        self._procs: list[Any] = []
        self._conns: list[Connection] = []
        self._groups: list[list[int]] = []
        if n_workers == 1:
            self._slots = [_Slot(env_fn, run_seed, i, episodes[i]) for i in range(n_envs)]
            return
        ctx = mp.get_context("spawn")  # fork after torch has started threads is unsafe
        self._groups = [list(range(w, n_envs, n_workers)) for w in range(n_workers)]
        for group in self._groups:
            parent, child = ctx.Pipe()
            proc = ctx.Process(
                target=_worker,
                args=(child, env_fn, run_seed, group, [episodes[i] for i in group]),
                daemon=True,
            )
            proc.start()
            child.close()
            self._procs.append(proc)
            self._conns.append(parent)

    def reset(self) -> np.ndarray:
        if self._slots:
            return np.stack([s.reset() for s in self._slots])
        for c in self._conns:
            c.send(("reset", None))
        return self._gather([c.recv() for c in self._conns])

    def step(self, actions: np.ndarray) -> list[StepResult]:
        if self._slots:
            return [s.step(a) for s, a in zip(self._slots, actions, strict=True)]
        for c, group in zip(self._conns, self._groups, strict=True):
            c.send(("step", [actions[i] for i in group]))
        out: list[Any] = [None] * self.n_envs
        for c, group in zip(self._conns, self._groups, strict=True):
            for i, r in zip(group, c.recv(), strict=True):
                out[i] = r
        return out

    def episodes(self) -> list[int]:
        """Next episode index of every env (stored in checkpoints)."""
        if self._slots:
            return [s.episode for s in self._slots]
        for c in self._conns:
            c.send(("episodes", None))
        out = [0] * self.n_envs
        for group, c in zip(self._groups, self._conns, strict=True):
            for i, e in zip(group, c.recv(), strict=True):
                out[i] = e
        return out

    def envs(self) -> list[Any]:
        """The envs, in index order, when they run in this process (n_workers 1), else []."""
        return [s.env for s in self._slots]

    def _gather(self, parts: list[list[np.ndarray]]) -> np.ndarray:
        out: list[Any] = [None] * self.n_envs
        for group, part in zip(self._groups, parts, strict=True):
            for i, x in zip(group, part, strict=True):
                out[i] = x
        return np.stack(out)

    def close(self) -> None:
        for s in self._slots:
            s.env.close()
        self._slots = []
        for c in self._conns:
            with contextlib.suppress(BrokenPipeError, OSError):
                c.send(("close", None))
        for p in self._procs:
            p.join(timeout=5)
            if p.is_alive():
                p.terminate()
        self._procs, self._conns = [], []
