"""The paper's SB3 baselines (A2C, PPO, SAC at N_step = 1) on the twin: train, resume, export.

Shared by the Fig. 8 comparison runner (rat_hil.bench.baselines) and `rat-hil sweep`
(rat_hil.sweep): one training loop, one curve format. Library defaults (`MlpPolicy`), the
paper's reward; progress is counted in ticks (= SB3 timesteps at N_step = 1).

Resume: training runs in chunks of `checkpoint_ticks`; after each chunk the model (and SAC's
replay buffer) and the curve so far are saved, and a second call with the same directory
continues from there. Like the time-cluster learner's resume it restarts the episode that was
in flight, so it is deterministic but not bit-identical to an uninterrupted run.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from rat_hil.core.config import DEFAULT_EPISODE_TICKS, DEFAULT_N_STEP
from rat_hil.core.config import DEFAULT_TICK_HZ as TICK_HZ

#: method name -> stable-baselines3 class name
ALGORITHMS = {"ppo": "PPO", "a2c": "A2C", "sac": "SAC"}
#: rows of an SB3 curve: one per window of this many simulated seconds, the simulated time of
#: one 2048-transition update of the time-cluster learner (2048 clusters x N_step ticks)
WINDOW_S = 2048 * DEFAULT_N_STEP / TICK_HZ
#: a multiple of PPO's default rollout (2048 steps) so a chunk never overshoots the budget
CHECKPOINT_TICKS = 10 * 2048
MODEL = "model.zip"
STATE = "sb3_state.json"
REPLAY = "replay_buffer.pkl"
#: the raw state is passed through unnormalised (SB3 MlpPolicy does not normalise); the
#: exported graph's clip must therefore never bite
IDENTITY_OBS_CLIP = 1e6

#: Called with the ticks done so far.
ProgressHook = Callable[[int], None]


def _algorithm(method: str) -> Any:
    import stable_baselines3

    if method not in ALGORITHMS:
        raise ValueError(f"unknown SB3 method {method!r}; choose from {sorted(ALGORITHMS)}")
    return getattr(stable_baselines3, ALGORITHMS[method])


class EpisodeLog:
    """SB3 callback body: finished episodes, summarised per window of simulated time."""

    def __init__(
        self, n_step: int = 1, wall_offset: float = 0.0, window_s: float = WINDOW_S
    ) -> None:
        self.n_step = n_step
        self.rows: list[dict[str, float]] = []
        self._ret = 0.0
        self._eps: list[tuple[float, float]] = []
        self.window_s = window_s
        self._next = window_s
        self.wall_offset = wall_offset
        self.t0 = time.perf_counter()

    def wall_s(self) -> float:
        return self.wall_offset + time.perf_counter() - self.t0

    def on_step(self, num_timesteps: int, reward: float, done: bool, info: dict) -> bool:
        """Returns True when a window closed (a new curve row)."""
        self._ret += reward
        if done:
            sim = float(info.get("sim_time_s", 0.0))
            v = 100.0 * float(info.get("forward_distance_m", 0.0)) / sim if sim > 0 else 0.0
            self._eps.append((self._ret, v))
            self._ret = 0.0
        ticks = num_timesteps * self.n_step
        sim_total = ticks / TICK_HZ
        if sim_total < self._next - 1e-9:  # windows are float sums of window_s
            return False
        self._next += self.window_s
        eps, self._eps = self._eps, []
        self.rows.append(
            {
                "ticks": ticks,
                "clusters": num_timesteps,
                "sim_time_s": sim_total,
                "wall_s": self.wall_s(),
                "episodes": len(eps),
                # The paper's convention: an N_step = 1 episode has 5x the steps, so its
                # reward is divided by 5 to compare with a cluster episode.
                "ep_reward": float(np.mean([e[0] for e in eps])) / 5 if eps else math.nan,
                "ep_forward_velocity_cm_s": float(np.mean([e[1] for e in eps]))
                if eps
                else math.nan,
            }
        )
        return True

    def state(self) -> dict[str, Any]:
        return {
            "rows": self.rows,
            "next": self._next,
            "wall_s": self.wall_s(),
            "window_s": self.window_s,
        }

    @classmethod
    def from_state(cls, d: dict[str, Any], n_step: int = 1) -> EpisodeLog:
        log = cls(n_step, wall_offset=float(d["wall_s"]), window_s=float(d["window_s"]))
        log.rows, log._next = list(d["rows"]), float(d["next"])
        return log


def train_sb3(
    method: str,
    out: str | Path,
    *,
    terrain: str = "plane",
    seed: int = 0,
    ticks: int,
    episode_ticks: int = DEFAULT_EPISODE_TICKS,
    checkpoint_ticks: int = CHECKPOINT_TICKS,
    window_s: float = WINDOW_S,
    on_progress: ProgressHook | None = None,
) -> dict[str, Any]:
    """Train (or resume) one SB3 baseline in `out`; returns its curve rows, wall time, model.

    One curve row per `window_s` simulated seconds (default: one update of the time-cluster
    learner, so both curves have the same x spacing).
    """
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    from rat_hil.sim.env import RatEnv

    torch.set_num_threads(1)  # small MLPs: threads only add overhead on a shared machine
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    algo = _algorithm(method)
    env = RatEnv(terrain, n_step=1, episode_ticks=episode_ticks)
    state_file, model_file = out / STATE, out / MODEL
    if state_file.is_file() and model_file.is_file():
        saved = json.loads(state_file.read_text())
        wanted = {
            "method": method,
            "terrain": terrain,
            "seed": seed,
            "episode_ticks": episode_ticks,
        }
        if saved["settings"] != wanted:
            env.close()
            raise ValueError(
                f"{out} holds an SB3 run with other settings ({saved['settings']}, "
                f"requested {wanted}); use another directory"
            )
        model = algo.load(model_file, env=env, device="cpu")
        if (out / REPLAY).is_file() and hasattr(model, "load_replay_buffer"):
            model.load_replay_buffer(out / REPLAY)
        log = EpisodeLog.from_state(saved["log"])
    else:
        model = algo("MlpPolicy", env, seed=seed, device="cpu", verbose=0)
        log = EpisodeLog(window_s=window_s)

    class Callback(BaseCallback):
        def _on_step(self) -> bool:
            loc = self.locals
            closed = log.on_step(
                self.num_timesteps, float(loc["rewards"][0]), bool(loc["dones"][0]), loc["infos"][0]
            )
            if closed and on_progress is not None:
                on_progress(self.num_timesteps)
            return True

    try:
        while model.num_timesteps < ticks:
            chunk = min(checkpoint_ticks, ticks - model.num_timesteps)
            model.learn(total_timesteps=chunk, callback=Callback(), reset_num_timesteps=False)
            _save(model, out, log, method, terrain, seed, episode_ticks)
    finally:
        env.close()
    if on_progress is not None:
        on_progress(model.num_timesteps)
    return {
        "rows": log.rows,
        "wall_s": log.wall_s(),
        "policy": str(model_file),
        "ticks": int(model.num_timesteps),
        "model": model,
    }


def _save(
    model: Any, out: Path, log: EpisodeLog, method: str, terrain: str, seed: int, episode_ticks: int
) -> None:
    """Model, replay buffer, then the state file: the state file names a consistent set."""
    tmp = out / "model.tmp.zip"
    model.save(tmp)
    tmp.replace(out / MODEL)
    if hasattr(model, "save_replay_buffer"):
        tmp_rb = out / "replay_buffer.tmp.pkl"
        model.save_replay_buffer(tmp_rb)
        tmp_rb.replace(out / REPLAY)
    settings = {"method": method, "terrain": terrain, "seed": seed, "episode_ticks": episode_ticks}
    state = {"settings": settings, "ticks": int(model.num_timesteps), "log": log.state()}
    tmp_state = out / "sb3_state.tmp.json"
    tmp_state.write_text(json.dumps(state))
    tmp_state.replace(out / STATE)


def deterministic_net(model: Any) -> Any:
    """The torch module mapping a raw state to SB3's deterministic action (before clipping)."""
    from torch import nn

    policy = model.policy
    if hasattr(policy, "actor"):  # SAC: squashed Gaussian; the mean goes through tanh
        return nn.Sequential(policy.actor.latent_pi, policy.actor.mu, nn.Tanh())
    # PPO / A2C MlpPolicy: flatten (a no-op for a flat state), policy MLP, action head
    return nn.Sequential(policy.mlp_extractor.policy_net, policy.action_net)


def export_sb3_onnx(
    model: Any,
    path: str | Path,
    *,
    seed: int,
    command: str,
    evaluation: dict[str, Any] | None = None,
    metadata: dict[str, str] | None = None,
) -> Path:
    """An SB3 policy as an ONNX file with the same contract as the learner's (N_step = 1)."""
    from rat_hil.core.config import STATE_SIZE
    from rat_hil.training.normalizer import RunningMeanStd
    from rat_hil.training.to_onnx import export_policy

    identity = RunningMeanStd((STATE_SIZE,))
    identity.set_mean_std(np.zeros(STATE_SIZE), np.ones(STATE_SIZE), identity.count)  # none
    meta = {"training_command": command, "seed": str(seed), **(metadata or {})}
    if evaluation is not None:
        meta["evaluation"] = json.dumps(evaluation)
    return export_policy(
        SimpleNamespace(mu=deterministic_net(model).eval()),
        identity,
        path,
        n_step=1,
        obs_mode="mean",
        tick_hz=TICK_HZ,
        obs_clip=IDENTITY_OBS_CLIP,
        metadata=meta,
    )


class Sb3Controller:
    """A saved SB3 model as a rat_hil controller (deterministic action, clipped)."""

    def __init__(self, path: str, method: str) -> None:
        self.model = _algorithm(method).load(path, device="cpu")
        self.name = path

    def reset(self) -> None:
        pass

    def act(self, state: np.ndarray) -> np.ndarray:
        action, _ = self.model.predict(state, deterministic=True)
        return np.clip(np.asarray(action, np.float64), -1.0, 1.0)
