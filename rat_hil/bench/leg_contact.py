"""Where the ground force goes: foot vs other leg parts, foot slip, hip speed, in a policy's gait.

    python -m rat_hil.bench.leg_contact [--policy rat_hil/policies/plane.onnx] [--terrain plane]
        [--episodes 5] [--legs legacy,realistic] [--profile legacy] [--episode-ticks 2000]
        [--json out.json]

Per tick (after its last physics substep) of every episode: the normal force of every contact
between a robot geom and the terrain, split into the feet (the geoms the foot sensors see:
Twin.foot_geoms) and everything else; the tangential speed of the contact point of every
loaded foot (normal force above the contact threshold); every hip joint's speed against the
servo's rated no-load speed. `--legs` compares the leg geometries (TwinParams.legs) under the
same policy and episode seeds; every other twin parameter is the `--profile`'s (legacy: the
twin the shipped policies were trained on; realistic: the MG90S-class servo too).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from mujoco_twin.params import MG90S_NO_LOAD_SPEED, PROFILES
from mujoco_twin.twin import TickBlock
from rat_hil.core.config import DEFAULT_EVAL_SEED

DEFAULT_POLICY = Path("rat_hil/policies/plane.onnx")


@dataclass
class LegContactStats:
    profile: str
    legs: str
    episodes: int
    ticks: int
    successes: int
    mean_forward_velocity_cm_s: float
    #: share of the summed ground normal force through non-foot geoms (0..1)
    non_foot_force_share: float
    #: the same, per robot geom name (share of the total ground normal force)
    force_share_by_geom: dict[str, float]
    #: median / 90th percentile tangential speed of loaded feet's contact points (m/s)
    foot_slip_median_m_s: float
    foot_slip_p90_m_s: float
    #: share of (tick, hip) samples above the servo's rated no-load speed
    hip_over_rated_share: float
    hip_speed_p95_rad_s: float

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


class _TickRecorder:
    """Reads a twin's contacts after each tick (wraps Twin.step_tick on the instance, and
    Twin.step_ticks, whose one mujoco.rollout call per cluster shows no tick's contacts, by
    the tick-by-tick path it equals bit for bit)."""

    def __init__(self, twin: Any) -> None:
        m = twin.model
        self.twin = twin
        robot = set(np.flatnonzero(m.body_rootid == m.body("trunk").id).tolist())
        self.robot_geom = np.isin(m.geom_bodyid, list(robot))
        self.hip_dadr = np.array(
            [m.jnt_dofadr[m.joint(f"{leg}_hip").id] for leg in ("fl", "fr", "rl", "rr")]
        )
        self.force_by_geom = np.zeros(m.ngeom)
        self.slip: list[float] = []
        self.hip: list[np.ndarray] = []
        self.ticks = 0
        self._step = twin.step_tick
        self._f6 = np.zeros(6)
        self._jacp = np.zeros((3, m.nv))
        twin.step_tick = self.step_tick
        twin.step_ticks = self.step_ticks

    def step_ticks(self, n_ticks: int, runner: Any = None) -> TickBlock:
        samples = []
        for _ in range(n_ticks):
            self.step_tick()
            samples.append(self.twin.read_sample())
        fields = {
            f.name: np.array([getattr(r, f.name) for r in samples])
            for f in dataclasses.fields(TickBlock)
            if getattr(samples[0], f.name) is not None
        }
        return TickBlock(**fields)

    def step_tick(self) -> None:
        self._step()
        twin = self.twin
        m, d = twin.model, twin.data
        feet = set(twin.foot_geoms.tolist())
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            if self.robot_geom[g1] == self.robot_geom[g2]:
                continue  # robot-robot never happens; terrain-terrain is not the robot's
            g = g1 if self.robot_geom[g1] else g2
            mujoco.mj_contactForce(m, d, i, self._f6)
            fn = float(self._f6[0])
            self.force_by_geom[g] += fn
            if g in feet and fn > twin.contact_threshold_n:
                mujoco.mj_jac(m, d, self._jacp, None, c.pos, int(m.geom_bodyid[g]))
                v = self._jacp @ d.qvel
                n = c.frame[:3]
                self.slip.append(float(np.linalg.norm(v - np.dot(v, n) * n)))
        self.hip.append(np.abs(d.qvel[self.hip_dadr]))
        self.ticks += 1


def measure(
    policy: Path,
    terrain: str,
    legs: str,
    episodes: int,
    seed: int,
    episode_ticks: int | None = None,
    profile: str = "legacy",
) -> LegContactStats:
    """A policy's gait on the twin profile `profile` with leg geometry `legs`."""
    from rat_hil.policy.runtime import OnnxPolicy
    from rat_hil.sim.env import RatEnv
    from rat_hil.sim.evaluation import policy_env_kwargs
    from rat_hil.sim.runner import run_episode

    kwargs: dict[str, Any] = policy_env_kwargs(policy)
    if episode_ticks is not None:
        kwargs["episode_ticks"] = episode_ticks
    env = RatEnv(terrain, twin_params=replace(PROFILES[profile], legs=legs), **kwargs)
    twin = env.robot.twin  # type: ignore[attr-defined]
    rec = _TickRecorder(twin)
    controller = OnnxPolicy(policy)
    successes, speeds = 0, []
    try:
        for i in range(episodes):
            s = run_episode(env, controller, seed + i, episode=i)
            successes += int(s.success)
            speeds.append(s.mean_forward_velocity_cm_s)
    finally:
        env.close()
    m = twin.model
    total = float(rec.force_by_geom.sum())
    feet = twin.foot_geoms
    foot = float(rec.force_by_geom[feet].sum())
    by_geom = {
        m.geom(g).name: float(rec.force_by_geom[g] / total)
        for g in np.flatnonzero(rec.force_by_geom > 0)
    }
    hip = np.concatenate(rec.hip) if rec.hip else np.zeros(1)
    slip = np.array(rec.slip) if rec.slip else np.full(1, math.nan)
    return LegContactStats(
        profile=profile,
        legs=legs,
        episodes=episodes,
        ticks=rec.ticks,
        successes=successes,
        mean_forward_velocity_cm_s=float(np.mean(speeds)),
        non_foot_force_share=1.0 - foot / total if total > 0 else math.nan,
        force_share_by_geom=dict(sorted(by_geom.items(), key=lambda kv: -kv[1])),
        foot_slip_median_m_s=float(np.median(slip)),
        foot_slip_p90_m_s=float(np.percentile(slip, 90)),
        hip_over_rated_share=float(np.mean(hip > MG90S_NO_LOAD_SPEED)),
        hip_speed_p95_rad_s=float(np.percentile(hip, 95)),
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--policy", type=Path, default=DEFAULT_POLICY)
    ap.add_argument("--terrain", default="plane")
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--seed", type=int, default=DEFAULT_EVAL_SEED)
    ap.add_argument("--legs", default="legacy,realistic")
    ap.add_argument("--profile", default="legacy", choices=sorted(PROFILES))
    ap.add_argument("--episode-ticks", type=int, default=None)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    rows = []
    for legs in args.legs.split(","):
        t0 = time.perf_counter()
        st = measure(
            args.policy,
            args.terrain,
            legs,
            args.episodes,
            args.seed,
            args.episode_ticks,
            args.profile,
        )
        rows.append(st.as_dict())
        print(
            f"profile={args.profile} legs={legs}: {st.successes}/{st.episodes} success, "
            f"{st.mean_forward_velocity_cm_s:.1f} cm/s, non-foot force "
            f"{100 * st.non_foot_force_share:.1f} %, foot slip median "
            f"{100 * st.foot_slip_median_m_s:.1f} cm/s (p90 {100 * st.foot_slip_p90_m_s:.1f}),"
            f" hips over {MG90S_NO_LOAD_SPEED:.2f} rad/s {100 * st.hip_over_rated_share:.1f} %"
            f" ({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )
        top = list(st.force_share_by_geom.items())[:8]
        print("   by geom: " + ", ".join(f"{k} {100 * v:.1f} %" for k, v in top), flush=True)
    if args.json is not None:
        out = {
            "policy": str(args.policy),
            "terrain": args.terrain,
            "seed": args.seed,
            "profile": args.profile,
            "rows": rows,
        }
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
