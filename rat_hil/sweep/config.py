"""The sweep config (TOML) and its expansion into trials: scene x seed x method x randomisation.

    [sweep]
    scenes = ["plane"]
    seeds = [0, 1, 2]
    methods = ["ours", "last", "sb3_ppo", "sb3_a2c", "sb3_sac"]
    randomisation = ["none"]    # optional
    eval_episodes = 20
    episode_ticks = 2000        # E_ts of training and evaluation episodes

    [budget]                    # simulated ticks per trial (ticks / 60 Hz = simulated time)
    default = 400000
    sb3_sac = 100000            # per-method overrides

    [trainer]                   # optional TrainConfig overrides for "ours" and "last"
    epochs = 10

Every method gets its budget in ticks, so holding an action for N_step ticks is no free win.
Validation happens here, before anything is started: a typo fails the whole sweep at once
with a message, not one trial after an hour.
"""

from __future__ import annotations

import tomllib
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from rat_hil.core.config import DEFAULT_EPISODE_TICKS, DEFAULT_N_STEP

#: method -> (learner, what it is). "ours" and "last" are rat_hil.training's time-cluster
#: learner; the sb3_* baselines run at N_step = 1 (rat_hil.training.sb3).
METHODS: dict[str, str] = {
    "ours": "ours: time cluster (N_step=5, mean+OR)",
    "last": "ablation: N_step=5, last tick only",
    "sb3_ppo": "SB3 PPO (N_step=1)",
    "sb3_a2c": "SB3 A2C (N_step=1)",
    "sb3_sac": "SB3 SAC (N_step=1)",
}
#: the time-cluster learner's N_step for "ours" and "last"
CLUSTER_N_STEP = DEFAULT_N_STEP
#: no randomisation: the twin's nominal physics (the only one this release ships)
NO_RANDOMISATION = "none"
RANDOMISATIONS = (NO_RANDOMISATION,)


class SweepConfigError(ValueError):
    pass


@dataclass(frozen=True)
class Trial:
    scene: str
    seed: int
    method: str
    randomisation: str
    ticks: int
    eval_episodes: int
    episode_ticks: int
    trainer: dict[str, Any] = field(default_factory=dict, hash=False, compare=False)

    @property
    def trial_id(self) -> str:
        """The trial's directory name: readable and unique within a sweep."""
        rnd = "" if self.randomisation == NO_RANDOMISATION else f"_{self.randomisation}"
        return f"{self.scene}{rnd}_{self.method}_s{self.seed}"

    @property
    def group(self) -> str:
        """Trials that differ only by seed: one line of the report."""
        rnd = "" if self.randomisation == NO_RANDOMISATION else f" ({self.randomisation})"
        return f"{self.scene}{rnd}: {self.method}"

    @property
    def is_cluster_learner(self) -> bool:
        return self.method in ("ours", "last")

    @property
    def n_step(self) -> int:
        return CLUSTER_N_STEP if self.is_cluster_learner else 1

    @property
    def clusters(self) -> int:
        """RL steps of the budget (ticks for N_step = 1)."""
        return self.ticks // self.n_step

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "trial_id": self.trial_id}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Trial:
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


@dataclass
class SweepConfig:
    scenes: list[str]
    seeds: list[int]
    methods: list[str]
    randomisation: list[str]
    budget: dict[str, int]
    eval_episodes: int = 20
    episode_ticks: int = DEFAULT_EPISODE_TICKS
    trainer: dict[str, Any] = field(default_factory=dict)

    def ticks_for(self, method: str) -> int:
        return int(self.budget.get(method, self.budget["default"]))

    def trials(self) -> list[Trial]:
        return [
            Trial(
                scene,
                seed,
                method,
                rnd,
                self.ticks_for(method),
                self.eval_episodes,
                self.episode_ticks,
                dict(self.trainer),
            )
            for scene in self.scenes
            for rnd in self.randomisation
            for method in self.methods
            for seed in self.seeds
        ]


def _need(cond: bool, msg: str) -> None:
    if not cond:
        raise SweepConfigError(msg)


def parse(data: dict[str, Any], source: str = "config") -> SweepConfig:
    from mujoco_twin.names import SCENES
    from rat_hil.training.config import TrainConfig

    unknown = set(data) - {"sweep", "budget", "trainer"}
    _need(
        not unknown,
        f"{source}: unknown section(s) {sorted(unknown)}; expected [sweep], [budget], [trainer]",
    )
    sw = dict(data.get("sweep", {}))
    known = {"scenes", "seeds", "methods", "randomisation", "eval_episodes", "episode_ticks"}
    _need(not set(sw) - known, f"{source}: unknown key(s) in [sweep]: {sorted(set(sw) - known)}")
    scenes = list(sw.get("scenes", ["plane"]))
    bad = [s for s in scenes if s not in SCENES]
    _need(not bad, f"{source}: unknown scene(s) {bad}; choose from {list(SCENES)}")
    seeds = sw.get("seeds", [0])
    _need(
        isinstance(seeds, list) and seeds and all(isinstance(s, int) for s in seeds),
        f"{source}: [sweep] seeds must be a non-empty list of integers",
    )
    _need(len(set(seeds)) == len(seeds), f"{source}: duplicate seeds {seeds}")
    methods = list(sw.get("methods", list(METHODS)))
    bad = [m for m in methods if m not in METHODS]
    _need(not bad, f"{source}: unknown method(s) {bad}; choose from {list(METHODS)}")
    rnd = list(sw.get("randomisation", [NO_RANDOMISATION]))
    bad = [r for r in rnd if r not in RANDOMISATIONS]
    _need(
        not bad,
        f"{source}: unknown randomisation config(s) {bad}; this release has "
        f"{list(RANDOMISATIONS)} (the twin's nominal physics)",
    )
    budget = dict(data.get("budget", {}))
    _need("default" in budget, f"{source}: [budget] needs default = <ticks per trial>")
    bad = [k for k in budget if k != "default" and k not in METHODS]
    _need(not bad, f"{source}: [budget] has unknown method(s) {bad}")
    for k, v in budget.items():
        _need(
            isinstance(v, int) and v > 0,
            f"{source}: [budget] {k} must be a positive integer number of ticks, got {v!r}",
        )
    trainer = dict(data.get("trainer", {}))
    allowed = {f.name for f in fields(TrainConfig)} - {
        "terrain",
        "steps",
        "seed",
        "n_step",
        "obs_mode",
        "episode_ticks",
        "init_from",
    }  # the sweep sets these per trial
    bad = sorted(set(trainer) - allowed)
    _need(
        not bad,
        f"{source}: [trainer] key(s) {bad} are not TrainConfig settings a sweep "
        f"may change; allowed: {sorted(allowed)}",
    )
    cfg = SweepConfig(
        scenes,
        seeds,
        methods,
        rnd,
        budget,
        int(sw.get("eval_episodes", 20)),
        int(sw.get("episode_ticks", DEFAULT_EPISODE_TICKS)),
        trainer,
    )
    _need(cfg.eval_episodes >= 0, f"{source}: eval_episodes must be >= 0")
    _need(cfg.episode_ticks >= CLUSTER_N_STEP, f"{source}: episode_ticks is too small")
    for m in methods:  # a budget below one cluster would train nothing
        _need(cfg.ticks_for(m) >= CLUSTER_N_STEP, f"{source}: budget of {m} is too small")
    try:  # the trainer overrides must make a valid TrainConfig
        TrainConfig(**trainer)
    except (TypeError, ValueError) as exc:
        raise SweepConfigError(f"{source}: [trainer]: {exc}") from exc
    return cfg


def load(path: str | Path) -> SweepConfig:
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError as exc:
        raise SweepConfigError(f"{path}: no such sweep config") from exc
    except tomllib.TOMLDecodeError as exc:
        raise SweepConfigError(f"{path}: not valid TOML: {exc}") from exc
    return parse(data, str(path))
