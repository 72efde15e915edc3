"""Reading an excitation log for the fit, and every way one can be unusable (issue 30, item 5).

Each problem is a LogError whose message is one line naming the file and what is missing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rat_hil.core.config import N_FEET, N_SERVOS
from rat_hil.identify.excitation import EVENT, VERSION, Segment

#: the fewest excitation seconds a fit takes (the short sequence's steps and trot)
MIN_SECONDS = 8.0


class LogError(ValueError):
    """An excitation log that cannot be fitted; str() is one line."""


@dataclass
class ExcitationLog:
    path: Path
    robot_id: str
    n_step: int
    tick_hz: float
    #: ticks the robot stood at neutral before the first logged tick (reset and soft start)
    lead_in_ticks: int
    targets: np.ndarray  # (T, 8) applied servo targets, rad
    acc: np.ndarray  # (T, 3) m/s^2, IMU frame
    gyro: np.ndarray  # (T, 3) rad/s
    contact: np.ndarray  # (T, 4) 0/1
    #: the excitation's segments, their ticks counted from the first logged tick
    segments: tuple[Segment, ...]
    first_tick: int  # the excitation's first tick in the logged arrays
    length: str

    @property
    def ticks(self) -> int:
        return int(self.targets.shape[0])

    def truncated(self, seconds: float) -> ExcitationLog:
        """The log as if the excitation had stopped after `seconds` (error-vs-length study)."""
        n = self.first_tick + int(round(seconds * self.tick_hz))
        segs = tuple(
            s for s in self.segments if (s.start + s.clusters) * self.n_step + self.first_tick <= n
        )
        return ExcitationLog(
            self.path,
            self.robot_id,
            self.n_step,
            self.tick_hz,
            self.lead_in_ticks,
            self.targets[:n],
            self.acc[:n],
            self.gyro[:n],
            self.contact[:n],
            segs,
            self.first_tick,
            self.length,
        )

    def seconds(self) -> float:
        return (self.ticks - self.first_tick) / self.tick_hz


def _fail(path: Path, what: str) -> LogError:
    return LogError(f"{path}: {what}")


def load(
    path: str | Path, robot_id: str | None = None, seconds: float | None = None
) -> ExcitationLog:
    """Read and check one excitation log; robot_id (hex): refuse another robot's log;
    seconds: only the excitation's first this many seconds (a truncated log may do)."""
    from mcap.exceptions import McapError

    from calibration.file import parse_robot_id
    from rat_hil.deploy.telemetry import read_log

    p = Path(path)
    if not p.is_file():
        raise _fail(p, "no such log file")
    try:
        log = read_log(p)
    except (McapError, ValueError, OSError) as exc:
        raise _fail(p, f"not a readable MCAP telemetry log ({type(exc).__name__}: {exc})") from None
    run = log.metadata.get("rat_hil.run", {})
    robot = run.get("robot") if isinstance(run.get("robot"), dict) else {}
    logged_id = str(robot.get("robot_id", ""))
    if robot_id is not None:
        want = f"{parse_robot_id(robot_id):08x}"
        if not logged_id:
            raise _fail(
                p,
                f"the log names no robot id (expected {want}): not a log of "
                "`rat-hil identify --record`",
            )
        if f"{parse_robot_id(logged_id):08x}" != want:
            raise _fail(p, f"a log of robot {logged_id}, not of robot {want}")
    events = [e for e in log["/event"] if e.get("kind") == EVENT]
    if not events and log.truncation:
        raise _fail(
            p, f"truncated ({log.truncation}) before its excitation sequence began: record it again"
        )
    if not events:
        raise _fail(
            p,
            "no excitation sequence in it (no 'excitation' event: a deploy or run "
            "log?); record one with `rat-hil identify --port P --robot-id ID --record`",
        )
    data: dict[str, Any] = events[-1].get("data", {})
    if data.get("version") != VERSION:
        raise _fail(
            p,
            f"excitation version {data.get('version')!r}, this rat-hil fits "
            f"version {VERSION}; record it again",
        )
    n_step, tick_hz = int(data["n_step"]), float(data["tick_hz"])
    first_cluster = int(data.get("first_cluster", 1))
    segments = tuple(
        Segment(s["name"], s["kind"], int(s["start"]), int(s["clusters"]), dict(s.get("data", {})))
        for s in data["segments"]
    )
    want_clusters = int(data["clusters"])
    if seconds is not None:
        if seconds < MIN_SECONDS:
            raise _fail(
                p, f"--seconds {seconds:g} is too short to fit (at least {MIN_SECONDS:g} s)"
            )
        want_clusters = min(want_clusters, math.ceil(seconds * tick_hz / n_step - 1e-9))
    ticks = [t for t in log["/tick"] if t.get("episode", 0) == events[-1].get("episode", 0)]
    if not ticks:
        raise _fail(p, "no per-tick telemetry (/tick): record with tick telemetry on")
    ids = np.array([int(t["cluster_id"]) for t in ticks])
    clusters = np.array([int(t["cluster"]) for t in ticks])
    # the ticks must be contiguous: every cluster's n_step ticks, cluster ids consecutive
    uniq, counts = np.unique(ids, return_counts=True)
    gaps = np.flatnonzero(np.diff(uniq) != 1)
    short = uniq[counts != n_step]
    if gaps.size or short.size:
        where = (
            f"cluster {uniq[gaps[0]] + 1} is missing"
            if gaps.size
            else f"cluster {short[0]} has {counts[counts != n_step][0]} of {n_step} ticks"
        )
        raise _fail(
            p,
            f"the per-tick telemetry has a gap ({where}): a lossy link? the fit replays every tick",
        )
    have = int(np.sum((clusters >= first_cluster) & (clusters < first_cluster + want_clusters)))
    have_clusters = have // n_step
    trunc = f"truncated ({log.truncation}): " if log.truncation else ""
    if have_clusters < want_clusters:
        seconds = have_clusters * n_step / tick_hz
        what = (
            f"{trunc}the excitation stops after {have_clusters} of its {want_clusters} "
            f"clusters ({seconds:.1f} s)"
        )
        if seconds < MIN_SECONDS:
            raise _fail(p, f"{what}: too short to fit (at least {MIN_SECONDS:g} s)")
        raise _fail(
            p, f"{what}: record it again (or fit only what it has, with --seconds {int(seconds)})"
        )
    first = int(np.flatnonzero(clusters == first_cluster)[0])
    if want_clusters * n_step / tick_hz < MIN_SECONDS:
        raise _fail(
            p,
            f"the excitation is {want_clusters * n_step / tick_hz:.1f} s: too short "
            f"to fit (at least {MIN_SECONDS:g} s)",
        )

    def arr(key: str, n: int) -> np.ndarray:
        a = np.array([t[key] for t in ticks], dtype=float)
        if a.shape != (len(ticks), n) or not np.isfinite(a).all():
            raise _fail(p, f"the per-tick {key} is not {n} finite numbers on every tick")
        return a

    segs = tuple(Segment(s.name, s.kind, s.start, s.clusters, s.data) for s in segments)
    out = ExcitationLog(
        path=p,
        robot_id=logged_id,
        n_step=n_step,
        tick_hz=tick_hz,
        lead_in_ticks=int(ids[0]) * n_step,
        targets=arr("servo_targets", N_SERVOS),
        acc=arr("acc", 3),
        gyro=arr("gyro", 3),
        contact=arr("contact", N_FEET),
        segments=segs,
        first_tick=first,
        length=str(data.get("length", "")),
    )
    return out if seconds is None else out.truncated(seconds)
