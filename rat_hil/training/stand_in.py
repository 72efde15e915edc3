"""Stand-in policies for tests and benchmarks while no trained checkpoint is at hand."""

from __future__ import annotations

from pathlib import Path

from rat_hil.core.config import DEFAULT_N_STEP, DEFAULT_TICK_HZ


def random_checkpoint(
    path: str | Path,
    *,
    seed: int = 0,
    n_step: int = DEFAULT_N_STEP,
    obs_mode: str = "mean",
    tick_hz: float = DEFAULT_TICK_HZ,
    terrain: str = "plane",
    history: int = 0,
) -> Path:
    """A checkpoint in rat_hil.training's format with the learner's architecture (ActorCritic,
    hidden 64) and random weights and normaliser statistics.

    The learner's init gives the mean head a gain of 0.01, which would make every action
    ~0 and any parity check trivial; the head is re-drawn with a realistic scale, and the
    normaliser gets non-trivial means and spreads so the baked-in (s - mean) / std and its clip
    are exercised. `history`: K > 0 for a policy that also observes its last K states
    (rat_hil.core.history; exported with the history input).
    """
    import numpy as np
    import torch

    from rat_hil.core.config import N_SERVOS, STATE_SIZE
    from rat_hil.training.config import TrainConfig
    from rat_hil.training.model import ActorCritic
    from rat_hil.training.normalizer import RunningMeanStd

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    cfg = TrainConfig(
        terrain=terrain,
        seed=seed,
        n_step=n_step,
        obs_mode=obs_mode,
        tick_hz=tick_hz,
        history=history,
    )
    n_obs = cfg.n_obs
    model = ActorCritic(n_obs, N_SERVOS, cfg.hidden, cfg.log_std_init)
    with torch.no_grad():
        torch.nn.init.normal_(model.mu[-1].weight, 0.0, 0.3)
        torch.nn.init.normal_(model.mu[-1].bias, 0.0, 0.1)
    rms = RunningMeanStd((n_obs,))
    x = rng.normal(0.2, 1.0, (256, STATE_SIZE)) * rng.uniform(0.05, 3.0, STATE_SIZE)
    # a ring's entries are the same quantities as s_t: a learner's statistics agree
    rms.update(np.tile(x, (1, n_obs // STATE_SIZE)))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(
        {
            "config": cfg.as_dict(),
            "model": model.state_dict(),
            "rms": rms.state_dict(),
            "clusters": 0,
            "command": f"rat_hil.training.stand_in.random_checkpoint(seed={seed}"
            + (f", history={history})" if history else ")"),
        },
        path,
    )
    return path
