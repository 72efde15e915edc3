"""Gaussian policy of eq. 2: an MLP gives the mean, a separate state-independent parameter
the log standard deviation; a separate MLP is the critic."""

from __future__ import annotations

import math

import torch
from torch import nn


def _mlp(n_in: int, hidden: int, n_out: int, out_gain: float) -> nn.Sequential:
    net = nn.Sequential(
        nn.Linear(n_in, hidden),
        nn.Tanh(),
        nn.Linear(hidden, hidden),
        nn.Tanh(),
        nn.Linear(hidden, n_out),
    )
    # Orthogonal init as in common PPO practice; a small output gain starts the mean near 0.
    for i, layer in enumerate(m for m in net if isinstance(m, nn.Linear)):
        nn.init.orthogonal_(layer.weight, out_gain if i == 2 else math.sqrt(2))
        nn.init.zeros_(layer.bias)
    return net


class ActorCritic(nn.Module):
    def __init__(self, n_obs: int, n_act: int, hidden: int = 64, log_std_init: float = -0.5):
        super().__init__()
        self.mu = _mlp(n_obs, hidden, n_act, 0.01)
        self.log_std = nn.Parameter(torch.full((n_act,), float(log_std_init)))
        self.value = _mlp(n_obs, hidden, 1, 1.0)

    def dist(self, obs: torch.Tensor) -> torch.distributions.Normal:
        return torch.distributions.Normal(self.mu(obs), self.log_std.exp().expand(obs.shape[0], -1))

    def act(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sample a ~ pi(.|s) = mu(s) + sigma * eps (Algorithm 1, line 3)."""
        d = self.dist(obs)
        a = d.sample()
        return a, d.log_prob(a).sum(-1), self.value(obs).squeeze(-1)

    def evaluate(
        self, obs: torch.Tensor, act: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        d = self.dist(obs)
        return d.log_prob(act).sum(-1), d.entropy().sum(-1), self.value(obs).squeeze(-1)
