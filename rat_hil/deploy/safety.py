"""Deployment safety, pure and I/O-free: the action filter, the fall detector, the ramps.

Everything here works in the policy's normalised action units (a in [-1, 1], q = a * pi/2) and
in clusters: the firmware holds one action for a whole cluster, so the host can only shape the
command at cluster boundaries. Limits that are stated per tick (the servo's speed) are turned
into per-cluster limits here, in one place (SafetyConfig.for_timing).

The chain (rat_hil.deploy.session runs it on every policy output, in this order):

    raw action -> NaN guard -> servo limits (clamp) -> soft-start blend -> change limit
    (per cluster) -> applied

- The raw action is the graph's output as it is (OnnxPolicy.act_raw): nothing clips it
  before the guard, so +inf cannot become +1.
- NaN guard: a non-finite entry (NaN, +-inf), or one far outside [-1, 1] (|a| >
  `wild_limit`, 2: a policy that returns 5 or 1e30 is broken, not eager; clamping it to +-1
  would run it at full deflection), is replaced by the last applied value of that servo (hold
  the pose); `nan_stop_after` consecutive clusters with such an output stop the run (a fault
  of the policy, issue 26).
- Servo limits: per-servo [low, high] in normalised units (default the full [-1, 1]); an
  entry outside them counts as `clamped`.
- Soft-start blend (`engage`): weight w in [0, 1] towards the neutral pose, after the clamp.
- Change limit: |applied - last applied| <= max_delta_per_tick * n_step per servo. The default
  per-tick limit is about twice the hobby servos' speed (0.1 s per 60 deg = 0.111 per tick
  at 60 Hz): it only removes jumps that the servo could not follow anyway (a full -1 -> +1
  swing is spread over two clusters) and so barely changes what a trained policy does.

Rest pose: the neutral pose (all servos at angle 0, a = 0) - the pose the firmware holds while
ARMED. Ramping there before disarming means the limp robot settles from a known, symmetric,
standing pose with its feet under the trunk rather than from mid-stride.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from mujoco_twin.names import DEFAULT_SERVO_SPEED
from rat_hil.core.cluster import ClusterState
from rat_hil.core.config import DEFAULT_N_STEP, DEFAULT_TICK_HZ, N_SERVOS
from rat_hil.core.reward import tilt_deg
from rat_hil.protocol.limits import MAX_DELTA_PER_TICK

#: The neutral pose (what ARMED holds) and the rest pose the exit ramp ends in.
NEUTRAL_POSE = np.zeros(N_SERVOS)
REST_POSE = NEUTRAL_POSE

#: Hobby servo speed (0.1 s per 60 deg, the twin's) in normalised units per second (a = q / (pi/2)).
SERVO_SPEED_PER_S = DEFAULT_SERVO_SPEED / (math.pi / 2)

# safety event names (counted in the deploy summary)
CLAMPED = "clamped"
RATE_LIMITED = "rate_limited"
NAN_REPLACED = "nan_replaced"
WILD_REPLACED = "out_of_range_replaced"


@dataclass(frozen=True)
class SafetyConfig:
    """Limits of the safety chain; build it with for_timing() to get the per-cluster numbers."""

    n_step: int = DEFAULT_N_STEP
    tick_hz: float = DEFAULT_TICK_HZ
    #: per-servo lower and upper limits, normalised (a); default the full range
    low: tuple[float, ...] = (-1.0,) * N_SERVOS
    high: tuple[float, ...] = (1.0,) * N_SERVOS
    #: largest change of a servo command per tick, normalised (about 2x the servo speed);
    #: default the firmware's own limit, so the host never asks for more than it accepts
    max_delta_per_tick: float = MAX_DELTA_PER_TICK
    #: stop when the trunk tilts more than this (deg) for `tilt_clusters` clusters in a row
    tilt_limit_deg: float = 45.0
    tilt_clusters: int = 2
    #: stop at once beyond this tilt (deg): the robot is on its side or upside down
    tilt_hard_deg: float = 75.0
    #: stop after this many consecutive clusters whose raw action had a non-finite value (or
    #: one beyond wild_limit)
    nan_stop_after: int = 3
    #: a raw action entry beyond +-this is a fault of the policy (held, as a non-finite one)
    wild_limit: float = 2.0
    #: host deadline per cluster: cluster state in -> next action out (s); default one tick,
    #: because a free-running firmware takes the next action at the next frame (see
    #: docs/deploy.md "Deadlines")
    deadline_s: float = 1.0 / DEFAULT_TICK_HZ

    def __post_init__(self) -> None:
        if self.n_step < 1 or self.tick_hz <= 0:
            raise ValueError("n_step must be >= 1 and tick_hz > 0")
        if len(self.low) != N_SERVOS or len(self.high) != N_SERVOS:
            raise ValueError(f"low and high need {N_SERVOS} values each")
        for lo, hi in zip(self.low, self.high, strict=True):
            if not (-1.0 <= lo <= 0.0 <= hi <= 1.0):
                # the neutral pose must be reachable: soft start and rest go there
                raise ValueError(
                    f"servo limits must satisfy -1 <= low <= 0 <= high <= 1, got [{lo}, {hi}]"
                )
        if not self.max_delta_per_tick > 0:
            raise ValueError("max_delta_per_tick must be positive")
        if not 0 < self.tilt_limit_deg <= self.tilt_hard_deg <= 180:
            raise ValueError("need 0 < tilt_limit_deg <= tilt_hard_deg <= 180")
        if self.tilt_clusters < 1 or self.nan_stop_after < 1:
            raise ValueError("tilt_clusters and nan_stop_after must be >= 1")
        if not self.deadline_s > 0:
            raise ValueError("deadline_s must be positive")
        if not self.wild_limit >= 1.0:
            raise ValueError("wild_limit must be >= 1 (the action range is [-1, 1])")

    @classmethod
    def for_timing(cls, n_step: int, tick_hz: float, **overrides: object) -> SafetyConfig:
        """The config for a robot's timing; the deadline defaults to one tick."""
        kw: dict[str, object] = {
            "n_step": int(n_step),
            "tick_hz": float(tick_hz),
            "deadline_s": 1.0 / float(tick_hz),
        }
        kw.update({k: v for k, v in overrides.items() if v is not None})
        limit = kw.get("tilt_limit_deg")
        if isinstance(limit, (int, float)) and limit > float(kw.get("tilt_hard_deg", 75.0)):  # type: ignore[arg-type]
            kw["tilt_hard_deg"] = limit  # a higher tilt limit raises the at-once limit with it
        return cls(**kw)  # type: ignore[arg-type]

    @property
    def cluster_s(self) -> float:
        return self.n_step / self.tick_hz

    @property
    def max_delta_per_cluster(self) -> float:
        """The change limit at a cluster boundary: per tick times the ticks of a cluster."""
        return self.max_delta_per_tick * self.n_step

    def seconds_to_clusters(self, seconds: float) -> int:
        return max(1, math.ceil(seconds / self.cluster_s - 1e-9))


@dataclass(frozen=True)
class FilterResult:
    action: np.ndarray  # the safe action to apply
    events: frozenset[str]  # CLAMPED, RATE_LIMITED, NAN_REPLACED, WILD_REPLACED
    nan_stop: bool = False  # too many non-finite outputs in a row: stop the run


@dataclass
class SafetyFilter:
    """raw policy action + last applied action -> safe action (see the module docstring)."""

    config: SafetyConfig
    nan_streak: int = 0
    counts: dict[str, int] = field(
        default_factory=lambda: {CLAMPED: 0, RATE_LIMITED: 0, NAN_REPLACED: 0, WILD_REPLACED: 0}
    )

    def __call__(
        self, raw: Sequence[float] | np.ndarray, last: np.ndarray, weight: float = 1.0
    ) -> FilterResult:
        """weight: the soft-start blend towards the neutral pose (1 = the policy alone)."""
        cfg = self.config
        last = np.asarray(last, np.float64)
        a = np.asarray(raw, np.float64).reshape(-1)
        events: set[str] = set()
        if a.shape != (N_SERVOS,):
            # a graph that returns the wrong width is a fault, not something to repair
            raise ValueError(f"policy action must have {N_SERVOS} values, got {a.shape}")
        bad = ~np.isfinite(a)
        with np.errstate(invalid="ignore"):
            wild = np.isfinite(a) & (np.abs(a) > cfg.wild_limit)
        if bad.any() or wild.any():
            a = np.where(bad | wild, last, a)
            events.update(e for e, m in ((NAN_REPLACED, bad), (WILD_REPLACED, wild)) if m.any())
            self.nan_streak += 1
        else:
            self.nan_streak = 0
        low, high = np.asarray(cfg.low), np.asarray(cfg.high)
        clamped = np.clip(a, low, high)
        if np.any(clamped != a):
            events.add(CLAMPED)
        if weight < 1.0:
            clamped = NEUTRAL_POSE + max(0.0, float(weight)) * (clamped - NEUTRAL_POSE)
        step = cfg.max_delta_per_cluster
        # the last applied action is inside the limits, so the result stays inside them too
        limited = np.clip(clamped, last - step, last + step)
        if np.any(limited != clamped):
            events.add(RATE_LIMITED)
        for e in events:
            self.counts[e] += 1
        return FilterResult(limited, frozenset(events), self.nan_streak >= cfg.nan_stop_after)


@dataclass
class FallDetector:
    """Tilt/fall stop from the cluster's mean quaternion (reward.tilt_deg, as in training)."""

    config: SafetyConfig
    streak: int = 0
    max_tilt_deg: float = 0.0

    def __call__(self, cluster: ClusterState) -> str:
        """ "" while upright; otherwise why the run must stop."""
        q = np.asarray(cluster.quat, np.float64)
        if not np.all(np.isfinite(q)) or float(np.linalg.norm(q)) < 1e-6:
            return "attitude unknown: the cluster quaternion is not finite or zero"
        tilt = tilt_deg(cluster)
        self.max_tilt_deg = max(self.max_tilt_deg, tilt)
        cfg = self.config
        if tilt > cfg.tilt_hard_deg:
            return f"fall: trunk tilted {tilt:.0f} deg (> {cfg.tilt_hard_deg:g} deg)"
        self.streak = self.streak + 1 if tilt > cfg.tilt_limit_deg else 0
        if self.streak >= cfg.tilt_clusters:
            return (
                f"tilt: trunk tilted {tilt:.0f} deg (> {cfg.tilt_limit_deg:g} deg for "
                f"{self.streak} clusters)"
            )
        return ""


def ramp(
    start: np.ndarray, end: np.ndarray, clusters: int, max_delta_per_cluster: float | None = None
) -> Iterator[np.ndarray]:
    """Actions that move linearly from `start` to `end` and end exactly at `end`.

    At least `clusters` steps; more if the change limit needs them (no step exceeds
    max_delta_per_cluster on any servo). `start` itself is not yielded.
    """
    a = np.asarray(start, np.float64)
    b = np.asarray(end, np.float64)
    if a.shape != b.shape:
        raise ValueError("start and end need the same shape")
    n = max(1, int(clusters))
    if max_delta_per_cluster is not None and max_delta_per_cluster > 0:
        dist = float(np.max(np.abs(b - a))) if a.size else 0.0
        n = max(n, math.ceil(dist / max_delta_per_cluster - 1e-12))
    for k in range(1, n + 1):
        yield b.copy() if k == n else a + (b - a) * (k / n)


def engage_weight(k: int, clusters: int) -> float:
    """Soft start: the policy's weight in cluster k (1-based) of a blend over `clusters`."""
    if clusters <= 0 or k >= clusters:
        return 1.0
    return max(0.0, k / clusters)


def engage(raw: np.ndarray, k: int, clusters: int, pose: np.ndarray = NEUTRAL_POSE) -> np.ndarray:
    """Soft start of the policy: blend from `pose` to the policy over `clusters` clusters.

    k = 1 is the first policy cluster; from k = clusters on the policy acts alone.
    """
    if clusters <= 0 or k >= clusters:
        return np.asarray(raw, np.float64)
    w = max(0.0, k / clusters)
    return np.asarray(pose, np.float64) + w * (np.asarray(raw, np.float64) - pose)
