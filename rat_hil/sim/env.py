"""The gymnasium env "rat_hil/Rat-v0": ClusterEpisode (rat_hil.robot.episode) with gymnasium's API.

The same class runs on any Robot (the twin or the firmware over a link), so training,
evaluation and deployment share one observation layout. Importing this module registers the
env id; deploy uses ClusterEpisode directly and never imports gymnasium.
"""

from __future__ import annotations

from typing import Any, Unpack

import gymnasium as gym
import numpy as np

from rat_hil.core.config import ENV_ID, N_SERVOS, STATE_SIZE
from rat_hil.core.history import HistoryRing
from rat_hil.core.state import OBS_LAYOUT, make_state, truth_view
from rat_hil.robot.episode import ClusterEpisode, EpisodeOptions

__all__ = ["ENV_ID", "OBS_LAYOUT", "RatEnv", "make_state", "register", "truth_view"]


class RatEnv(ClusterEpisode, gym.Env):
    """One RL step = one time cluster of `n_step` ticks holding one action (ClusterEpisode)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        terrain: str = "plane",
        *,
        render_mode: str | None = None,
        history: int = 0,
        privileged: bool = False,
        **episode: Unpack[EpisodeOptions],
    ) -> None:
        """`episode`: ClusterEpisode's options (n_step, obs_mode, robot, ...), its defaults.
        `history`: K > 0 appends the ring of the last K cluster states (rat_hil.core.history,
        newest first, filled with the first state at reset) to every observation: (K + 1)
        x 23 numbers, s_t first. The ring holds the states as returned, so the history is
        the one OnnxPolicy and the contract's `history` describe. `privileged`: the twin's
        truth follows (rat_hil.sim.privileged: a teacher's observation, never a
        deployable policy's)."""
        ClusterEpisode.__init__(self, terrain, **episode)
        self.render_mode = render_mode
        self.history = HistoryRing(history) if history else None
        self.privileged = privileged
        n_obs = STATE_SIZE * (1 + history)
        if privileged:
            from rat_hil.sim.privileged import N_PRIVILEGED

            n_obs += N_PRIVILEGED
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (n_obs,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (N_SERVOS,), np.float32)
        self._renderer: Any = None

    def _episode_rng(self, seed: int | None) -> np.random.Generator:
        gym.Env.reset(self, seed=seed)  # gymnasium owns np_random for a gym env
        return self.np_random

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = ClusterEpisode.reset(self, seed=seed, options=options)
        if self.history is None and not self.privileged:
            return obs, info
        if self.history is not None:
            self.history.reset()
        return self._extended(obs), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, rew, term, trunc, info = ClusterEpisode.step(self, action)
        if self.history is None and not self.privileged:
            return obs, rew, term, trunc, info
        return self._extended(obs), rew, term, trunc, info

    def _extended(self, state: np.ndarray) -> np.ndarray:
        """(s_t, s_{t-1}, ..., s_{t-K}[, privileged]); then s_t joins the ring."""
        parts = [state]
        if self.history is not None:
            parts.append(self.history.view(state))
            self.history.push(state)
        if self.privileged:
            from rat_hil.sim.privileged import privileged_features

            parts.append(privileged_features(self))
        return np.concatenate(parts)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        twin = getattr(self.robot, "twin", None)
        if twin is None:
            raise RuntimeError("rendering needs a simulated robot (backend sim)")
        if self._renderer is None:
            from rat_hil.sim.render import TwinRenderer

            self._renderer = TwinRenderer(twin)
        return self._renderer.frame()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        ClusterEpisode.close(self)


def register() -> None:
    """Register ENV_ID with gymnasium (idempotent)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="rat_hil.sim.env:RatEnv")


register()
