"""Telemetry logs: MCAP files with JSON messages, viewable in Foxglove, that survive a kill.

Why MCAP: it is the log container of ROS 2 and Foxglove, self-describing (every channel
carries its JSON schema), append-only with CRC-checked chunks, and readable sequentially up to
the last complete record, so a log cut off by a crash keeps everything before the cut. The
alternatives were weaker here: a ROS bag needs ROS, HDF5 and Parquet files are unreadable
until closed, and CSV/JSON lines have no schema and no standard viewer.

Channels (JSON Schema in docs/telemetry.md and SCHEMAS below):
    /tick     one per servo tick: sensor sample and applied servo targets
    /cluster  one per time cluster: the cluster state, reward, flags, the state s_t
    /action   one per cluster: the state the controller saw and the action it returned
    /timing   one per cluster: controller, step and period times (and deadline use)
    /event    run and episode start/end, errors, warnings, anything irregular

Durability: the writer finishes the MCAP chunk in progress and flushes it to the OS after
every cluster (and every event) unless `flush_interval_s` asks for less often. A SIGKILL
therefore loses at most the records since the last flush: the cluster in progress (by
default) and the file's closing summary (the index, which readers do not need; `recover()`
rewrites a complete file). A power cut may also lose what the OS had not yet written to disk:
events are fsync-ed when `fsync_events` is set.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from rat_hil.core.config import N_SERVOS, STATE_SIZE

#: Profile string of rat-hil logs (MCAP header).
PROFILE = "rat-hil"
LIBRARY = "rat-hil telemetry"
SCHEMA_VERSION = 1

_VEC = {"type": "array", "items": {"type": ["number", "null"]}}
_INT = {"type": "integer"}
_NUM = {"type": ["number", "null"]}


def _vec(n: int, doc: str) -> dict[str, Any]:
    return {**_VEC, "minItems": n, "maxItems": n, "description": doc}


def _obj(title: str, props: dict[str, Any], doc: str) -> dict[str, Any]:
    return {"title": title, "description": doc, "type": "object", "properties": props}


_COMMON = {"episode": _INT, "t": {**_NUM, "description": "log clock, s"}}
#: topic -> JSON Schema of its messages.
SCHEMAS: dict[str, dict[str, Any]] = {
    "/tick": _obj(
        "rat_hil.Tick",
        {
            **_COMMON,
            "cluster": _INT,
            "cluster_id": _INT,
            "tick": _INT,
            "acc": _vec(3, "m/s^2, IMU frame"),
            "gyro": _vec(3, "rad/s"),
            "vel": _vec(3, "m/s"),
            "quat": _vec(4, "w, x, y, z"),
            "foot_force": _vec(4, "N, FL FR RL RR"),
            "contact": _vec(4, "0/1"),
            "servo_targets": _vec(N_SERVOS, "applied servo targets, rad"),
        },
        "One servo tick: the sensor sample and the applied servo targets.",
    ),
    "/cluster": _obj(
        "rat_hil.Cluster",
        {
            **_COMMON,
            "cluster": {**_INT, "description": "index within the episode (1 = first step)"},
            "cluster_id": _INT,
            "vel": _vec(3, "cluster mean, m/s"),
            "gyro": _vec(3, "rad/s"),
            "quat": _vec(4, "cluster mean"),
            "contact": _vec(4, "OR over the cluster"),
            "n_air": _INT,
            "flags": _INT,
            "reward": _NUM,
            "reward_terms": {"type": "object"},
            "forward_distance_m": _NUM,
            "position": _vec(3, "trunk position (sim only), m"),
            "termination": {"type": "string"},
            "state": _vec(STATE_SIZE, "s_t after this cluster (eq. 6)"),
        },
        "One time cluster: what the robot reported for one action.",
    ),
    "/action": _obj(
        "rat_hil.Action",
        {
            **_COMMON,
            "cluster": {**_INT, "description": "the cluster this action drives"},
            "state": _vec(STATE_SIZE, "controller input s_t"),
            "action": _vec(N_SERVOS, "normalised, [-1, 1]"),
            "controller": {"type": "string"},
        },
        "One controller decision: the input state and the returned action.",
    ),
    "/timing": _obj(
        "rat_hil.Timing",
        {
            **_COMMON,
            "cluster": _INT,
            "act_s": _NUM,
            "step_s": _NUM,
            "period_s": _NUM,
            "cluster_s": _NUM,
            "deadline_use": _NUM,
            "realtime": {"type": "boolean"},
        },
        "Wall-clock times of one cluster: controller, robot step, period.",
    ),
    "/event": _obj(
        "rat_hil.Event",
        {
            **_COMMON,
            "kind": {"type": "string"},
            "message": {"type": "string"},
            "data": {"type": "object"},
        },
        "Something that happened once: start, stop, episode boundaries, errors.",
    ),
}
TOPICS = tuple(SCHEMAS)


def jsonable(x: Any) -> Any:
    """numpy -> plain Python; non-finite floats -> None (JSON has no NaN; Foxglove rejects it)."""
    if isinstance(x, np.ndarray):
        if x.dtype.kind == "f" and not np.isfinite(x).all():
            return [jsonable(v) for v in x.tolist()]
        return x.tolist()  # the fast path: finite numbers
    if isinstance(x, (float, np.floating)):
        f = float(x)
        return f if math.isfinite(f) else None
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (set, frozenset)):
        return sorted(jsonable(v) for v in x)
    if isinstance(x, Path):
        return str(x)
    return x


class TelemetryWriter:
    """Append-only MCAP writer for the five rat-hil channels; flushes every cluster.

    `t` arguments are the log clock in seconds (robot time, monotonic over the log); the MCAP
    log_time is the wall-clock time at open plus `t`, so Foxglove plays the log at robot speed.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        metadata: dict[str, Any] | None = None,
        flush_interval_s: float = 0.0,
        fsync_events: bool = False,
        compression: str = "zstd",
        chunk_size: int = 256 * 1024,
    ) -> None:
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        comp = {
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE,
        }[compression]
        self._mcap = Writer(self._file, chunk_size=chunk_size, compression=comp)
        self._mcap.start(profile=PROFILE, library=LIBRARY)
        self._channels: dict[str, int] = {}
        for topic, schema in SCHEMAS.items():
            sid = self._mcap.register_schema(
                name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode()
            )
            self._channels[topic] = self._mcap.register_channel(
                topic=topic, message_encoding="json", schema_id=sid
            )
        self._seq: dict[str, int] = defaultdict(int)
        self._t0_ns = time.time_ns()
        self._t_wall0 = time.monotonic()
        self.flush_interval_s = flush_interval_s
        self.fsync_events = fsync_events
        self._last_flush = -math.inf
        self._closed = False
        self.counts: dict[str, int] = defaultdict(int)
        meta = {"schema_version": SCHEMA_VERSION, "start_unix_ns": self._t0_ns, **(metadata or {})}
        self.add_metadata("rat_hil.run", meta)
        self.flush()

    def add_metadata(self, name: str, data: dict[str, Any]) -> None:
        """An MCAP metadata record; values are stored as JSON strings (MCAP wants str->str)."""
        self._mcap.add_metadata(
            name, {k: v if isinstance(v, str) else json.dumps(jsonable(v)) for k, v in data.items()}
        )

    def now(self) -> float:
        """Wall-clock seconds since the log was opened (for callers without a robot clock)."""
        return time.monotonic() - self._t_wall0

    def write(self, topic: str, msg: dict[str, Any], t: float | None = None) -> None:
        if self._closed:
            raise ValueError(f"telemetry log {self.path} is closed")
        t = self.now() if t is None else t
        body = jsonable({**msg, "t": t})
        stamp = self._t0_ns + int(round(t * 1e9))
        self._seq[topic] += 1
        self._mcap.add_message(
            channel_id=self._channels[topic],
            log_time=stamp,
            publish_time=stamp,
            sequence=self._seq[topic],
            data=json.dumps(body, allow_nan=False).encode(),
        )
        self.counts[topic] += 1
        if topic == "/cluster":
            self.maybe_flush()

    def event(self, kind: str, message: str = "", t: float | None = None, **data: Any) -> None:
        """An event; flushed at once (and fsync-ed if fsync_events)."""
        self.write("/event", {"kind": kind, "message": message, "data": data}, t)
        self.flush(fsync=self.fsync_events)

    def maybe_flush(self) -> None:
        if time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.flush()

    def flush(self, fsync: bool = False) -> None:
        """Finish the chunk in progress and hand everything to the OS (survives a kill)."""
        if self._closed:
            return
        self._mcap.flush()
        if fsync:
            os.fsync(self._file.fileno())
        self._last_flush = time.monotonic()

    def close(self) -> None:
        """Write the summary (index, statistics) and close. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._mcap.finish()
        finally:
            self._file.close()

    def __enter__(self) -> TelemetryWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---- reading ------------------------------------------------------------------------------
@dataclass
class TelemetryLog:
    """Everything in a log, decoded. `complete` is False for a log cut off by a crash."""

    path: Path
    messages: dict[str, list[dict[str, Any]]] = field(default_factory=lambda: defaultdict(list))
    log_times: dict[str, list[int]] = field(default_factory=lambda: defaultdict(list))
    metadata: dict[str, dict[str, Any]] = field(default_factory=dict)
    profile: str = ""
    complete: bool = False
    truncation: str = ""

    def __getitem__(self, topic: str) -> list[dict[str, Any]]:
        return self.messages.get(topic, [])

    def count(self, topic: str) -> int:
        return len(self.messages.get(topic, []))

    def array(self, topic: str, key: str) -> np.ndarray:
        """One field of every message of a topic as a float array (None -> NaN)."""

        def num(v: Any) -> Any:
            if isinstance(v, list):
                return [num(x) for x in v]
            return np.nan if v is None else v

        return np.array([num(m.get(key)) for m in self[topic]], float)

    def events(self, kind: str | None = None) -> list[dict[str, Any]]:
        return [e for e in self["/event"] if kind is None or e["kind"] == kind]


def _decode_meta(d: dict[str, str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        try:
            out[k] = json.loads(v)
        except ValueError:
            out[k] = v
    return out


def iter_records(path: str | Path) -> Iterator[Any]:
    """MCAP records in file order, stopping quietly at a truncated tail (raises only when the
    file is not MCAP at all)."""
    from mcap.stream_reader import StreamReader

    with open(path, "rb") as f:
        yield from StreamReader(f, record_size_limit=64 * 2**20).records


def read_log(path: str | Path) -> TelemetryLog:
    """Read a log sequentially (no index needed), up to the last complete record."""
    from mcap.exceptions import InvalidMagic
    from mcap.records import Channel, Footer, Header, Message, Metadata

    log = TelemetryLog(Path(path))
    channels: dict[int, str] = {}
    records = iter_records(path)
    n = 0
    while True:
        try:
            rec = next(records)
        except StopIteration:
            break
        except InvalidMagic:
            if n == 0:
                raise
            log.truncation = "the closing magic is missing or cut"
            break
        except Exception as exc:  # noqa: BLE001 - any decode error at the tail is a cut
            log.truncation = f"cut after {n} records ({type(exc).__name__}: {exc})"
            break
        n += 1
        if isinstance(rec, Header):
            log.profile = rec.profile
        elif isinstance(rec, Channel):
            channels[rec.id] = rec.topic
        elif isinstance(rec, Message):
            topic = channels.get(rec.channel_id, f"#{rec.channel_id}")
            log.messages[topic].append(json.loads(rec.data))
            log.log_times[topic].append(rec.log_time)
        elif isinstance(rec, Metadata):
            log.metadata[rec.name] = _decode_meta(rec.metadata)
        elif isinstance(rec, Footer):
            log.complete = True
    if n == 0:
        raise ValueError(f"{path}: empty file, not an MCAP log")
    return log


def recover(src: str | Path, dst: str | Path) -> TelemetryLog:
    """Rewrite a (possibly truncated) log as a complete, indexed MCAP file."""
    from mcap.writer import Writer

    log = read_log(src)
    with open(dst, "wb") as f:
        w = Writer(f)
        w.start(profile=log.profile or PROFILE, library=LIBRARY)
        ids = {}
        for topic, schema in SCHEMAS.items():
            sid = w.register_schema(schema["title"], "jsonschema", json.dumps(schema).encode())
            ids[topic] = w.register_channel(topic, "json", sid)
        for name, meta in log.metadata.items():
            w.add_metadata(
                name, {k: v if isinstance(v, str) else json.dumps(v) for k, v in meta.items()}
            )
        for topic, msgs in log.messages.items():
            for i, (m, stamp) in enumerate(zip(msgs, log.log_times[topic], strict=True)):
                w.add_message(ids[topic], stamp, json.dumps(m).encode(), stamp, i + 1)
        w.finish()
    return log


# ---- recording a run ----------------------------------------------------------------------
class RecordingController:
    """Wraps a controller: logs every decision (/action) and its time, and tells the recorder
    about episode starts (run_episode calls reset() right after env.reset())."""

    def __init__(self, inner: Any, recorder: RunRecorder) -> None:
        self.inner = inner
        self.recorder = recorder
        self.name = getattr(inner, "name", type(inner).__name__)

    def reset(self) -> None:
        self.inner.reset()
        self.recorder.episode_start()

    def act(self, state: np.ndarray) -> np.ndarray:
        t0 = time.perf_counter()
        action = self.inner.act(state)
        self.recorder.on_act(state, action, time.perf_counter() - t0, self.name)
        return action


class RunRecorder:
    """Turns the env's per-cluster hook and the robot's tick history into log messages.

    Usage (what `rat-hil run --log` does):
        rec = RunRecorder(writer, env)
        ctrl = rec.wrap(controller)
        run_episode(env, ctrl, seed, on_cluster=rec.on_cluster)   # per episode
        rec.episode_end(summary)
    """

    def __init__(self, writer: TelemetryWriter, env: Any, *, realtime: bool = False) -> None:
        self.w = writer
        self.env = env
        self.realtime = realtime
        self.cluster_s = float(env.timing.cluster_s)
        self.episode = -1
        #: Seed of the next episode, if the caller knows it (goes into the episode_start event).
        self.next_seed: int | None = None
        self._offset = 0.0  # log clock at the start of the current episode
        self._t = 0.0
        self._cluster = 0
        self._act_s = math.nan
        self._after_act = math.nan
        self._last_cluster_wall = math.nan
        self._last_tick: Any = None  # the newest TickRecord already logged

    def wrap(self, controller: Any) -> RecordingController:
        return RecordingController(controller, self)

    # -- hooks
    def episode_start(self) -> None:
        if self.episode >= 0:
            self._offset = self._t + self.cluster_s
        self.episode += 1
        self._cluster = 0
        self._t = self._offset
        self.w.event("episode_start", t=self._offset, episode=self.episode, seed=self.next_seed)
        self._log_ticks(cluster_id=0)  # the reset cluster (neutral pose)
        self._last_cluster_wall = time.perf_counter()

    def on_act(self, state: np.ndarray, action: np.ndarray, act_s: float, name: str) -> None:
        self._act_s = act_s
        self.w.write(
            "/action",
            {
                "episode": self.episode,
                "cluster": self._cluster + 1,
                "state": state,
                "action": action,
                "controller": name,
            },
            self._t,
        )
        self._after_act = time.perf_counter()

    def on_cluster(
        self, episode: int, obs: np.ndarray, reward: float, info: dict[str, Any]
    ) -> None:
        now = time.perf_counter()
        self._cluster = int(info["clusters"])
        self._t = self._offset + self._cluster * self.cluster_s
        cid = int(info["cluster_id"])
        self._log_ticks(cid)
        o = np.asarray(obs, float)
        msg: dict[str, Any] = {
            "episode": self.episode,
            "cluster": self._cluster,
            "cluster_id": cid,
            "vel": o[9:12],
            "gyro": o[12:15],
            "quat": o[15:19],
            "contact": o[19:23],
            "n_air": int(info.get("n_air", 0)),
            "flags": int(info.get("flags", 0)),
            "reward": reward,
            "reward_terms": info.get("reward_terms", {}),
            "forward_distance_m": info.get("forward_distance_m"),
            "position": info.get("position"),
            "termination": info.get("termination", ""),
            "state": o,
        }
        step_s = now - self._after_act
        period = now - self._last_cluster_wall
        self._last_cluster_wall = now
        self.w.write(
            "/timing",
            {
                "episode": self.episode,
                "cluster": self._cluster,
                "act_s": self._act_s,
                "step_s": step_s,
                "period_s": period,
                "cluster_s": self.cluster_s,
                "deadline_use": period / self.cluster_s,
                "realtime": self.realtime,
            },
            self._t,
        )
        if int(info.get("flags", 0)):
            self.w.event(
                "cluster_flags",
                f"flags 0x{int(info['flags']):x}",
                t=self._t,
                episode=self.episode,
                cluster=self._cluster,
            )
        self.w.write("/cluster", msg, self._t)  # last: its write flushes the cluster

    def episode_end(self, summary: Any) -> None:
        data = summary.as_dict() if hasattr(summary, "as_dict") else dict(summary)
        self.w.event(
            "episode_end",
            str(data.get("termination", "")),
            t=self._t,
            episode=self.episode,
            summary=data,
        )

    def _log_ticks(self, cluster_id: int) -> None:
        """Log the ticks that arrived since the last call. A LinkRobot's per-tick telemetry
        may arrive after its cluster state, so "new since last time" (by identity in the
        robot's history) is used rather than "this cluster's id"; after a reset (history
        cleared) the cluster's own ticks are taken."""
        ticks = self.env.robot.ticks()
        start = None
        if self._last_tick is not None:
            for i in range(len(ticks) - 1, -1, -1):
                if ticks[i] is self._last_tick:
                    start = i + 1
                    break
        new = (
            ticks[start:] if start is not None else [r for r in ticks if r.cluster_id == cluster_id]
        )
        if new:
            self._last_tick = new[-1]
        tick_s = self.cluster_s / max(int(self.env.timing.n_step), 1)
        for k, r in enumerate(new):
            t = self._t - (len(new) - 1 - k) * tick_s  # the newest tick ends at the cluster's end
            self.w.write(
                "/tick",
                {
                    "episode": self.episode,
                    "cluster": self._cluster,
                    "cluster_id": r.cluster_id,
                    "tick": k,
                    "acc": r.acc,
                    "gyro": r.gyro,
                    "vel": r.vel,
                    "quat": r.quat,
                    "foot_force": r.foot_force,
                    "contact": r.contact,
                    "servo_targets": r.servo_targets,
                },
                t,
            )


def open_run_log(path: str | Path, **metadata: Any) -> TelemetryWriter:
    """A writer with the standard run metadata (command line, host, rat-hil version)."""
    import platform
    import sys

    from rat_hil.core.version import __version__

    meta = {"argv": sys.argv, "host": platform.node(), "rat_hil_version": __version__, **metadata}
    return TelemetryWriter(path, metadata=meta)
