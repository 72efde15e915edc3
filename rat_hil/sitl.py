"""SITL: the firmware core (libratfw through ctypes) running against the twin's physics.

Each firmware frame (ratfw_tick_begin) yields the servo pulses; the SITL turns them back into
servo angles with the servo model (the default calibration: what the physical servo does with a
pulse), drives the twin one tick, and feeds the tick's sensor sample back (ratfw_tick_end). The
firmware's serial side is a pseudo-terminal in raw mode, so a host talks to it exactly as to a
robot on /dev/ttyUSB0: pyserial, MAVLink, firmware, filter, servos, physics.

Timing (docs/timing.md): the firmware counts frames, not seconds. Frames outside a cluster
(disarmed, armed-waiting, lockstep-waiting) are paced at the tick rate in wall time, so the
watchdog keeps its meaning in lockstep; cluster ticks run as fast as the physics allows in
lockstep (default) and at the tick rate with realtime=True (or when the firmware is free
running, because then its clock is wall time by definition).
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import hashlib
import os
import select
import subprocess
import sys
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rat_hil.link.codec import FIRMWARE_SYSTEM_ID, Codec
from rat_hil.link.truth import SEVERITY_DEBUG, SITL_COMPONENT_ID, encode_cluster, encode_start

REPO = Path(__file__).resolve().parents[1]
FIRMWARE_DIR = REPO / "firmware"

N_SERVOS = 8

# ---- ctypes mirror of the public structs of firmware/core/include/ratfw/*.h ---------------
_f3 = ctypes.c_float * 3
_f4 = ctypes.c_float * 4


class SensorSample(ctypes.Structure):
    _fields_ = [
        ("acc", _f3),
        ("gyro", _f3),
        ("vel", _f3),
        ("quat", _f4),
        ("foot_force", _f4),
        ("contacts", ctypes.c_uint8),
    ]


class ServoOut(ctypes.Structure):
    _fields_ = [
        ("pulse_us", ctypes.c_uint16 * N_SERVOS),
        ("angle_rad", ctypes.c_float * N_SERVOS),
        ("tick", ctypes.c_uint32),
        ("cluster_id", ctypes.c_uint32),
        ("flags", ctypes.c_uint16),
        ("state", ctypes.c_uint8),
        ("enabled", ctypes.c_uint8),
        ("tick_in_cluster", ctypes.c_uint8),
    ]


class Config(ctypes.Structure):
    _fields_ = [
        ("tick_hz", ctypes.c_float),
        ("robot_id", ctypes.c_uint32),
        ("watchdog_ticks", ctypes.c_uint16),
        ("n_step", ctypes.c_uint8),
        ("obs_mode", ctypes.c_uint8),
        ("lockstep", ctypes.c_uint8),
        ("telemetry", ctypes.c_uint8),
        ("hil", ctypes.c_uint8),
        ("system_id", ctypes.c_uint8),
        ("component_id", ctypes.c_uint8),
    ]


class Counters(ctypes.Structure):
    _fields_ = [
        (name, ctypes.c_uint32)
        for name in (
            "rx_frames", "rx_errors", "rx_ignored", "seq_skipped", "seq_repeated", "actions",
            "actions_denied", "overwritten_actions", "rejected_actions", "late_clusters",
            "clusters", "invalid_samples", "tx_frames", "tx_dropped", "watchdog_trips",
        )
    ]  # fmt: skip


class ClusterStateC(ctypes.Structure):
    _fields_ = [
        ("cluster_id", ctypes.c_uint32),
        ("tick", ctypes.c_uint32),
        ("vel", _f3),
        ("gyro", _f3),
        ("quat", _f4),
        ("flags", ctypes.c_uint16),
        ("n_air", ctypes.c_uint16),
        ("contacts", ctypes.c_uint8),
        ("n_ticks", ctypes.c_uint8),
    ]


class ClusterC(ctypes.Structure):
    _fields_ = [
        ("vel", _f3),
        ("gyro", _f3),
        ("quat", _f4),
        ("k", ctypes.c_uint32),
        ("n_air", ctypes.c_uint16),
        ("contacts", ctypes.c_uint8),
        ("obs_mode", ctypes.c_uint8),
    ]


class ServoCal(ctypes.Structure):
    _fields_ = [
        ("centre_us", ctypes.c_float),
        ("us_per_rad", ctypes.c_float),
        ("min_rad", ctypes.c_float),
        ("max_rad", ctypes.c_float),
        ("min_us", ctypes.c_uint16),
        ("max_us", ctypes.c_uint16),
        ("direction", ctypes.c_int8),
    ]


# enum values of ratfw.h
STATE_NAMES = {0: "DISARMED", 1: "ARMED", 2: "RUNNING", 3: "FAULT"}
STATE_DISARMED, STATE_ARMED, STATE_RUNNING, STATE_FAULT = 0, 1, 2, 3
STEP_ERROR, STEP_IDLE, STEP_TICK, STEP_CLUSTER_DONE, STEP_WAITING, STEP_OPEN = -1, 0, 1, 2, 3, 4

# ---- loading the library ---------------------------------------------------------------------
_P = ctypes.c_void_p


def _declare(lib: ctypes.CDLL) -> ctypes.CDLL:
    """Argument and result types of the functions the SITL and the parity test use."""
    sig: dict[str, tuple[Any, list[Any]]] = {
        "ratfw_sizeof": (ctypes.c_size_t, []),
        "ratfw_config_default": (None, [ctypes.POINTER(Config)]),
        "ratfw_init": (ctypes.c_int, [_P, ctypes.POINTER(Config)]),
        "ratfw_tick_begin": (ctypes.c_int, [_P, ctypes.POINTER(ServoOut)]),
        "ratfw_tick_end": (ctypes.c_int, [_P, ctypes.POINTER(SensorSample)]),
        "ratfw_rx": (ctypes.c_size_t, [_P, ctypes.c_char_p, ctypes.c_size_t]),
        "ratfw_tx_pop": (ctypes.c_size_t, [_P, ctypes.c_char_p, ctypes.c_size_t]),
        "ratfw_tx_pending": (ctypes.c_size_t, [_P]),
        "ratfw_state": (ctypes.c_uint8, [_P]),
        "ratfw_fault": (ctypes.c_uint8, [_P]),
        "ratfw_flags": (ctypes.c_uint16, [_P]),
        "ratfw_config": (ctypes.POINTER(Config), [_P]),
        "ratfw_counters": (ctypes.POINTER(Counters), [_P]),
        "ratfw_last_cluster": (ctypes.POINTER(ClusterStateC), [_P]),
        "ratfw_tick_count": (ctypes.c_uint32, [_P]),
        "ratfw_servo_cal_default": (None, [ctypes.POINTER(ServoCal)]),
        "ratfw_servo_us_to_angle": (ctypes.c_float, [ctypes.POINTER(ServoCal), ctypes.c_float]),
        "ratfw_cluster_init": (None, [ctypes.POINTER(ClusterC), ctypes.c_uint8]),
        "ratfw_cluster_reset": (None, [ctypes.POINTER(ClusterC)]),
        "ratfw_cluster_add": (
            None,
            [ctypes.POINTER(ClusterC), _f3, _f3, _f4, ctypes.c_uint8],
        ),
        "ratfw_cluster_close": (
            ctypes.c_int,
            [ctypes.POINTER(ClusterC), ctypes.c_uint32, ctypes.c_uint16,
             ctypes.POINTER(ClusterStateC)],
        ),
    }  # fmt: skip
    for name, (restype, argtypes) in sig.items():
        fn = getattr(lib, name)
        fn.restype = restype
        fn.argtypes = argtypes
    return lib


def _source_digest() -> str:
    """Hash of everything that goes into libratfw, so a changed core is rebuilt."""
    h = hashlib.sha256()
    parts = ["CMakeLists.txt", "CMakePresets.json", "core", "ports", "protocol", "tools", "cmake"]
    for part in parts:
        root = FIRMWARE_DIR / part
        files = sorted(root.rglob("*")) if root.is_dir() else [root]
        for f in files:
            if f.is_file():
                h.update(str(f.relative_to(FIRMWARE_DIR)).encode())
                h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _build_library() -> Path:
    """Build libratfw.so (Release, no tests) into a per-source cache directory, once."""
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "rat-hil"
    build = cache / f"ratfw-{_source_digest()}"
    lib = build / "lib" / "libratfw.so"
    if lib.exists():
        return lib
    build.mkdir(parents=True, exist_ok=True)
    with open(build / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # concurrent test processes build it once
        if not lib.exists():
            env = {**os.environ, "CMAKE_BUILD_PARALLEL_LEVEL": "2"}
            configure = [
                "cmake", "-S", str(FIRMWARE_DIR), "-B", str(build),
                "-DCMAKE_BUILD_TYPE=Release", "-DRATFW_BUILD_TESTS=OFF",
                f"-DPython3_EXECUTABLE={sys.executable}",
            ]  # fmt: skip
            for cmd in (configure, ["cmake", "--build", str(build), "--target", "ratfw"]):
                done = subprocess.run(cmd, capture_output=True, text=True, env=env)
                if done.returncode != 0:
                    raise RuntimeError(
                        f"building libratfw failed: {' '.join(cmd)}\n{done.stdout}{done.stderr}"
                    )
    return lib


_lib: ctypes.CDLL | None = None


def load_firmware_library() -> ctypes.CDLL:
    """libratfw with our prototypes: $RATFW_LIB, rat_hil.firmware_lib's build, or our build."""
    global _lib
    if _lib is not None:
        return _lib
    path: str | None = os.environ.get("RATFW_LIB")
    if path is None:
        try:  # the firmware owners' binding, when present, decides where the library lives
            from rat_hil import firmware_lib  # type: ignore[attr-defined]

            for attr in ("library_path", "build_library", "lib_path"):
                fn = getattr(firmware_lib, attr, None)
                if callable(fn):
                    path = str(fn())
                    break
        except ImportError:
            pass
    if path is None:
        path = str(_build_library())
    _lib = _declare(ctypes.CDLL(path))
    return _lib


# ---- the firmware as an object ------------------------------------------------------------------
class FirmwareCore:
    """One ratfw_t in a ctypes buffer, with Python-friendly calls."""

    def __init__(
        self,
        *,
        tick_hz: float = 60.0,
        lockstep: bool = True,
        watchdog_ticks: int | None = None,
        n_step: int | None = None,
    ) -> None:
        lib = self.lib = load_firmware_library()
        self._fw = ctypes.create_string_buffer(lib.ratfw_sizeof())
        self.ptr = ctypes.cast(self._fw, _P)
        cfg = Config()
        lib.ratfw_config_default(ctypes.byref(cfg))
        cfg.tick_hz = tick_hz
        cfg.lockstep = 1 if lockstep else 0
        if watchdog_ticks is not None:
            cfg.watchdog_ticks = watchdog_ticks
        if n_step is not None:
            cfg.n_step = n_step
        result = lib.ratfw_init(self.ptr, ctypes.byref(cfg))
        if result != 0:
            raise ValueError(f"ratfw_init refused the configuration (result {result})")
        self.out = ServoOut()
        self._sample = SensorSample()
        self._txbuf = ctypes.create_string_buffer(4096)

    def rx(self, data: bytes) -> int:
        return int(self.lib.ratfw_rx(self.ptr, data, len(data)))

    def tx_pop(self) -> bytes:
        chunks = []
        while True:
            n = self.lib.ratfw_tx_pop(self.ptr, self._txbuf, len(self._txbuf))
            if not n:
                return b"".join(chunks)
            chunks.append(self._txbuf.raw[:n])

    def tick_begin(self) -> int:
        return int(self.lib.ratfw_tick_begin(self.ptr, ctypes.byref(self.out)))

    def tick_end(self, sample: Any) -> int:
        s = self._sample
        s.acc[:] = [float(v) for v in sample.acc]
        s.gyro[:] = [float(v) for v in sample.gyro]
        s.vel[:] = [float(v) for v in sample.vel]
        s.quat[:] = [float(v) for v in sample.quat]
        s.foot_force[:] = [float(v) for v in sample.foot_force]
        s.contacts = sum(1 << k for k in range(4) if sample.contact[k])
        return int(self.lib.ratfw_tick_end(self.ptr, ctypes.byref(s)))

    @property
    def state(self) -> int:
        return int(self.lib.ratfw_state(self.ptr))

    @property
    def config(self) -> Config:
        return self.lib.ratfw_config(self.ptr).contents

    @property
    def counters(self) -> Counters:
        return self.lib.ratfw_counters(self.ptr).contents

    @property
    def last_cluster(self) -> ClusterStateC:
        return self.lib.ratfw_last_cluster(self.ptr).contents

    @property
    def tick_count(self) -> int:
        return int(self.lib.ratfw_tick_count(self.ptr))


class ServoModel:
    """What the twin's (physical) servos do with a pulse: the default calibration, inverted.

    Deliberately not the firmware's current calibration: a wrong calibration uploaded to the
    firmware moves the twin wrongly, as it would move a real robot wrongly.
    """

    def __init__(self) -> None:
        self.lib = load_firmware_library()
        self.cal = ServoCal()
        self.lib.ratfw_servo_cal_default(ctypes.byref(self.cal))

    def angles(self, pulse_us: Any) -> np.ndarray:
        f = self.lib.ratfw_servo_us_to_angle
        c = ctypes.byref(self.cal)
        return np.array([f(c, float(us)) for us in pulse_us], dtype=np.float64)


# ---- the SITL -----------------------------------------------------------------------------------
@dataclass
class SitlOptions:
    terrain: str = "plane"
    #: pace every tick at the tick rate (a robot's timing); default: lockstep as fast as possible
    realtime: bool = False
    tick_hz: float = 60.0
    #: "pulse": the twin gets the angle its servo makes of the pulse width (what a robot does);
    #: "angle": the firmware's float angle, without the 1 us pulse quantisation
    servo_input: str = "pulse"
    #: firmware lockstep at start (the host may change it with RAT_CONFIG_SET); None = not realtime
    lockstep: bool | None = None
    watchdog_ticks: int | None = None
    reset_noise: float = 0.0
    seed: int | None = None
    truth: bool = True


Event = dict[str, Any]


class Sitl:
    """Firmware + twin + pty. run() loops until stop(); safe to stop() from another thread."""

    def __init__(
        self, options: SitlOptions | None = None, on_event: Callable[[Event], None] | None = None
    ) -> None:
        import mujoco_twin

        self.opt = opt = options or SitlOptions()
        if opt.servo_input not in ("pulse", "angle"):
            raise ValueError(f"servo_input must be 'pulse' or 'angle', got {opt.servo_input!r}")
        self.on_event = on_event
        self.tick_s = 1.0 / opt.tick_hz
        lockstep = (not opt.realtime) if opt.lockstep is None else opt.lockstep
        self.fw = FirmwareCore(
            tick_hz=opt.tick_hz, lockstep=lockstep, watchdog_ticks=opt.watchdog_ticks
        )
        self.servo = ServoModel()
        self.twin = mujoco_twin.Twin(opt.terrain, tick_hz=opt.tick_hz)
        self._gain = self.twin.model.actuator_gainprm[:, 0].copy()
        self._bias = self.twin.model.actuator_biasprm[:, 1:3].copy()
        self._limp = False
        self.codec = Codec(FIRMWARE_SYSTEM_ID, SITL_COMPONENT_ID)
        self.episodes = 0
        self.frames = 0  # ratfw_tick_begin calls (the firmware's frame clock)
        self.physics_ticks = 0
        self._host_frame_at: tuple[int, float] | None = None  # (frame, wall time) of last rx
        self._state = self.fw.state
        self._out = bytearray()
        self.out_dropped = 0
        self._stop = False
        self._unplug_requested = False
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self.master: int | None = None
        self.slave: int | None = None
        self.slave_path = ""
        self.link_path: Path | None = None

    # -- pty ------------------------------------------------------------------------------------
    def open_pty(self, link: str | os.PathLike[str] | None = None) -> str:
        master, slave = os.openpty()
        # raw on both ends: no echo, no line editing, no CR/LF mangling of binary frames
        tty.setraw(master)
        tty.setraw(slave)
        os.set_blocking(master, False)
        self.master, self.slave = master, slave  # the SITL keeps the slave open: no EIO churn
        self.slave_path = os.ttyname(slave)
        if link is not None:
            path = Path(link)
            if path.is_symlink():
                path.unlink()
            elif path.exists():
                raise FileExistsError(f"--link {path}: exists and is not a symlink; not replacing")
            path.symlink_to(self.slave_path)
            self.link_path = path
        self._event("pty", path=self.slave_path, link=str(link) if link else None)
        return self.slave_path

    def unplug(self) -> None:
        """Fault injection: the cable is pulled. The host sees the port vanish; the firmware
        keeps running and sees silence (its watchdog must disarm)."""
        for fd in (self.master, self.slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self.master = self.slave = None
        self._out.clear()
        self._event("unplugged", frame=self.frames)

    def request_unplug(self) -> None:
        """unplug() from a signal handler or another thread: done by the loop, race-free."""
        self._unplug_requested = True
        self.stop_wake()

    def stop_wake(self) -> None:
        with contextlib.suppress(OSError):
            os.write(self._wake_w, b"x")

    def stop(self) -> None:
        self._stop = True
        self.stop_wake()

    def close(self) -> None:
        self.unplug() if self.master is not None else None
        if self.link_path is not None:
            try:
                if self.link_path.is_symlink():
                    self.link_path.unlink()
            except OSError:
                pass
            self.link_path = None
        for fd in (self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)

    # -- events ---------------------------------------------------------------------------------
    def _event(self, kind: str, **fields: Any) -> None:
        if self.on_event is not None:
            self.on_event({"event": kind, "t": round(time.monotonic(), 6), **fields})

    def _check_state(self) -> None:
        new = self.fw.state
        old, self._state = self._state, new
        if new == old:
            return
        since = None
        since_s = None
        if self._host_frame_at is not None:
            since = self.frames - self._host_frame_at[0]
            since_s = round(time.monotonic() - self._host_frame_at[1], 4)
        self._event(
            "state", state=STATE_NAMES.get(new, str(new)), previous=STATE_NAMES.get(old, str(old)),
            frame=self.frames, tick=self.fw.tick_count, frames_since_host=since,
            seconds_since_host=since_s, watchdog_trips=int(self.fw.counters.watchdog_trips),
            watchdog_ticks=int(self.fw.config.watchdog_ticks),
        )  # fmt: skip
        if new == STATE_ARMED and old in (STATE_DISARMED, STATE_FAULT):
            self._new_episode()

    def _new_episode(self) -> None:
        """Arming starts a SITL episode: the twin is put back at the start pose."""
        seed = None if self.opt.seed is None else self.opt.seed + self.episodes
        self.twin.reset(seed=seed, noise=self.opt.reset_noise)
        self._set_limp(False)
        self.episodes += 1
        self._start = self.twin.trunk_position().copy()
        if self.opt.truth:
            self._send_text(encode_start(self._start, self.twin.end_mark_x))
        self._event("episode", episode=self.episodes, frame=self.frames)

    def _send_text(self, text: str) -> None:
        frame = self.codec.pack(
            "rat_statustext", tick=self.fw.tick_count, severity=SEVERITY_DEBUG,
            text=text.encode("ascii"),
        )  # fmt: skip
        self._queue(frame)

    # -- byte pump --------------------------------------------------------------------------------
    def _queue(self, data: bytes) -> None:
        if self.master is None:
            return
        self._out += data
        if len(self._out) > 1 << 16:  # nobody reads: keep the newest, count the loss
            cut = len(self._out) - (1 << 16)
            self.out_dropped += cut
            del self._out[:cut]

    def _pump_tx(self) -> None:
        data = self.fw.tx_pop()
        if data:
            self._queue(data)
        if self.master is None or not self._out:
            return
        try:
            n = os.write(self.master, self._out)
            del self._out[:n]
        except BlockingIOError:
            pass  # the host is not reading; keep the bytes for later
        except OSError as exc:
            if exc.errno in (errno.EIO, errno.EBADF):
                self.unplug()
            else:
                raise

    def _read_rx(self) -> bool:
        """Feed available bytes to the firmware; True if it got at least one valid frame."""
        assert self.master is not None
        try:
            data = os.read(self.master, 65536)
        except BlockingIOError:
            return False
        except OSError as exc:
            if exc.errno in (errno.EIO, errno.EBADF):
                self.unplug()
                return False
            raise
        if not data:
            return False
        frames = self.fw.rx(data)
        if frames:
            self._host_frame_at = (self.frames, time.monotonic())
        self._check_state()
        return frames > 0

    # -- physics ----------------------------------------------------------------------------------
    def _set_limp(self, limp: bool) -> None:
        """Servos without pulses are limp: the position actuators lose their stiffness."""
        if limp == self._limp:
            return
        m = self.twin.model
        if limp:
            m.actuator_gainprm[:, 0] = 0.0
            m.actuator_biasprm[:, 1:3] = 0.0
        else:
            m.actuator_gainprm[:, 0] = self._gain
            m.actuator_biasprm[:, 1:3] = self._bias
        self._limp = limp

    def _frame(self) -> str:
        """One firmware frame; returns "wait", "idle" or "cluster"."""
        fw = self.fw
        result = fw.tick_begin()
        self.frames += 1
        if result != STEP_OPEN:
            self._check_state()  # the watchdog trips inside tick_begin
            if result == STEP_WAITING:
                return "wait"
            raise RuntimeError(f"ratfw_tick_begin returned {result}")
        out = fw.out
        in_cluster = out.tick_in_cluster > 0
        if out.enabled:
            if self.opt.servo_input == "pulse":
                targets = self.servo.angles(out.pulse_us)
            else:
                targets = np.array(out.angle_rad[:], dtype=np.float64)
            self.twin.set_servo_targets(targets)
            self._set_limp(False)
        else:
            self._set_limp(True)
        self.twin.step_tick()
        self.physics_ticks += 1
        sample = self.twin.read_sample()
        end = fw.tick_end(sample)
        if end == STEP_CLUSTER_DONE and self.opt.truth:
            # truth goes out before the cluster state that is still in the TX ring
            self._send_text(encode_cluster(fw.last_cluster.cluster_id, self.twin.trunk_position()))
        elif end == STEP_ERROR:
            raise RuntimeError("ratfw_tick_end returned an error")
        self._check_state()
        return "cluster" if in_cluster else "idle"

    # -- main loop --------------------------------------------------------------------------------
    def run(self, duration_s: float | None = None) -> None:
        """Serve until stop() (or for duration_s)."""
        if self.master is None and self.slave is None and not self.slave_path:
            self.open_pty()
        tick_s = self.tick_s
        end_at = None if duration_s is None else time.monotonic() + duration_s
        next_frame = time.monotonic()
        eager = False  # run the next frame now (lockstep cluster in progress / action arrived)
        while not self._stop:
            now = time.monotonic()
            if end_at is not None and now >= end_at:
                break
            timeout = 0.0 if eager else max(0.0, next_frame - now)
            rlist = [self._wake_r] if self.master is None else [self._wake_r, self.master]
            wlist = [self.master] if self.master is not None and self._out else []
            readable, _, _ = select.select(rlist, wlist, [], timeout)
            if self._wake_r in readable:
                with contextlib.suppress(BlockingIOError):
                    os.read(self._wake_r, 64)
                if self._unplug_requested:
                    self._unplug_requested = False
                    self.unplug()
                continue
            if (
                self.master is not None
                and self.master in readable
                and self._read_rx()
                and self._eager_allowed()
                and fw_active(self.fw.state)
            ):
                eager = True  # an action may have arrived: the waiting boundary can go on
            now = time.monotonic()
            if eager or now >= next_frame:
                kind = self._frame()
                if eager:
                    next_frame = now + tick_s
                else:
                    next_frame += tick_s
                    if now - next_frame > 0.25:  # far behind (machine stalled): resync
                        next_frame = now + tick_s
                eager = kind == "cluster" and self._eager_allowed()
            self._pump_tx()

    def _eager_allowed(self) -> bool:
        return not self.opt.realtime and bool(self.fw.config.lockstep)


def fw_active(state: int) -> bool:
    return state in (STATE_ARMED, STATE_RUNNING)
