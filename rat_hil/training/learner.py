"""The paper's learner: PPO-style policy gradient on time clusters (Algorithm 1).

Each iteration fills a rollout buffer of N_B = 2048 transitions (one transition = one
cluster of N_step ticks holding one action), runs `epochs` passes of clipped-surrogate
minibatch updates on it, and resets it. Observations are normalised by running statistics
that are stored in the checkpoint and baked into the exported ONNX graph.
"""

from __future__ import annotations

import functools
import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from rat_hil.core.config import N_SERVOS, PROFILE_KEY, STATE_SIZE
from rat_hil.training.batch import BatchRunner
from rat_hil.training.buffer import RolloutBuffer
from rat_hil.training.config import TrainConfig
from rat_hil.training.curves import plot_curve, write_csv
from rat_hil.training.model import ActorCritic
from rat_hil.training.normalizer import RunningMeanStd
from rat_hil.training.update import FlatAdam, FlatParams, PolicyAct, ppo_update
from rat_hil.training.vec import EnvFn, EpisodeRecord, VecRunner

CHECKPOINT = "checkpoint.pt"


def make_rat_env(
    terrain: str,
    n_step: int,
    obs_mode: str,
    tick_hz: float,
    episode_ticks: int,
    reset_noise: float,
    randomization: str = "",
    profile: str = "legacy",
    history: int = 0,
    privileged: bool = False,
) -> Any:
    """Top-level (picklable) factory for worker processes. `randomization`: the ranges as
    JSON (TrainConfig.randomization), "" for none; `profile`: TrainConfig.profile (with
    randomisation the samples carry its legs, TrainConfig checks that). A robot's profile
    also sets the estimated observation's servo model and leg table: its firmware's, once
    deploy --twin uploaded them (twin_env_kwargs), with or without randomisation."""
    from rat_hil.sim.env import RatEnv
    from rat_hil.sim.evaluation import twin_env_kwargs
    from rat_hil.sim.randomization import Randomization

    rand = Randomization.from_dict(json.loads(randomization)) if randomization else None
    # legacy: None, the env's default twin and estimator, exactly as before profiles existed
    kwargs = twin_env_kwargs(profile) if profile != "legacy" else {}
    if rand is not None:  # the samples carry the twin; the robot's estimator stays
        kwargs.pop("twin_params", None)
    return RatEnv(
        terrain,
        n_step=n_step,
        obs_mode=obs_mode,
        tick_hz=tick_hz,
        episode_ticks=episode_ticks,
        reset_noise=reset_noise,
        randomization=rand,
        history=history,
        privileged=privileged,
        **kwargs,
    )


def env_fn_for(cfg: TrainConfig) -> EnvFn:
    return functools.partial(
        make_rat_env,
        cfg.terrain,
        cfg.n_step,
        cfg.obs_mode,
        cfg.tick_hz,
        cfg.episode_ticks,
        cfg.reset_noise,
        cfg.randomization,
        cfg.profile,
        cfg.history,
        cfg.method == "teacher",
    )


class ConfigMismatch(ValueError):
    pass


#: Called after every update with the new curve row.
UpdateHook = Callable[[dict[str, Any]], None]


class Trainer:
    def __init__(
        self,
        cfg: TrainConfig,
        out_dir: str | Path,
        *,
        env_fn: EnvFn | None = None,
        command: str = "",
        resume: bool = True,
    ) -> None:
        if cfg.method == "student":
            raise ValueError(
                "a student is distilled from a teacher (rat_hil.training.distill, "
                "rat-hil train --method student); fine-tune it with the "
                "time-cluster learner: --init-from STUDENT/checkpoint.pt"
            )
        self.cfg = cfg
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        self.env_fn = env_fn or env_fn_for(cfg)
        self.command = command
        torch.set_num_threads(1)  # tiny MLP: threads only add overhead on 2 cores
        torch.manual_seed(cfg.seed)
        self.rng = np.random.default_rng(cfg.seed)
        self.model = ActorCritic(cfg.n_obs, N_SERVOS, cfg.hidden, cfg.log_std_init)
        # torch.optim.Adam's numbers on flat buffers (rat_hil.training.update)
        self.flat = FlatParams(self.model.parameters())
        self.opt = FlatAdam(self.flat, lr=cfg.lr, eps=1e-5)
        self.rms = RunningMeanStd((cfg.n_obs,))
        self.update = 0
        self.clusters = 0
        self.wall_s = 0.0
        self.rows: list[dict[str, Any]] = []
        self.env_episodes = [0] * cfg.n_envs
        self.resumed = False
        ckpt = self.out / CHECKPOINT
        if resume and ckpt.is_file():
            self._load(ckpt)
            self.resumed = True
        elif cfg.init_from:
            self._init_from(Path(cfg.init_from))

    # ---------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict[str, Any]:
        return {
            "config": self.cfg.as_dict(),
            "model": self.model.state_dict(),
            "opt": self.opt.state_dict(),
            "rms": self.rms.state_dict(),
            "np_rng": self.rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
            "update": self.update,
            "clusters": self.clusters,
            "wall_s": self.wall_s,
            "rows": self.rows,
            "env_episodes": self.env_episodes,
            "command": self.command,
        }

    def save_checkpoint(self) -> Path:
        path = self.out / CHECKPOINT
        tmp = path.with_suffix(".tmp")
        torch.save(self.state_dict(), tmp)
        tmp.replace(path)  # atomic: a kill mid-save leaves the previous checkpoint
        return path

    def _load(self, path: Path) -> None:
        d = torch.load(path, weights_only=False)
        saved = TrainConfig.from_dict(d["config"])
        diff = {
            k: (v, getattr(self.cfg, k))
            for k, v in saved.as_dict().items()
            if k not in TrainConfig.RESUME_FREE and getattr(self.cfg, k) != v
        }
        if diff:
            raise ConfigMismatch(
                f"{path} was trained with different settings (saved, requested): {diff}; "
                "use another --out or the same settings"
            )
        self.model.load_state_dict(d["model"])
        self.opt.load_state_dict(d["opt"])
        self.rms.load_state_dict(d["rms"])
        self.rng.bit_generator.state = d["np_rng"]
        torch.set_rng_state(d["torch_rng"])
        self.update, self.clusters, self.wall_s = d["update"], d["clusters"], d["wall_s"]
        self.rows, self.env_episodes = d["rows"], d["env_episodes"]

    def _init_from(self, path: Path) -> None:
        """Start from another run's policy (e.g. the plane's) but with a fresh optimiser: a
        run's checkpoint.pt, or an exported policy (.onnx: its actor and observation
        normaliser, a fresh critic)."""
        if path.suffix == ".onnx":
            self._init_from_onnx(path)
        else:
            d = torch.load(path, weights_only=False)
            self.model.load_state_dict(d["model"])
            self.rms.load_state_dict(d["rms"])
        with torch.no_grad():  # re-open exploration that the source run had narrowed
            self.model.log_std.clamp_(min=self.cfg.log_std_init)

    def _init_from_onnx(self, path: Path) -> None:
        """The actor and the normaliser of a policy exported by to_onnx (its initialisers are
        named after the torch parameters: mu.N.weight, obs_mean, obs_std)."""
        import onnx
        from onnx import numpy_helper

        model = onnx.load(str(path))
        weights = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
        actor = {k: v for k, v in self.model.state_dict().items() if k.startswith("mu.")}
        missing = [k for k in [*actor, "obs_mean", "obs_std"] if k not in weights]
        if missing:
            raise ValueError(f"{path}: not a policy exported by rat-hil (no {', '.join(missing)})")
        if weights["obs_mean"].shape != (self.cfg.n_obs,):  # it observes less: by meaning
            weights.update(self._widened(model, weights, path))
        for k, v in actor.items():
            if tuple(weights[k].shape) != tuple(v.shape):
                raise ValueError(
                    f"{path}: {k} is {weights[k].shape}, the learner's {tuple(v.shape)}"
                )
        actor_weights = {k: torch.tensor(weights[k].copy()) for k in actor}  # onnx's: read-only
        self.model.load_state_dict(actor_weights, strict=False)
        # the normaliser as exported, weighted as one buffer of states so that it follows
        # the new scene's states within a few updates
        self.rms.set_mean_std(weights["obs_mean"], weights["obs_std"], self.cfg.buffer_size)

    def _widened(self, model: Any, weights: dict[str, np.ndarray], path: Path) -> dict:
        """A source observing s_t alone, as this learner's first layer and normaliser
        (rat_hil.training.init_map)."""
        from rat_hil.core.contract import PolicyContract
        from rat_hil.training.init_map import column_sources, widen_first_layer

        contract = PolicyContract.from_metadata({p.key: p.value for p in model.metadata_props})
        if contract is None or contract.history_len or weights["obs_mean"].shape != (STATE_SIZE,):
            raise ValueError(
                f"{path}: observes {weights['obs_mean'].shape[0]} numbers, the learner "
                f"{self.cfg.n_obs}; only a policy on s_t alone can start a learner that "
                "observes more"
            )
        sources = column_sources(
            contract.obs_mode, self.cfg.obs_mode, self.cfg.history, self.cfg.method == "teacher"
        )
        w, mean, std = widen_first_layer(
            weights["mu.0.weight"], weights["obs_mean"], weights["obs_std"], sources
        )
        return {"mu.0.weight": w, "obs_mean": mean, "obs_std": std}

    # ---------------------------------------------------------------- training
    def _norm(self, obs: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(self.rms.normalize(obs, self.cfg.obs_clip), dtype=torch.float32)

    def train(self, on_update: UpdateHook | None = None) -> dict[str, Any]:
        cfg = self.cfg
        if self.update >= cfg.n_updates:
            if not (self.out / CHECKPOINT).is_file():  # --steps 0: the started policy alone
                self.save_checkpoint()
            return self.summary()
        buf = RolloutBuffer(cfg.rollout_len, cfg.n_envs, cfg.n_obs, N_SERVOS)
        vec = self.make_runner()
        try:
            obs = vec.reset()
            self.rms.update(obs)
            if cfg.overlap:
                self._train_overlapped(vec, buf, obs, on_update)
            while self.update < cfg.n_updates:
                t0 = time.perf_counter()
                episodes, obs = self._collect(vec, buf, obs)
                t_roll = time.perf_counter() - t0
                for group in self.opt.param_groups:
                    group["lr"] = cfg.lr_at(self.update)
                stats = self._learn(buf)
                buf.reset()
                self.update += 1
                self.clusters += cfg.buffer_size
                self.wall_s += time.perf_counter() - t0
                self.env_episodes = vec.episodes()
                row = self._row(episodes, stats, cfg.buffer_size / max(t_roll, 1e-9))
                self.rows.append(row)
                if self.update % cfg.checkpoint_every == 0 or self.update == cfg.n_updates:
                    self.checkpoint()
                if on_update is not None:
                    on_update(row)
        finally:
            vec.close()
        return self.summary()

    def _train_overlapped(
        self,
        vec: VecRunner | BatchRunner,
        buf: RolloutBuffer,
        obs: np.ndarray,
        on_update: UpdateHook | None,
    ) -> None:
        """cfg.overlap: each update runs on a thread while the next buffer is collected with
        the policy from before that update (a copy): the behaviour policy lags the learner by
        one update, which PPO's ratio to the stored log-probabilities accounts for (as in
        asynchronous PPO), so physics and update share the cores. Not the paper's Algorithm
        1 (collect, update, repeat): off by default. Deterministic: the collection's policy
        and the update's data are fixed before the two start."""
        import copy
        import threading

        cfg = self.cfg
        actor = copy.deepcopy(self.model)  # the behaviour policy of the buffer in collection
        bufs = [buf, RolloutBuffer(cfg.rollout_len, cfg.n_envs, cfg.n_obs, N_SERVOS)]
        t0 = time.perf_counter()
        episodes, obs = self._collect(vec, bufs[0], obs, actor)
        steps, t_roll = self._step_rewards, time.perf_counter() - t0
        first_roll, counted = t_roll, False
        while self.update < cfg.n_updates:
            t0 = time.perf_counter()
            full, nxt = bufs[self.update % 2], bufs[(self.update + 1) % 2]
            for group in self.opt.param_groups:
                group["lr"] = cfg.lr_at(self.update)
            out: dict[str, Any] = {}

            def learn(full: RolloutBuffer = full, out: dict[str, Any] = out) -> None:
                out["stats"] = self._learn(full)

            learner = threading.Thread(target=learn, name="rat-ppo-update")
            learner.start()
            more = self.update + 1 < cfg.n_updates
            try:
                if more:
                    t1 = time.perf_counter()
                    next_episodes, next_obs = self._collect(vec, nxt, obs, actor)
                    next_steps, next_roll = self._step_rewards, time.perf_counter() - t1
            finally:
                learner.join()
            full.reset()
            actor.load_state_dict(self.model.state_dict())
            self.update += 1
            self.clusters += cfg.buffer_size
            # the first buffer's collection overlapped nothing: it counts once, here
            self.wall_s += time.perf_counter() - t0 + (first_roll if not counted else 0.0)
            counted = True
            self.env_episodes = vec.episodes()
            self._step_rewards = steps
            row = self._row(episodes, out["stats"], cfg.buffer_size / max(t_roll, 1e-9))
            self.rows.append(row)
            if self.update % cfg.checkpoint_every == 0 or self.update == cfg.n_updates:
                self.checkpoint()
            if on_update is not None:
                on_update(row)
            if more:
                episodes, obs, steps, t_roll = next_episodes, next_obs, next_steps, next_roll

    def make_runner(self) -> VecRunner | BatchRunner:
        """The envs of this run: VecRunner, or with cfg.threads the batched runner (the same
        transitions, tests/test_batch.py)."""
        cfg = self.cfg
        if cfg.threads:
            return BatchRunner(self.env_fn, cfg.n_envs, cfg.threads, cfg.seed, self.env_episodes)
        return VecRunner(self.env_fn, cfg.n_envs, cfg.n_workers, cfg.seed, self.env_episodes)

    def checkpoint(self) -> None:
        self.save_checkpoint()
        write_csv(self.out / "curve.csv", self.rows)
        plot_curve(
            self.out / "curve.png",
            self.rows,
            f"{self.cfg.terrain}: N_step={self.cfg.n_step}, obs={self.cfg.obs_mode}, "
            f"seed={self.cfg.seed}",
        )

    def _collect(
        self,
        vec: VecRunner | BatchRunner,
        buf: RolloutBuffer,
        obs: np.ndarray,
        model: ActorCritic | None = None,
    ) -> tuple[list[EpisodeRecord], np.ndarray]:
        """Fill `buf` acting with `model` (default: the learner's own)."""
        cfg = self.cfg
        model = self.model if model is None else model
        episodes: list[EpisodeRecord] = []
        step_rewards: list[float] = []
        policy = PolicyAct(model, cfg.n_envs)  # ActorCritic.act's numbers and draws
        while not buf.full:
            x = self._norm(obs)
            act, logp, val = policy(x)
            a = act.numpy()
            results = vec.step(np.clip(a, -1.0, 1.0))  # the env only accepts [-1, 1]
            rew = np.array([r[1] for r in results], np.float32)
            step_rewards.append(float(rew.mean()))
            done = np.array([r[2] or r[3] for r in results], np.float32)
            for i, (_, _, term, trunc, final, record) in enumerate(results):
                if trunc and not term and final is not None:
                    # A time limit is not a failure: bootstrap from the value of the final obs.
                    with torch.no_grad():
                        v_final = model.value(self._norm(final[None])).item()
                    rew[i] += cfg.gamma * v_final
                if record is not None:
                    episodes.append(record)
            buf.add(x.numpy(), a, logp.numpy(), rew, done, val.numpy())
            obs = np.stack([r[0] for r in results])
            self.rms.update(obs)
        with torch.no_grad():
            last_val = model.value(self._norm(obs)).squeeze(-1).numpy()
        buf.compute_gae(last_val, cfg.gamma, cfg.gae_lambda)
        self._step_rewards = step_rewards
        return episodes, obs

    def _learn(self, buf: RolloutBuffer) -> dict[str, float]:
        """`epochs` passes of clipped-surrogate minibatch steps over the buffer, each epoch's
        permutation drawn as it starts; the KL stop (target_kl) ends the whole update
        (rat_hil.training.update: the same numbers as the update as first written)."""
        return ppo_update(self.model, self.flat, self.opt, self.cfg, self.rng, buf.flat())

    def _row(
        self, episodes: list[EpisodeRecord], stats: dict[str, float], clusters_per_s: float
    ) -> dict[str, Any]:
        cfg = self.cfg
        ticks = self.clusters * cfg.n_step

        def mean(xs: list[float]) -> float:
            return float(np.mean(xs)) if xs else float("nan")

        return {
            "update": self.update,
            "clusters": self.clusters,
            "ticks": ticks,
            "sim_time_s": ticks / cfg.tick_hz,
            "wall_s": self.wall_s,
            "clusters_per_s": clusters_per_s,
            "episodes": len(episodes),
            "ep_reward": mean([e.reward for e in episodes]),
            "ep_forward_velocity_cm_s": mean([e.forward_velocity_cm_s for e in episodes]),
            "ep_clusters": mean([float(e.clusters) for e in episodes]),
            # Mean reward per cluster of the whole rollout: unlike episode returns it does
            # not depend on where episodes happen to end.
            "step_reward": mean(self._step_rewards),
            **stats,
            "std": float(self.model.log_std.detach().exp().mean()),
        }

    def summary(self) -> dict[str, Any]:
        last = [r for r in self.rows[-5:] if not math.isnan(r["ep_reward"])]
        return {
            "terrain": self.cfg.terrain,
            "seed": self.cfg.seed,
            "updates": self.update,
            "clusters": self.clusters,
            "ticks": self.clusters * self.cfg.n_step,
            "sim_time_s": self.clusters * self.cfg.n_step / self.cfg.tick_hz,
            "wall_s": self.wall_s,
            "final_ep_reward": float(np.mean([r["ep_reward"] for r in last])) if last else None,
            "final_ep_forward_velocity_cm_s": float(
                np.mean([r["ep_forward_velocity_cm_s"] for r in last])
            )
            if last
            else None,
            "out": str(self.out),
        }

    # ---------------------------------------------------------------- export
    def export_onnx(
        self, path: str | Path | None = None, evaluation: dict[str, Any] | None = None
    ) -> Path:
        if self.cfg.method == "teacher":
            raise ValueError(
                "a teacher observes the twin's truth (velocimeter, pose, terrain "
                "ahead), which no robot has: it is never exported as a policy; "
                "distil a student from its checkpoint (--method student)"
            )
        return export_trained(self, path, evaluation)


class TrainedRun(Protocol):
    """What export_trained reads of a run (Trainer, distill.Distiller)."""

    model: ActorCritic
    rms: RunningMeanStd
    cfg: TrainConfig
    out: Path  # the run's directory: policy.onnx goes there by default
    command: str
    clusters: int
    wall_s: float


def export_trained(
    run: TrainedRun, path: str | Path | None = None, evaluation: dict[str, Any] | None = None
) -> Path:
    """A trained policy as ONNX with its provenance in the metadata (the learner's and the
    distilled student's alike: evaluate, run and deploy read the same keys)."""
    from rat_hil.core.provenance import portable_path
    from rat_hil.training.to_onnx import export_trained_policy

    path = Path(path) if path is not None else run.out / "policy.onnx"
    cfg = run.cfg
    config = cfg.as_dict()
    if config.get("init_from"):  # shipped metadata names no path of this machine
        config["init_from"] = portable_path(config["init_from"])
    meta = {
        "training_command": run.command,
        "seed": str(cfg.seed),
        "train_config": json.dumps(config),
        "train_clusters": str(run.clusters),
        "train_wall_s": f"{run.wall_s:.1f}",
    }
    if cfg.randomization:  # the ranges the policy was trained under
        meta["randomization"] = cfg.randomization
    meta[PROFILE_KEY] = cfg.profile  # what evaluate and run simulate by default
    if evaluation is not None:
        meta["evaluation"] = json.dumps(evaluation)
    return export_trained_policy(run.model, run.rms, path, cfg, meta)


def deterministic_action(
    model: ActorCritic, rms: RunningMeanStd, obs: np.ndarray, obs_clip: float
) -> np.ndarray:
    """The Gaussian mean for one raw state, clipped (what the ONNX export computes)."""
    x = torch.as_tensor(rms.normalize(obs, obs_clip), dtype=torch.float32).reshape(1, -1)
    with torch.no_grad():
        return np.clip(model.mu(x).numpy().reshape(-1), -1.0, 1.0)


def policy_score(trainer: Trainer, clusters: int = 2048, seed: int = 12345) -> float:
    """Mean reward per cluster of the stochastic policy on fixed env seeds and fixed noise.

    Common random numbers (same episode seeds, same exploration noise) make scores of two
    policies comparable with far less variance than training-episode returns.
    """
    gen = torch.Generator().manual_seed(seed)
    env = trainer.env_fn()
    total, episode = 0.0, 0
    obs, _ = env.reset(seed=seed)
    for _ in range(clusters):
        x = trainer._norm(np.asarray(obs)[None])
        with torch.no_grad():
            mu = trainer.model.mu(x)
            noise = torch.randn(mu.shape, generator=gen)
            a = (mu + trainer.model.log_std.exp() * noise).numpy().reshape(-1)
        obs, r, term, trunc, _ = env.step(np.clip(a, -1.0, 1.0))
        total += float(r)
        if term or trunc:
            episode += 1
            obs, _ = env.reset(seed=seed + episode)
    env.close()
    return total / clusters
