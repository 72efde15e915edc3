"""The learner's PPO update (rat_hil.training.update) is the update as first written, bit for
bit: torch.optim.Adam, torch.distributions.Normal through ActorCritic.evaluate,
clip_grad_norm_ and one index per minibatch (ReferenceTrainer below, the code it replaced),
over whole training runs (collection follows the policy, so a difference would compound),
with the options that change its path (target_kl, ent_coef, an unaligned minibatch)."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch

from rat_hil.training.buffer import RolloutBuffer
from rat_hil.training.config import TrainConfig
from rat_hil.training.learner import Trainer
from rat_hil.training.update import ALIGN, FlatAdam, FlatParams

SMALL = {"buffer_size": 512, "epochs": 2, "minibatch": 64, "n_envs": 2, "n_workers": 1}


class ReferenceTrainer(Trainer):
    """Trainer with the update as it was before rat_hil.training.update."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        # separate parameter tensors again, torch's own Adam (its state as FlatAdam's)
        for p in self.model.parameters():
            p.data = p.data.clone()
            p.grad = None
        state = self.opt.state_dict()
        self.opt = torch.optim.Adam(self.model.parameters(), lr=self.cfg.lr, eps=1e-5)
        self.opt.load_state_dict(state)

    def _minibatches(self, n: int) -> Iterator[torch.Tensor]:
        for _ in range(self.cfg.epochs):
            perm = torch.as_tensor(self.rng.permutation(n))
            for start in range(0, n, self.cfg.minibatch):
                yield perm[start : start + self.cfg.minibatch]

    def _learn(self, buf: RolloutBuffer) -> dict[str, float]:
        cfg = self.cfg
        data = {k: torch.as_tensor(v) for k, v in buf.flat().items()}
        n = data["obs"].shape[0]
        pl, vl, ent, kl, cf, count = 0.0, 0.0, 0.0, 0.0, 0.0, 0
        stop = float("inf") if cfg.target_kl is None else 1.5 * cfg.target_kl
        for idx in self._minibatches(n):
            adv = data["adv"][idx]
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
            logp, entropy, value = self.model.evaluate(data["obs"][idx], data["act"][idx])
            log_ratio = logp - data["logp"][idx]
            ratio = torch.exp(log_ratio)
            with torch.no_grad():
                mb_kl = float(((ratio - 1) - log_ratio).mean())
            if mb_kl > stop and count:
                break
            surr = torch.min(ratio * adv, ratio.clamp(1 - cfg.clip, 1 + cfg.clip) * adv)
            policy_loss = -surr.mean()
            value_loss = 0.5 * (data["ret"][idx] - value).pow(2).mean()
            loss = policy_loss + cfg.vf_coef * value_loss - cfg.ent_coef * entropy.mean()
            self.opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), cfg.max_grad_norm)
            self.opt.step()
            kl += mb_kl
            with torch.no_grad():
                cf += float(((ratio - 1).abs() > cfg.clip).float().mean())
            pl, vl, ent = (
                pl + policy_loss.item(),
                vl + value_loss.item(),
                ent + entropy.mean().item(),
            )
            count += 1
        return {
            "policy_loss": pl / count,
            "value_loss": vl / count,
            "entropy": ent / count,
            "approx_kl": kl / count,
            "clip_frac": cf / count,
        }


def _bits(t: torch.Tensor) -> np.ndarray:
    return t.detach().contiguous().view(torch.int32).numpy().copy()


def _assert_same_run(a: Trainer, b: Trainer) -> None:
    for (name, p), q in zip(a.model.named_parameters(), b.model.parameters(), strict=True):
        np.testing.assert_array_equal(_bits(p), _bits(q), err_msg=name)
    sa, sb = a.opt.state_dict()["state"], b.opt.state_dict()["state"]
    assert sa.keys() == sb.keys()
    for i in sa:
        for k in ("step", "exp_avg", "exp_avg_sq"):
            np.testing.assert_array_equal(_bits(sa[i][k]), _bits(sb[i][k]), err_msg=f"{i} {k}")
    np.testing.assert_array_equal(a.rms.mean, b.rms.mean)
    assert len(a.rows) == len(b.rows)
    for ra, rb in zip(a.rows, b.rows, strict=True):
        ra, rb = dict(ra), dict(rb)
        for row in (ra, rb):
            row.pop("wall_s"), row.pop("clusters_per_s")
        assert ra.keys() == rb.keys()
        for k in ra:
            assert ra[k] == rb[k] or (ra[k] != ra[k] and rb[k] != rb[k]), k


@pytest.mark.parametrize(
    "extra",
    [
        {},
        # not 64-byte aligned: an index per minibatch (5 s a case: in the extended tier)
        pytest.param({"minibatch": 100, "buffer_size": 500}, marks=pytest.mark.extended),
        {"target_kl": 0.01, "epochs": 4},  # the KL stop ends updates early
        # the entropy in the loss; a decaying rate
        pytest.param({"ent_coef": 0.01, "lr_final": 1e-4}, marks=pytest.mark.extended),
    ],
    ids=["default", "unaligned", "target_kl", "ent_coef"],
)
def test_update_is_the_reference_update_bit_for_bit(tmp_path: Path, extra: dict) -> None:
    cfg = TrainConfig(steps=3 * extra.get("buffer_size", 512), seed=5, **{**SMALL, **extra})
    runs = []
    for cls in (ReferenceTrainer, Trainer):
        t = cls(cfg, tmp_path / cls.__name__, resume=False)
        t.train()
        runs.append(t)
    _assert_same_run(*runs)
    if "target_kl" in extra:  # the stop did fire: fewer minibatch steps than all epochs'
        steps = runs[1].opt.state_dict()["state"][0]["step"]
        assert steps < cfg.n_updates * cfg.epochs * cfg.buffer_size / cfg.minibatch


def test_resume_from_a_checkpoint_of_torch_adam_is_the_same_run(tmp_path: Path) -> None:
    """A checkpoint written before FlatAdam (torch.optim.Adam's state) resumes to the run
    the old code resumes to (a resumed run restarts its episodes: not the uninterrupted
    run's data)."""
    cfg = TrainConfig(steps=2 * 512, seed=6, **SMALL)
    ReferenceTrainer(TrainConfig(steps=512, seed=6, **SMALL), tmp_path / "ref").train()
    shutil.copytree(tmp_path / "ref", tmp_path / "new")  # the checkpoint of update 1
    runs = []
    for cls, d in ((ReferenceTrainer, "ref"), (Trainer, "new")):
        t = cls(cfg, tmp_path / d)  # one at a time: resuming sets torch's global RNG
        assert t.resumed and t.update == 1
        t.train()
        runs.append(t)
    _assert_same_run(*runs)


def test_flat_params_are_aligned_views_and_stay_so() -> None:
    model = torch.nn.Sequential(torch.nn.Linear(23, 64), torch.nn.Linear(64, 1))
    before = [p.detach().clone() for p in model.parameters()]
    flat = FlatParams(model.parameters())
    opt = FlatAdam(flat, lr=1e-3, eps=1e-5)
    for p, b in zip(model.parameters(), before, strict=True):
        assert torch.equal(p, b)
        assert (p.data_ptr() - flat.data.data_ptr()) % (4 * ALIGN) == 0
        assert p.grad is not None and p.grad.data_ptr() >= flat.grad.data_ptr()
    model.load_state_dict({k: v + 1 for k, v in model.state_dict().items()})
    opt.load_state_dict(opt.state_dict())
    flat.check()  # still views: load_state_dict copies into them
    model[0].weight.grad = torch.zeros(64, 23)  # re-bound: the update refuses to run
    with pytest.raises(RuntimeError, match="flat buffers"):
        flat.check()


def test_policy_act_is_actor_critic_act() -> None:
    """The collection's policy step: ActorCritic.act's action, log-probability and value
    bit for bit, drawing the same numbers from torch's generator."""
    from rat_hil.training.model import ActorCritic
    from rat_hil.training.update import PolicyAct, policy_act

    model = ActorCritic(23, 8, 64, -1.6)
    x = torch.randn(16, 23, generator=torch.Generator().manual_seed(1))
    torch.manual_seed(7)
    with torch.no_grad():
        ref = model.act(x)
    after_ref = torch.get_rng_state()
    torch.manual_seed(7)
    got = policy_act(model, x)
    assert torch.equal(torch.get_rng_state(), after_ref)
    for a, b in zip(got, ref, strict=True):
        np.testing.assert_array_equal(_bits(a), _bits(b))
    # a collection's steps with the scale's terms kept: the same as act() at every step
    act = PolicyAct(model, 16)
    for seed in (8, 9):
        torch.manual_seed(seed)
        with torch.no_grad():
            ref = model.act(x)
        torch.manual_seed(seed)
        for a, b in zip(act(x), ref, strict=True):
            np.testing.assert_array_equal(_bits(a), _bits(b))


def test_a_mean_over_rows_is_each_rows_mean() -> None:
    """What the update's deferred statistics rely on: the mean of each row of stacked
    minibatches (dim=1) is that minibatch's own mean, bit for bit (the KL; the clip fraction,
    a mean of zeros and ones, is exact in any order)."""
    g = torch.Generator().manual_seed(3)
    for _ in range(300):
        scale = 10.0 ** int(torch.randint(-4, 3, (1,), generator=g))
        rows = torch.randn(32, 64, generator=g) * scale
        np.testing.assert_array_equal(
            _bits(rows.mean(dim=1)), _bits(torch.stack([r.mean() for r in rows]))
        )
