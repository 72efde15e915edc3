"""The paper's Table 2: success rate, mean episode reward and mean forward velocity of a
policy over N evaluation episodes on one terrain (docs/learning.md defines success).

Reuses rat_hil.sim.runner.run_episode, so an evaluation episode is exactly a `rat-hil run`
episode with the same seed. The env is built with the policy's own contract (N_step, obs
mode, tick rate from its ONNX metadata), so ablation policies are evaluated on the env they
were trained on. No torch here.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rat_hil.core.config import DEFAULT_EVAL_SEED, PROFILE_KEY
from rat_hil.core.provenance import physics_versions, portable_path
from rat_hil.sim.runner import EpisodeSummary, run_episode

SUCCESS_DEFINITION = (
    "the trunk reaches the scene's end mark (mujoco_twin, x >= end_mark_x) within the "
    "episode (E_ts ticks) without a trap (no foot on the ground for 0.5 s) or a fall "
    "(trunk tilt > 60 deg)"
)


@dataclass
class EvaluationResult:
    terrain: str
    policy: str
    seed: int
    episodes: list[EpisodeSummary] = field(default_factory=list)
    #: the physics the episodes ran on (MuJoCo's release changes the numbers)
    versions: dict[str, str] = field(default_factory=physics_versions)

    @property
    def success_rate(self) -> float:
        return float(np.mean([e.success for e in self.episodes])) if self.episodes else 0.0

    @property
    def mean_episode_reward(self) -> float:
        return float(np.mean([e.episode_reward for e in self.episodes]))

    @property
    def mean_forward_velocity_cm_s(self) -> float:
        return float(np.mean([e.mean_forward_velocity_cm_s for e in self.episodes]))

    def as_dict(self, *, with_episodes: bool = True) -> dict[str, Any]:
        d: dict[str, Any] = {
            "terrain": self.terrain,
            "policy": self.policy,
            "n_episodes": len(self.episodes),
            "first_seed": self.seed,
            "success_rate": self.success_rate,
            "mean_episode_reward": self.mean_episode_reward,
            "mean_forward_velocity_cm_s": self.mean_forward_velocity_cm_s,
            "std_forward_velocity_cm_s": float(
                np.std([e.mean_forward_velocity_cm_s for e in self.episodes])
            ),
            "terminations": {
                t: sum(e.termination == t for e in self.episodes)
                for t in sorted({e.termination for e in self.episodes})
            },
            "success_definition": SUCCESS_DEFINITION,
            "mujoco_version": self.versions.get("mujoco", ""),
            # each episode's outcome, so that a recorded evaluation can be checked on a few
            # of its seeds (tests/test_recorded_evaluations.py) without running all of them
            "outcomes": [
                {
                    "seed": e.seed,
                    "termination": e.termination,
                    "forward_distance_m": round(e.forward_distance_m, 6),
                }
                for e in self.episodes
            ],
        }
        if with_episodes:
            d["episodes"] = [e.as_dict() for e in self.episodes]
        return d


def policy_profile(meta: Mapping[str, str]) -> str:
    """The twin profile an ONNX policy's metadata records (rat-hil train --profile); legacy
    when absent. Raises PolicyLoadError for a name mujoco_twin.params.PROFILES lacks."""
    from mujoco_twin.params import PROFILES
    from rat_hil.policy.runtime import PolicyLoadError
    from rat_hil.sim.profile import is_profile_name

    profile = meta.get(PROFILE_KEY, "legacy")
    if profile not in PROFILES and not is_profile_name(profile):  # robot:<id>@<hash>: --twin
        raise PolicyLoadError(
            f"{PROFILE_KEY} {profile!r} in the metadata is not one of {', '.join(PROFILES)}"
        )
    return profile


def twin_env_kwargs(profile: str) -> dict[str, Any]:
    """RatEnv's twin_params and estimator_params for a twin profile given on the command line
    (--profile, --twin) or trained on: both keys set, so that they replace what a policy's
    own profile gave. A robot's profile (robot:<id>@<hash>) gives the estimated observation
    its servo model and leg table (the robot's firmware once deploy --twin uploaded them);
    a twin variant (legacy, realistic) the shipped estimator (None), as a robot without a
    profile runs it. ProfileError for an unknown one."""
    from rat_hil.sim.profile import by_name, is_profile_name, profile_params

    return {
        "twin_params": profile_params(profile),
        "estimator_params": by_name(profile).estimator_params()
        if is_profile_name(profile)
        else None,
    }


def profile_env_kwargs(profile: str) -> dict[str, Any]:
    """RatEnv keyword arguments of a twin profile: none for legacy (the env's default twin).
    A robot's profile (robot:<id>@<hash>) comes from this host's store (ProfileError) and
    also gives the estimated observation its servo model and leg table (if fitted): the
    robot's firmware estimator once deploy --twin uploaded them (TwinProfile.estimator_params).
    A twin variant (realistic) keeps the shipped estimator, as a robot without a profile."""
    if profile == "legacy":
        return {}
    out = twin_env_kwargs(profile)
    if out["estimator_params"] is None:
        del out["estimator_params"]
    return out


def policy_env_kwargs(policy_path: str | Path) -> dict[str, Any]:
    """n_step, obs_mode and tick_hz from an ONNX policy's contract (env defaults if absent),
    and the twin profile it was trained on (policy_profile)."""
    import onnx

    from rat_hil.core.contract import PolicyContract
    from rat_hil.policy.runtime import PolicyLoadError

    try:
        model = onnx.load(str(policy_path), load_external_data=False)
    except Exception as exc:  # noqa: BLE001 - protobuf DecodeError, OSError, ...
        raise PolicyLoadError(f"{policy_path}: not a loadable ONNX model ({exc})") from exc
    meta = {p.key: p.value for p in model.metadata_props}
    contract = PolicyContract.from_metadata(meta)
    kwargs = contract.env_kwargs() if contract is not None else {}
    return {**kwargs, **profile_env_kwargs(policy_profile(meta))}


def _episode_task(args: tuple[str, str, dict[str, Any], int]) -> EpisodeSummary:
    policy_path, terrain, env_kwargs, seed = args
    from rat_hil.policy.runtime import OnnxPolicy
    from rat_hil.sim.env import RatEnv

    env = RatEnv(terrain, **env_kwargs)
    try:
        return run_episode(env, OnnxPolicy(policy_path), seed)
    finally:
        env.close()


def evaluate(
    policy_path: str | Path,
    terrain: str,
    episodes: int = 50,
    seed: int = DEFAULT_EVAL_SEED,
    *,
    workers: int = 1,
    env_kwargs: dict[str, Any] | None = None,
    on_episode: Callable[[EpisodeSummary], None] | None = None,
) -> EvaluationResult:
    """Run `episodes` episodes with seeds seed, seed+1, ...; results do not depend on workers."""
    # The policy's contract first; explicit env_kwargs (e.g. a shorter episode) on top.
    kwargs = {**policy_env_kwargs(policy_path), **(env_kwargs or {})}
    result = EvaluationResult(terrain, portable_path(policy_path), seed)
    seeds = [seed + i for i in range(episodes)]
    if workers <= 1:
        from rat_hil.policy.runtime import OnnxPolicy
        from rat_hil.sim.env import RatEnv

        env = RatEnv(terrain, **kwargs)
        controller = OnnxPolicy(policy_path)
        try:
            for i, s in enumerate(seeds):
                summary = run_episode(env, controller, s, episode=i)
                result.episodes.append(summary)
                if on_episode is not None:
                    on_episode(summary)
        finally:
            env.close()
        return result
    tasks = [(str(policy_path), terrain, kwargs, s) for s in seeds]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for summary in pool.map(_episode_task, tasks):  # map keeps the seed order
            result.episodes.append(summary)
            if on_episode is not None:
                on_episode(summary)
    return result
