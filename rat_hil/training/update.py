"""The PPO update of Algorithm 1 (Trainer._learn) with less work per minibatch, the same numbers.

A minibatch of 64 on this tiny MLP is a few microseconds of arithmetic and a millisecond of
per-operation overhead (Python, the dispatcher, autograd bookkeeping), so the update is cut
in operations, never in maths; tests/test_update.py holds it bit for bit to the update as
first written (torch.optim.Adam, torch.distributions.Normal, clip_grad_norm_, one index per
minibatch):
- the parameters and their gradients are views of two flat buffers (each view 64-byte
  aligned, as a tensor of its own would be), so Adam is seven element-wise operations on one
  buffer instead of seven per parameter (FlatAdam: the same operations in the same order as
  torch's single-tensor Adam, element by element), the gradient clip one multiply, and the
  gradients are zeroed by one fill;
- the Gaussian's log-probability and the MLPs are the same ATen operations as
  torch.distributions.Normal and nn.Sequential, called without their Python wrappers and
  argument validation; with ent_coef 0 the entropy (a statistic then, not a loss term) is
  computed without gradient: its branch only ever added -0.0 to the gradient;
- each epoch's permutation gathers the buffer once (minibatches are slices of it when they
  stay 64-byte aligned), and the statistics are read once per update instead of five
  `.item()` calls per minibatch (the same float32 values, summed in the same order).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np
import torch
from torch.nn import functional as F

from rat_hil.training.model import ActorCritic

#: a flat buffer's views start at multiples of this many floats: 64 bytes, the alignment of
#: torch's CPU allocator, so that a kernel sees a parameter's memory as it would on its own
ALIGN = 16
_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))  # Normal.log_prob's constant
_ENTROPY_CONST = 0.5 + 0.5 * math.log(2 * math.pi)  # Normal.entropy's


class FlatParams:
    """Parameters (and their .grad) re-seated as aligned views of one data and one gradient
    buffer: values unchanged, so the model computes what it did; load_state_dict, in-place
    edits and autograd's in-place gradient accumulation keep them views."""

    def __init__(self, params: Iterable[torch.nn.Parameter]) -> None:
        self.params = list(params)
        offsets, total = [], 0
        for p in self.params:
            offsets.append(total)
            total += -(-p.numel() // ALIGN) * ALIGN
        self.data = torch.zeros(total, dtype=torch.float32)
        self.grad = torch.zeros(total, dtype=torch.float32)
        self.slices = [slice(o, o + p.numel()) for o, p in zip(offsets, self.params, strict=True)]
        with torch.no_grad():
            for p, s in zip(self.params, self.slices, strict=True):
                self.data[s].copy_(p.detach().reshape(-1))
                p.data = self.data[s].view_as(p)
                p.grad = self.grad[s].view_as(p)
        self.grads = [p.grad for p in self.params]

    def views(self, buffer: torch.Tensor) -> list[torch.Tensor]:
        """`buffer` (this layout) as one view per parameter, in its shape."""
        return [buffer[s].view_as(p) for p, s in zip(self.params, self.slices, strict=True)]

    def zero_grad(self) -> None:
        self.grad.zero_()

    def check(self) -> None:
        """Every parameter and gradient is still its view (nothing re-bound them)."""
        for p, g in zip(self.params, self.grads, strict=True):
            if p.grad is not g or p.data_ptr() < self.data.data_ptr():
                raise RuntimeError("a parameter or its gradient left the flat buffers")


class FlatAdam(torch.optim.Adam):
    """torch.optim.Adam (its state_dict, its checkpoints) stepping on FlatParams' buffers:
    the single-tensor Adam's operations (lerp_, mul_, addcmul_, sqrt, /, add_, addcdiv_) on
    all parameters at once. Element-wise, so every element gets what it got alone: bit for bit
    (tests/test_update.py). Only what the learner uses: no weight decay, amsgrad, maximize."""

    def __init__(self, flat: FlatParams, lr: float, eps: float) -> None:
        super().__init__(flat.params, lr=lr, eps=eps, foreach=False)
        self.flat = flat
        self._flatten_state()

    def _flatten_state(self) -> None:
        """Adam's per-parameter state as views of flat buffers (initialised as Adam's own
        first step would: zeros), whatever it held (a loaded checkpoint's tensors)."""
        flat = self.flat
        self.exp_avg = torch.zeros_like(flat.data)
        self.exp_avg_sq = torch.zeros_like(flat.data)
        self.steps = torch.zeros(len(flat.params), dtype=torch.float32)
        avgs, sqs = flat.views(self.exp_avg), flat.views(self.exp_avg_sq)
        for i, p in enumerate(flat.params):
            st = self.state[p]
            with torch.no_grad():
                if st:
                    avgs[i].copy_(st["exp_avg"])
                    sqs[i].copy_(st["exp_avg_sq"])
                    self.steps[i] = st["step"]
            st["step"], st["exp_avg"], st["exp_avg_sq"] = self.steps[i], avgs[i], sqs[i]
        if len(set(self.steps.tolist())) > 1:
            raise ValueError("FlatAdam: the parameters' step counts differ")

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        super().load_state_dict(state_dict)
        self._flatten_state()

    def step(self, closure: Callable[[], float] | None = None) -> None:  # type: ignore[override]
        if closure is not None:
            raise ValueError("FlatAdam takes no closure")
        self.flat_step()

    @torch.no_grad()
    def flat_step(self) -> None:
        """step() without torch.optim's profiling and hook wrapper (ppo_update calls it)."""
        (group,) = self.param_groups
        lr, (beta1, beta2), eps = group["lr"], group["betas"], group["eps"]
        if group["weight_decay"] or group["amsgrad"] or group["maximize"]:
            raise ValueError("FlatAdam: weight decay, amsgrad and maximize are not supported")
        self.steps += 1
        step = float(self.steps[0])  # _single_tensor_adam's _get_value(step_t)
        g = self.flat.grad
        self.exp_avg.lerp_(g, 1 - beta1)
        self.exp_avg_sq.mul_(beta2).addcmul_(g, g, value=1 - beta2)
        bias_correction1 = 1 - beta1**step
        bias_correction2 = 1 - beta2**step
        step_size = lr / bias_correction1
        bias_correction2_sqrt = bias_correction2**0.5
        denom = (self.exp_avg_sq.sqrt() / bias_correction2_sqrt).add_(eps)
        self.flat.data.addcdiv_(self.exp_avg, denom, value=-step_size)


def clip_grad_norm(flat: FlatParams, max_norm: float) -> None:
    """torch.nn.utils.clip_grad_norm_ (its foreach path) on the flat gradients: the per-
    parameter norms, their norm, and one multiply of the whole buffer by the clamped factor
    (padding is zero and stays zero)."""
    norms = torch._foreach_norm(flat.grads, 2.0)
    total = torch.linalg.vector_norm(torch.stack(norms), 2.0)
    coef = torch.clamp(max_norm / (total + 1e-6), max=1.0)
    flat.grad.mul_(coef)


def _mlp(net: torch.nn.Sequential, x: torch.Tensor) -> torch.Tensor:
    """nn.Sequential(Linear, Tanh, Linear, Tanh, Linear).forward without the module calls."""
    l0, _, l1, _, l2 = net
    x = torch.tanh(F.linear(x, l0.weight, l0.bias))
    x = torch.tanh(F.linear(x, l1.weight, l1.bias))
    return F.linear(x, l2.weight, l2.bias)


class PolicyAct:
    """ActorCritic.act (a ~ Normal(mu(x), exp(log_std)), its log-probability, the value) for
    one collection's steps, without the distribution object: the same operations and the
    same draw from torch's generator (Normal.sample is torch.normal of the mean and the
    expanded scale), the scale's terms computed once (the policy is fixed while it collects:
    call again after an update)."""

    @torch.no_grad()
    def __init__(self, model: ActorCritic, n: int) -> None:
        self.model = model
        self.scale = model.log_std.exp().expand(n, -1)
        self.two_var = 2 * self.scale**2
        self.log_scale = self.scale.log()

    @torch.no_grad()
    def __call__(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        loc = _mlp(self.model.mu, x)
        a = torch.normal(loc, self.scale)
        logp = (-((a - loc) ** 2) / self.two_var - self.log_scale - _LOG_SQRT_2PI).sum(-1)
        return a, logp, _mlp(self.model.value, x).squeeze(-1)


def policy_act(model: ActorCritic, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """PolicyAct(model, len(x))(x): ActorCritic.act's numbers for one step."""
    return PolicyAct(model, x.shape[0])(x)


def ppo_update(
    model: ActorCritic,
    flat: FlatParams,
    opt: FlatAdam,
    cfg: Any,
    rng: np.random.Generator,
    arrays: dict[str, np.ndarray],
) -> dict[str, float]:
    """Trainer._learn's clipped-surrogate passes over one buffer (`arrays`: RolloutBuffer.
    flat()), with `rng` drawing each epoch's permutation as the epoch starts; returns the
    update's mean statistics."""
    flat.check()
    data = {k: torch.as_tensor(arrays[k]) for k in ("obs", "act", "logp", "adv", "ret")}
    n, mb = data["obs"].shape[0], cfg.minibatch
    stop = math.inf if cfg.target_kl is None else 1.5 * cfg.target_kl
    clip, vf_coef, ent_coef = cfg.clip, cfg.vf_coef, cfg.ent_coef
    lo, hi = 1 - clip, 1 + clip
    # a slice of an epoch's gathered rows is a 64-byte aligned view if every row block is
    aligned = all(mb * (t[0].numel() if t.dim() > 1 else 1) % ALIGN == 0 for t in data.values())
    # the KL and clip statistics of all minibatches at once, at the end (a mean over each
    # row of the stacked minibatches is the minibatch's mean: tests/test_update.py), unless
    # the KL stop needs each as it comes, or minibatches differ in size
    deferred = stop == math.inf and n % mb == 0
    log_std = model.log_std
    kls, cfs, pls, vls, ents, ratios, log_ratios = [], [], [], [], [], [], []
    count, done = 0, False
    for _ in range(cfg.epochs):
        perm = torch.as_tensor(rng.permutation(n))
        if aligned:  # the epoch's rows gathered once, its minibatches views of them
            batches = zip(*(v[perm].split(mb) for v in data.values()), strict=True)
        else:
            batches = (tuple(v[perm[i : i + mb]] for v in data.values()) for i in range(0, n, mb))
        for obs, act, old_logp, adv, ret in batches:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
            # ActorCritic.evaluate: Normal(mu(obs), exp(log_std)).log_prob(act).sum(-1), ...
            loc = _mlp(model.mu, obs)
            scale = log_std.exp().expand(obs.shape[0], -1)
            var = scale**2
            logp = (-((act - loc) ** 2) / (2 * var) - scale.log() - _LOG_SQRT_2PI).sum(-1)
            if ent_coef:
                entropy = (_ENTROPY_CONST + torch.log(scale)).sum(-1)
            else:
                with torch.no_grad():
                    entropy = (_ENTROPY_CONST + torch.log(scale)).sum(-1)
            value = _mlp(model.value, obs).squeeze(-1)
            log_ratio = logp - old_logp
            ratio = torch.exp(log_ratio)
            if not deferred:
                with torch.no_grad():
                    mb_kl = ((ratio - 1) - log_ratio).mean()
                if float(mb_kl) > stop and count:
                    done = True  # this minibatch's step would go too far
                    break
            surr = torch.min(ratio * adv, ratio.clamp(lo, hi) * adv)
            policy_loss = -surr.mean()
            value_loss = 0.5 * (ret - value).pow(2).mean()
            ent_mean = entropy.mean()
            loss = policy_loss + vf_coef * value_loss - ent_coef * ent_mean
            flat.zero_grad()
            loss.backward()
            clip_grad_norm(flat, cfg.max_grad_norm)
            opt.flat_step()
            if deferred:
                ratios.append(ratio.detach())
                log_ratios.append(log_ratio.detach())
            else:
                with torch.no_grad():
                    cfs.append(((ratio - 1).abs() > clip).float().mean())
                kls.append(mb_kl)
            pls.append(policy_loss.detach())
            vls.append(value_loss.detach())
            ents.append(ent_mean.detach())
            count += 1
        if done:
            break
    if deferred:
        ratio, log_ratio = torch.stack(ratios), torch.stack(log_ratios)
        kls = list(((ratio - 1) - log_ratio).mean(dim=1))
        cfs = list(((ratio - 1).abs() > clip).float().mean(dim=1))
    # the float32 values the .item() calls read, summed in float64 in minibatch order
    sums = [_sum(xs) for xs in (pls, vls, ents, kls, cfs)]
    keys = ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_frac")
    return {k: s / count for k, s in zip(keys, sums, strict=True)}


def _sum(xs: list[torch.Tensor]) -> float:
    total = 0.0
    for x in torch.stack(xs).tolist():
        total += x
    return total
