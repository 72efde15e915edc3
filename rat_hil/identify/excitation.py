"""The excitation procedure of `rat-hil identify --record` (issue 30, item 1; docs/identify.md).

A robot with PWM servos has no position feedback: the evidence for a fit is what its IMU and
foot sensors show while it runs known commands. The sequence, on flat floor, in this order:

1. **stand**: neutral pose, still (the IMU's standing reading: the trunk's tilt, the noise);
2. **steps**: the servos of a pattern step together from neutral and back; patterns "reels"
   (all knees: the trunk bobs), "pitch" (front knees against rear), "roll" (left against
   right), "hips" (all hips: the trunk surges); small steps (0.005-0.03, normalised: through
   the dead band) on reels and pitch, large ones (reels and pitch +-0.15 and +-0.4, roll up to
   +-0.3, hips up to +-0.15: the servo's stiffness, speed and torque, and the latency, from the
   response's shape and onset);
3. **chirps**: reels, then pitch, swept sinusoidally 0.5 -> 5 Hz at amplitude 0.1 (the
   trunk's resonance on its legs: stiffness against mass);
4. **gaits**: the open-loop trot (rat_hil.policy.gait.TrotGait) at 0.6, 1.0 and 1.5 Hz with its
   amplitudes x0.4, x0.3, x0.25 (contact timing, duty factors, stride frequency: legs,
   friction, mass distribution);
5. **stand** again.

The commands are servo angles at the tick rate, held for the robot's N_step ticks each (the
Robot interface holds one action per cluster: on the robot's usual N_step = 5 the sequence
changes every 83 ms; a SimRobot or a link configured to N_step = 1 follows it tick by tick). No
change exceeds 0.4 (normalised) from one cluster to the next, below the safety chain's change
limit (rat_hil/deploy/safety.py: 0.2 per tick), and the trunk stays within a few degrees of
level, so the safety filter passes every command unchanged. It runs only through the Robot
interface, inside deploy's session (soft start, safety filter, fall stop, exit ramp, disarm, MCAP
log as `rat-hil deploy --log` writes it): on a SimRobot in-process, on a robot or a SITL over
its link.
The log carries an `excitation` event with the segment table, which `rat-hil identify LOG`
needs to find the sequence in it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rat_hil.core.config import DEFAULT_N_STEP, DEFAULT_TICK_HZ, N_SERVOS

#: the version of the sequence (in the log's excitation event); a fit refuses other versions
VERSION = 1
EVENT = "excitation"
#: the step patterns, normalised per servo (fl_hip, fl_reel, fr_hip, fr_reel, rl_hip, ...)
PATTERNS: dict[str, tuple[float, ...]] = {
    "reels": (0, 1, 0, 1, 0, 1, 0, 1),
    "pitch": (0, 1, 0, 1, 0, -1, 0, -1),
    "roll": (0, 1, 0, -1, 0, 1, 0, -1),
    "hips": (1, 0, 1, 0, 1, 0, 1, 0),
}
#: the small steps (normalised; 0.005 = 0.45 deg): a staircase through the dead bands of
#: hobby servos (0.45-1 deg) and beyond, finer on the reels
SMALL_STEPS: dict[str, tuple[float, ...]] = {
    "reels": (0.005, 0.01, 0.015, 0.02, 0.025, 0.03),
    "pitch": (0.01, 0.02, 0.03),
}
SHORT_SMALL_STEPS = (0.02, 0.03)
#: the large steps of each pattern: what tilts the trunk most (hips, roll) steps least, so
#: that the mystery twins' trunks stay within the session's tilt limit
LARGE_STEPS: dict[str, tuple[float, ...]] = {
    "reels": (0.15, 0.4),
    "pitch": (0.15, 0.4),
    "roll": (0.15, 0.3),
    "hips": (0.1, 0.15),
}
CHIRP_HZ = (0.5, 5.0)
CHIRP_AMPLITUDE = 0.1
#: (stride frequency Hz, amplitude scale) of the open-loop trots
GAITS = ((0.6, 0.4), (1.0, 0.3), (1.5, 0.25))
#: the largest change of one command to the next (normalised), far below the safety limit
MAX_CHANGE = 0.4


@dataclass(frozen=True)
class Segment:
    name: str
    kind: str  # stand, step, chirp, gait
    start: int  # first cluster of the excitation (0 = its first action)
    clusters: int
    data: dict[str, Any] = field(default_factory=dict)

    def ticks(self, n_step: int) -> tuple[int, int]:
        """[first, last) tick of the segment from the excitation's first tick."""
        return self.start * n_step, (self.start + self.clusters) * n_step


@dataclass(frozen=True)
class Excitation:
    actions: np.ndarray  # (clusters, 8), normalised: one per cluster
    segments: tuple[Segment, ...]
    n_step: int
    tick_hz: float
    length: str

    @property
    def clusters(self) -> int:
        return int(self.actions.shape[0])

    @property
    def seconds(self) -> float:
        return self.clusters * self.n_step / self.tick_hz

    def event_data(self) -> dict[str, Any]:
        return {
            "version": VERSION,
            "n_step": self.n_step,
            "tick_hz": self.tick_hz,
            "length": self.length,
            "clusters": self.clusters,
            "segments": [dataclasses.asdict(s) for s in self.segments],
        }


def excitation(
    n_step: int = DEFAULT_N_STEP, tick_hz: float = DEFAULT_TICK_HZ, length: str = "full"
) -> Excitation:
    """The sequence for a robot of this timing. `length` "full" (about 45 s: everything
    above) or "short" (about 12 s: stand, the reels and pitch steps and one trot; for tests
    and quick checks)."""
    from rat_hil.policy.gait import TrotGait

    if length not in ("full", "short"):
        raise ValueError(f"length must be 'full' or 'short', got {length!r}")
    cluster_s = n_step / tick_hz
    rows: list[np.ndarray] = []
    segs: list[Segment] = []

    def n_of(seconds: float) -> int:
        return max(1, round(seconds / cluster_s))

    def add(name: str, kind: str, block: np.ndarray, **data: Any) -> None:
        segs.append(Segment(name, kind, len(rows), len(block), data))
        rows.extend(np.asarray(block, float))

    def hold(value: np.ndarray, seconds: float) -> np.ndarray:
        return np.repeat(value[None, :], n_of(seconds), axis=0)

    zero = np.zeros(N_SERVOS)
    full = length == "full"
    add("stand", "stand", hold(zero, 2.0 if full else 1.0))
    patterns = ("reels", "pitch", "roll", "hips") if full else ("reels", "pitch")
    for pat in patterns:
        p = np.array(PATTERNS[pat], float)
        if pat in ("reels", "pitch"):
            for a in SMALL_STEPS[pat] if full else SHORT_SMALL_STEPS:
                add(
                    f"{pat}_step_{a:g}",
                    "step",
                    np.vstack([hold(a * p, 0.3), hold(zero, 0.3)]),
                    pattern=pat,
                    amplitude=a,
                )
        for a in LARGE_STEPS[pat]:
            for sign in (1.0, -1.0):
                add(
                    f"{pat}_step_{sign * a:+g}",
                    "step",
                    np.vstack([hold(sign * a * p, 0.4), hold(zero, 0.4)]),
                    pattern=pat,
                    amplitude=sign * a,
                )
    if full:
        for pat in ("reels", "pitch"):
            p = np.array(PATTERNS[pat], float)
            n = n_of(5.0)
            t = np.arange(n) * cluster_s
            f0, f1 = CHIRP_HZ
            phase = 2 * math.pi * (f0 * t + (f1 - f0) * t**2 / (2 * t[-1]))  # linear sweep
            env = np.minimum(1.0, np.minimum(t, t[-1] - t) / 0.3)  # fade in and out
            add(
                f"{pat}_chirp",
                "chirp",
                (CHIRP_AMPLITUDE * env * np.sin(phase))[:, None] * p,
                pattern=pat,
                f0=f0,
                f1=f1,
            )
    for freq, scale in GAITS if full else GAITS[:1]:
        base = TrotGait()
        g = dataclasses.replace(
            base,
            frequency=freq,
            **{
                k: getattr(base, k) * scale
                for k in (
                    "hip_amplitude_front",
                    "hip_amplitude_rear",
                    "hip_offset_front",
                    "hip_offset_rear",
                    "reel_swing_front",
                    "reel_swing_rear",
                    "reel_stance_front",
                    "reel_stance_rear",
                )
            },
        )
        n = n_of(4.0 if full else 3.0)
        t = np.arange(n) * cluster_s
        block = g.at(t)
        block[-n_of(0.4) :] *= np.linspace(1.0, 0.0, n_of(0.4))[:, None]  # back to neutral
        add(f"trot_{freq:g}hz", "gait", block, frequency=freq, scale=scale)
    add("stand_end", "stand", hold(zero, 1.0))
    actions = np.asarray(rows)
    steps = np.abs(np.diff(np.vstack([zero, actions, zero]), axis=0)).max()
    assert steps <= MAX_CHANGE + 1e-9, steps  # the safety filter must pass it unchanged
    return Excitation(actions, tuple(segs), n_step, tick_hz, length)


class ExcitationPilot:
    """The session's source of actions (rat_hil.deploy.pilot.Pilot): the excitation, cluster by
    cluster, through the safety filter like a policy's actions."""

    def __init__(self, length: str = "full", expect_robot: str | None = None) -> None:
        self.name = "excitation"
        self.length = length
        self.expect_robot = expect_robot  # hex: refuse before arming another robot
        self.exc: Excitation | None = None
        self._k = 0

    def load_file(self, s: Any) -> None:
        s.report.policy = f"excitation v{VERSION} ({self.length})"

    def check(self, s: Any, info: Any) -> None:
        from rat_hil.core.exits import EXIT_CONTRACT, DeployError

        if self.expect_robot is not None and info.robot_id != self.expect_robot:
            raise DeployError(
                EXIT_CONTRACT,
                f"refused before arming: the robot on {s.opt.port} "
                f"is robot {info.robot_id or '(no id)'}, not {self.expect_robot}",
                "robot mismatch",
            )
        self.exc = excitation(int(info.n_step), float(info.tick_hz), self.length)
        s.opt.clusters = self.exc.clusters  # the session ends with the sequence
        s.controller = None

    def dry_run(self, s: Any) -> None:
        s.say(
            f"identify: dry run: the {self.length} excitation is {self.exc.clusters} "  # type: ignore[union-attr]
            "clusters; not armed"
        )

    def warm_up(self, s: Any) -> None:
        pass

    def begin(self, s: Any) -> None:
        assert self.exc is not None
        self._k = 0
        s._event(
            EVENT,
            f"excitation v{VERSION}, {self.exc.clusters} clusters",
            sync=True,
            first_cluster=s.report.clusters + 1,
            **self.exc.event_data(),
        )

    def act(self, s: Any, obs: np.ndarray) -> tuple[np.ndarray, float]:
        from rat_hil.deploy.safety import engage_weight

        assert self.exc is not None
        raw = self.exc.actions[min(self._k, self.exc.clusters - 1)]
        self._k += 1
        result = s.filter(raw, s._last_applied, engage_weight(self._k, 0))
        if result.events:  # the sequence is made to pass: say so in the log if it did not
            s._event(
                "safety",
                ",".join(sorted(result.events)),
                cluster=s._k + 1,
                raw=raw,
                applied=result.action,
            )
        return result.action, 0.0

    def after_step(self, s: Any) -> None:
        pass

    def end(self, s: Any) -> bool:
        return True

    def summarise(self, s: Any) -> None:
        s.report.extra = {"excitation_clusters": self._k}  # type: ignore[attr-defined]


def sim_robot(
    params: Any = None,
    robot_id: str = "00000000",
    *,
    estimated: bool = True,
    n_step: int = DEFAULT_N_STEP,
    seed: int = 0,
) -> Any:
    """A SimRobot on the plane with these twin parameters, reporting `robot_id`; with
    `estimated` its ticks carry the IMU model's readings (noise, residual bias), as a robot's
    telemetry does, instead of the twin's exact sensors."""
    from rat_hil.core.config import TimingConfig
    from rat_hil.robot.sim import SimRobot

    robot = SimRobot(
        "plane",
        TimingConfig(n_step=n_step, obs_mode="estimated" if estimated else "mean"),
        twin_params=params,
    )
    robot._info = dataclasses.replace(robot.info, robot_id=robot_id)
    return robot


def record(
    log: str | Path,
    *,
    robot: Any = None,
    port: str | None = None,
    length: str = "full",
    seed: int | None = 0,
    say: Any = None,
    expect_robot: str | None = None,
    **options: Any,
) -> Any:
    """Run the excitation through deploy's session on `robot` (in-process, e.g. sim_robot())
    or on the robot behind `port`, logging it to `log`; `expect_robot` (hex): refuse another
    robot before arming. `options`: more DeployOptions. Returns the DeployReport."""
    from rat_hil.deploy.session import DeployOptions, DeploySession

    opt = DeployOptions(
        policy=None, port=port or "sim", log=Path(log), seed=seed, engage_s=0.0, **options
    )
    session = DeploySession(
        opt,
        say=say or (lambda text: None),
        robot=robot,
        pilot=ExcitationPilot(length, expect_robot),
    )
    return session.run()
