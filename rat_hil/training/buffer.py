"""The rollout buffer of Algorithm 1: N_B transitions, one update, then reset."""

from __future__ import annotations

import numpy as np


class RolloutBuffer:
    def __init__(self, rollout_len: int, n_envs: int, n_obs: int, n_act: int) -> None:
        self.T, self.n = rollout_len, n_envs
        self.obs = np.zeros((rollout_len, n_envs, n_obs), np.float32)  # normalised obs
        self.act = np.zeros((rollout_len, n_envs, n_act), np.float32)  # unclipped sample
        self.logp = np.zeros((rollout_len, n_envs), np.float32)
        self.rew = np.zeros((rollout_len, n_envs), np.float32)
        self.done = np.zeros((rollout_len, n_envs), np.float32)  # episode ended at this step
        self.val = np.zeros((rollout_len, n_envs), np.float32)
        self.adv = np.zeros((rollout_len, n_envs), np.float32)
        self.ret = np.zeros((rollout_len, n_envs), np.float32)
        self.t = 0

    @property
    def full(self) -> bool:
        return self.t >= self.T

    def reset(self) -> None:
        self.t = 0

    def add(
        self,
        obs: np.ndarray,
        act: np.ndarray,
        logp: np.ndarray,
        rew: np.ndarray,
        done: np.ndarray,
        val: np.ndarray,
    ) -> None:
        t = self.t
        self.obs[t], self.act[t], self.logp[t] = obs, act, logp
        self.rew[t], self.done[t], self.val[t] = rew, done, val
        self.t += 1

    def compute_gae(self, last_val: np.ndarray, gamma: float, lam: float) -> None:
        """Generalised advantage estimation; `done` cuts the bootstrap at episode ends.

        Truncated episodes have their bootstrap value already folded into `rew`.
        """
        gae = np.zeros(self.n, np.float32)
        for t in reversed(range(self.T)):
            next_val = last_val if t == self.T - 1 else self.val[t + 1]
            nonterminal = 1.0 - self.done[t]
            delta = self.rew[t] + gamma * next_val * nonterminal - self.val[t]
            gae = delta + gamma * lam * nonterminal * gae
            self.adv[t] = gae
        self.ret[:] = self.adv + self.val

    def flat(self) -> dict[str, np.ndarray]:
        n = self.T * self.n
        return {
            "obs": self.obs.reshape(n, -1),
            "act": self.act.reshape(n, -1),
            "logp": self.logp.reshape(n),
            "adv": self.adv.reshape(n),
            "ret": self.ret.reshape(n),
            "val": self.val.reshape(n),
        }
