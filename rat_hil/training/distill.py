"""A deployable student distilled from a privileged teacher on its own rollouts (DAgger).

    rat-hil train --method student --teacher TEACHER/checkpoint.pt --history K --out DIR

The teacher (`rat-hil train --method teacher`) is the time-cluster learner's policy on s_t
and the twin's truth (rat_hil.sim.privileged). The student observes what a robot has:
s_t of the teacher's observation mode (`estimated` for a deployable one) and the ring of its
last K states (rat_hil.core.history). Each DAgger round runs the envs with the student's action
(the teacher's in the first round, with probability beta, decaying), labels every visited
state with the teacher's deterministic action, adds them to the data set and fits the
student's mean network to all of it (mean squared error); the student's observation
normaliser follows its visited states. The envs are the teacher's (scene, timing,
randomisation, profile), so the student learns on the teacher's distribution of twins.

The result is a checkpoint in the learner's format (DIR/checkpoint.pt: config, model, rms),
so it exports like any run (its ONNX has the history input) and fine-tunes with RL:
`rat-hil train --history K --init-from DIR/checkpoint.pt ...` (the time-cluster learner).
"""

from __future__ import annotations

import functools
import json
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rat_hil.core.config import N_SERVOS, STATE_SIZE
from rat_hil.sim.privileged import N_PRIVILEGED
from rat_hil.training.batch import BatchRunner
from rat_hil.training.config import TrainConfig
from rat_hil.training.learner import export_trained, make_rat_env
from rat_hil.training.model import ActorCritic
from rat_hil.training.normalizer import RunningMeanStd

CHECKPOINT = "checkpoint.pt"


@dataclass(frozen=True)
class DistillConfig:
    rounds: int = 5  # DAgger rounds
    clusters_per_round: int = 4096
    epochs: int = 20  # passes over the whole data set after each round
    minibatch: int = 256
    lr: float = 1e-3
    #: share of the teacher's actions in round r: beta0 * beta_decay ** r (0 from then on)
    beta0: float = 1.0
    beta_decay: float = 0.5
    #: exploration noise on the executed action (std, normalised units): visits the states
    #: around the student's path that a deterministic rollout would not
    noise: float = 0.05


class Teacher:
    """A teacher checkpoint's deterministic action on (s_t, privileged)."""

    def __init__(self, checkpoint: str | Path) -> None:
        d = torch.load(checkpoint, weights_only=False)
        self.cfg = TrainConfig.from_dict(d["config"])
        if self.cfg.method != "teacher":
            raise ValueError(
                f"{checkpoint}: not a teacher (method {self.cfg.method!r}); train "
                "one with rat-hil train --method teacher"
            )
        if self.cfg.history:
            raise ValueError(f"{checkpoint}: a teacher with history is not supported")
        self.model = ActorCritic(self.cfg.n_obs, N_SERVOS, self.cfg.hidden, self.cfg.log_std_init)
        self.model.load_state_dict(d["model"])
        self.rms = RunningMeanStd((self.cfg.n_obs,))
        self.rms.load_state_dict(d["rms"])

    def act(self, obs: np.ndarray) -> np.ndarray:
        """obs (n, 23 + N_PRIVILEGED) -> the clipped Gaussian mean (n, 8)."""
        x = torch.as_tensor(self.rms.normalize(obs, self.cfg.obs_clip), dtype=torch.float32)
        with torch.no_grad():
            return np.clip(self.model.mu(x).numpy(), -1.0, 1.0)


def student_config(teacher: TrainConfig, history: int, seed: int, steps: int) -> TrainConfig:
    """The student's learner config: the teacher's envs, s_t and a ring of `history`."""
    return replace(
        teacher,
        method="student",
        history=history,
        seed=seed,
        steps=steps,
        init_from="",
        n_workers=1,
    )


def _split(obs: np.ndarray, history: int) -> tuple[np.ndarray, np.ndarray]:
    """An env row (s_t, ring, privileged) -> (student's, teacher's) observations."""
    n_student = STATE_SIZE * (1 + history)
    return obs[:, :n_student], np.concatenate([obs[:, :STATE_SIZE], obs[:, n_student:]], axis=1)


class Distiller:
    def __init__(
        self,
        teacher: str | Path,
        out_dir: str | Path,
        *,
        history: int,
        seed: int = 0,
        dcfg: DistillConfig | None = None,
        n_envs: int = 8,
        threads: int = 1,
        command: str = "",
        randomization: str | None = None,
        profile: str | None = None,
    ) -> None:
        """`randomization` (TrainConfig.randomization JSON) and `profile`: the student's envs
        instead of the teacher's (`rat-hil train --method student --randomize/--twin`: a
        student distilled for one robot's twin); None: the teacher's."""
        self.teacher = Teacher(teacher)
        self.teacher_path = str(teacher)
        self.dcfg = dcfg or DistillConfig()
        steps = self.dcfg.rounds * self.dcfg.clusters_per_round
        self.cfg = student_config(self.teacher.cfg, history, seed, steps)
        if randomization is not None:
            self.cfg = replace(self.cfg, randomization=randomization)
        if profile is not None:
            self.cfg = replace(self.cfg, profile=profile)
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        self.n_envs, self.threads, self.command = n_envs, threads, command
        torch.manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        self.model = ActorCritic(self.cfg.n_obs, N_SERVOS, self.cfg.hidden, self.cfg.log_std_init)
        self.rms = RunningMeanStd((self.cfg.n_obs,))
        self.opt = torch.optim.Adam(self.model.mu.parameters(), lr=self.dcfg.lr)
        self.data_x: list[np.ndarray] = []  # raw student observations
        self.data_y: list[np.ndarray] = []  # the teacher's actions on them
        self.rows: list[dict[str, Any]] = []
        self.clusters = 0
        self.wall_s = 0.0
        c = self.cfg
        # the teacher's envs, with the student's ring and the teacher's truth in every row
        self.env_fn = functools.partial(
            make_rat_env,
            c.terrain,
            c.n_step,
            c.obs_mode,
            c.tick_hz,
            c.episode_ticks,
            c.reset_noise,
            c.randomization,
            c.profile,
            history,
            True,
        )

    def student_act(self, obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(self.rms.normalize(obs, self.cfg.obs_clip), dtype=torch.float32)
        with torch.no_grad():
            return np.clip(self.model.mu(x).numpy(), -1.0, 1.0)

    def _round(self, r: int, runner: BatchRunner, obs: np.ndarray) -> tuple[np.ndarray, float]:
        """One DAgger round's rollout; returns the last observations and the student's mean
        squared action error against the teacher on the states it visited."""
        d = self.dcfg
        beta = d.beta0 * d.beta_decay**r
        err, n = 0.0, 0
        for _ in range(-(-d.clusters_per_round // self.n_envs)):
            xs, xt = _split(obs, self.cfg.history)
            a_t, a_s = self.teacher.act(xt), self.student_act(xs)
            err += float(np.sum((a_s - a_t) ** 2))
            n += a_t.size
            self.data_x.append(xs.copy())
            self.data_y.append(a_t)
            self.rms.update(xs)
            use_teacher = self.rng.random(self.n_envs) < beta
            a = np.where(use_teacher[:, None], a_t, a_s)
            a = np.clip(a + d.noise * self.rng.standard_normal(a.shape), -1.0, 1.0)
            obs = np.stack([res[0] for res in runner.step(a.astype(np.float32))])
            self.clusters += self.n_envs
        return obs, err / max(n, 1)

    def _fit(self) -> float:
        d = self.dcfg
        x = torch.as_tensor(
            self.rms.normalize(np.concatenate(self.data_x), self.cfg.obs_clip), dtype=torch.float32
        )
        y = torch.as_tensor(np.concatenate(self.data_y), dtype=torch.float32)
        loss_sum, count = 0.0, 0
        for _ in range(d.epochs):
            perm = torch.as_tensor(self.rng.permutation(len(x)))
            for start in range(0, len(x), d.minibatch):
                idx = perm[start : start + d.minibatch]
                loss = (self.model.mu(x[idx]) - y[idx]).pow(2).mean()
                self.opt.zero_grad()
                loss.backward()
                self.opt.step()
                loss_sum, count = loss_sum + loss.item(), count + 1
        return loss_sum / max(count, 1)

    def distill(self) -> dict[str, Any]:
        torch.set_num_threads(1)
        runner = BatchRunner(self.env_fn, self.n_envs, self.threads, self.cfg.seed)
        try:
            obs = runner.reset()
            for r in range(self.dcfg.rounds):
                t0 = time.perf_counter()
                obs, err = self._round(r, runner, obs)
                loss = self._fit()
                self.wall_s += time.perf_counter() - t0
                self.rows.append(
                    {
                        "round": r,
                        "clusters": self.clusters,
                        "rollout_mse": err,
                        "fit_mse": loss,
                        "data": sum(len(x) for x in self.data_x),
                        "wall_s": self.wall_s,
                    }
                )
        finally:
            runner.close()
        self.save_checkpoint()
        return {
            "rounds": self.rows,
            "clusters": self.clusters,
            "wall_s": self.wall_s,
            "out": str(self.out),
        }

    def save_checkpoint(self) -> Path:
        """The learner's checkpoint format (config, model, rms, ...): export and --init-from
        read it as a run of the time-cluster learner."""
        from rat_hil.core.provenance import portable_path

        path = self.out / CHECKPOINT
        tmp = path.with_suffix(".tmp")
        torch.save(
            {
                "config": self.cfg.as_dict(),
                "model": self.model.state_dict(),
                "rms": self.rms.state_dict(),
                "clusters": self.clusters,
                "wall_s": self.wall_s,
                "rows": self.rows,
                "command": self.command,
                "update": 0,
                "distill": {**asdict(self.dcfg), "teacher": portable_path(self.teacher_path)},
            },
            tmp,
        )
        tmp.replace(path)
        (self.out / "distill.json").write_text(json.dumps(self.rows, indent=2) + "\n")
        return path

    def export_onnx(self, path: str | Path | None = None) -> Path:
        """The student as a deployable ONNX policy (with its history input)."""
        return export_trained(self, path)


def action_error(
    act: Any,
    teacher: Teacher,
    env_fn: Any,
    history: int,
    seeds: list[int],
    clusters: int,
    noise: float = 0.0,
) -> dict[str, float]:
    """How far a student's deterministic action (`act`: student observations (n, .) ->
    actions) is from the teacher's on the student's own rollouts from `seeds` (`clusters`
    each, episodes restarted as they end): `mse`, the mean squared difference per action
    entry, and `teacher_var`, the variance of the teacher's actions on those states (what a
    student that knew only the teacher's mean action would score). `noise`: the executed
    action is the student's plus Gaussian noise of this std (seeded by `seeds`), as in the
    DAgger rollouts: the states around its path."""
    env = env_fn()
    a_s_all, a_t_all = [], []
    try:
        for seed in seeds:
            obs, _ = env.reset(seed=seed)
            rng = np.random.default_rng(seed)
            for k in range(clusters):
                xs, xt = _split(obs[None], history)
                a_s = act(xs)
                a_s_all.append(a_s[0])
                a_t_all.append(teacher.act(xt)[0])
                a = np.clip(a_s[0] + noise * rng.standard_normal(a_s.shape[1]), -1.0, 1.0)
                obs, _, term, trunc, _ = env.step(a)
                if term or trunc:
                    obs, _ = env.reset(seed=seed + 7919 * (k + 1))
    finally:
        env.close()
    a_s_arr, a_t_arr = np.array(a_s_all), np.array(a_t_all)
    return {
        "mse": float(np.mean((a_s_arr - a_t_arr) ** 2)),
        "teacher_var": float(np.mean(a_t_arr.var(axis=0))),
    }


__all__ = ["N_PRIVILEGED", "DistillConfig", "Distiller", "Teacher", "action_error"]
