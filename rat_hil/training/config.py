"""Hyper-parameters of the time-cluster learner; stored in every checkpoint and ONNX file."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

from rat_hil.core.config import DEFAULT_EPISODE_TICKS, DEFAULT_N_STEP, DEFAULT_TICK_HZ

#: what `rat-hil train --method` can train (TrainConfig.method)
METHODS = ("time_cluster", "teacher", "student")


@dataclass
class TrainConfig:
    terrain: str = "plane"
    #: Total clusters (RL steps) to collect; with n_step = 1 a cluster is one tick.
    steps: int = 250_000
    seed: int = 0
    # Env (the paper's time cluster: N_step = 5 ticks at 60 Hz, mean + OR)
    n_step: int = DEFAULT_N_STEP
    obs_mode: str = "mean"
    tick_hz: float = DEFAULT_TICK_HZ
    episode_ticks: int = DEFAULT_EPISODE_TICKS
    reset_noise: float = 0.02
    #: K > 0: the policy also observes its last K cluster states, newest first
    #: (rat_hil.core.history; the contract's `history`, the ONNX input "history"); 0: s_t
    #: alone, the paper's
    history: int = 0
    #: "time_cluster": the paper's learner on s_t (the default); "teacher": the same learner
    #: on s_t and the twin's truth (rat_hil.sim.privileged; never exported); "student":
    #: a deployable policy distilled from a teacher (rat_hil.training.distill)
    method: str = "time_cluster"
    # Vectorisation: n_envs fixes the data (and so the result); n_workers only the speed.
    n_envs: int = 2
    n_workers: int = 1
    #: 0: the envs stepped by VecRunner (n_workers); N >= 1: by rat_hil.training.batch, all
    #: in this process, their physics on N threads (one per core). The same data either way.
    threads: int = 0
    #: each PPO update on a thread while the next buffer is collected with the policy from
    #: before it (a one-update lag; Trainer._train_overlapped): not Algorithm 1, off by default
    overlap: bool = False
    # Algorithm 1: a buffer of N_B transitions, one update when full, then reset.
    buffer_size: int = 2048
    epochs: int = 10
    minibatch: int = 64
    lr: float = 3e-4
    #: learning rate at the last update, reached linearly from `lr` (None: constant `lr`)
    lr_final: float | None = None
    #: stop an update's passes over the buffer at the first minibatch whose KL from the
    #: rollout's policy exceeds 1.5 x this, as Stable-Baselines3's target_kl (None: all epochs)
    target_kl: float | None = None
    gamma: float = 0.95
    gae_lambda: float = 0.95
    clip: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    hidden: int = 64
    log_std_init: float = -1.6
    obs_clip: float = 10.0
    # Bookkeeping
    checkpoint_every: int = 10  # updates
    init_from: str = ""  # checkpoint whose weights (and normaliser) start this run
    #: domain randomisation ranges as JSON (rat_hil.sim.randomization; "" = off, the legacy twin)
    randomization: str = ""
    #: the twin profile (mujoco_twin.params.PROFILES, or a robot's robot:<id>@<hash> from
    #: `rat-hil identify`, rat_hil/sim/profile.py): without randomisation the twin's
    #: parameters, with it the leg geometry of every sample (its [twin] legs, which must agree;
    #: legs drawn per episode must include the profile's)
    profile: str = "legacy"

    def __post_init__(self) -> None:
        from rat_hil.sim.profile import profile_params

        # a PROFILES name or a robot's fitted twin, robot:<id>@<hash> (ValueError if neither)
        params = profile_params(self.profile)
        if self.randomization:
            import json

            legs = json.loads(self.randomization).get("twin", {}).get("legs", "legacy")
            # fixed legs must be the profile's; drawn ones must include them
            if params.legs not in ([legs] if isinstance(legs, str) else legs):
                raise ValueError(
                    f"profile {self.profile} has {params.legs} "
                    f"legs, the randomisation [twin] legs = {legs!r}"
                )
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.history < 0:
            raise ValueError(f"history must be >= 0 clusters, got {self.history}")
        from rat_hil.core.history import HISTORY_MAX

        if self.history > HISTORY_MAX:  # hours of training for a policy deploy refuses
            raise ValueError(
                f"history must be at most {HISTORY_MAX} clusters, got {self.history}: the "
                "firmware's on-board ring holds that many (rat_hil.core.history.HISTORY_MAX) "
                "and deploy refuses a longer one"
            )
        if self.buffer_size % self.n_envs:
            raise ValueError("buffer_size must be a multiple of n_envs")
        if self.n_workers < 1 or self.n_workers > self.n_envs:
            raise ValueError("n_workers must be between 1 and n_envs")
        if self.threads < 0:
            raise ValueError(f"threads must be 0 (VecRunner) or positive, got {self.threads}")
        if self.threads and self.n_workers > 1:
            raise ValueError("threads steps the envs in this process: n_workers must be 1")
        if self.steps < 0 or (self.steps == 0 and not self.init_from):
            # 0 with init_from: the started policy alone (e.g. a teacher that is a shipped
            # policy mapped onto the teacher's observation, to distil from)
            raise ValueError("steps must be positive (0 only with init_from)")
        if self.lr_final is not None and not 0.0 <= self.lr_final <= self.lr:
            raise ValueError(f"lr_final must be between 0 and lr ({self.lr}), got {self.lr_final}")
        if self.target_kl is not None and not self.target_kl > 0:
            raise ValueError(f"target_kl must be positive, got {self.target_kl}")

    @property
    def n_obs(self) -> int:
        """The learner's observation: s_t and the history ring (STATE_SIZE each)."""
        from rat_hil.core.config import STATE_SIZE

        n = STATE_SIZE * (1 + self.history)
        if self.method == "teacher":
            from rat_hil.sim.privileged import N_PRIVILEGED

            n += N_PRIVILEGED
        return n

    @property
    def rollout_len(self) -> int:
        """Steps per env in one buffer."""
        return self.buffer_size // self.n_envs

    @property
    def n_updates(self) -> int:
        return -(-self.steps // self.buffer_size)

    def lr_at(self, update: int) -> float:
        """The learning rate of update number `update` (0-based): `lr`, or the linear decay
        from `lr` to `lr_final` over the run's updates."""
        if self.lr_final is None:
            return self.lr
        frac = min(update / max(self.n_updates - 1, 1), 1.0)
        return self.lr + (self.lr_final - self.lr) * frac

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})

    #: Fields that may differ between a run and its resumption without changing the result.
    RESUME_FREE = ("steps", "n_workers", "threads", "checkpoint_every")
