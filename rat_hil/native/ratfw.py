"""ctypes binding of the firmware core (libratfw, firmware/ports/host).

The same C code that runs on the robot's MCU, loaded into Python: the time-cluster filter
(for C-vs-Python parity), the servo mapping (the SITL uses the inverse, pulse -> angle) and
the whole firmware (``Firmware``: ticks, link bytes in and out), e.g. for the SITL.

Finding the library, in this order:
  1. ``$RATFW_LIB``: path of a libratfw.so to use as is;
  2. in a source checkout (``firmware/`` beside the package, also an editable install):
     ``firmware/build/pylib/lib/libratfw.so``, built on demand with cmake (Release, tests off)
     when it is missing or older than the firmware sources;
  3. an installed package: ``rat_hil/_native/libratfw.so``, built by the wheel build
     (scikit-build-core runs firmware/CMakeLists.txt at ``pip install`` time).
  Nothing is ever built into site-packages at run time: builds of an installed package (the
  on-board-policy variants below) go to the user's cache directory (platformdirs), from the
  firmware sources the wheel carries in ``rat_hil/_native/firmware``. A build needs cmake, a C
  compiler and pymavlink (mavgen runs with the Python that runs this module).

A firmware with an on-board policy (autonomous mode) is a separate library:
``ensure_built(policy_dir=DIR)`` builds ``<build root>/pylib-policy-<hash>/`` with
``-DRATFW_WITH_POLICY=ON -DRATFW_POLICY_DIR=DIR`` (DIR: the output of ``rat-hil export ... --c``)
and ``Firmware(lib_path=...)`` runs it.

    from rat_hil.native.ratfw import Firmware, CCluster, servo_map
    fw = Firmware(n_step=5, lockstep=True, watchdog_ticks=0)
"""

from __future__ import annotations

import contextlib
import ctypes as ct
import fcntl
import os
import shutil
import subprocess
import sys
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rat_hil import protocol as _protocol
from rat_hil.core.cluster import ClusterState
from rat_hil.core.config import N_FEET, N_SERVOS  # checked against C: abi_mismatches
from rat_hil.protocol import (  # noqa: F401 - re-exported: fwlib.CMD_ARM etc.
    CAP_POLICY,
    CAP_SITL,
    CAP_SITL_TRUTH,
    CMD_ARM,
    CMD_AUTO_ENTER,
    CMD_AUTO_LEAVE,
    CMD_CLEAR_FAULT,
    CMD_DISARM,
    CMD_FAULT,
    CMD_GET_CONFIG,
    CMD_GET_STATUS,
    CMD_RESET_COUNTERS,
    CMD_SITL_RESET,
    PROTOCOL_VERSION,
    RESULT_ACCEPTED,
    RESULT_DENIED,
    RESULT_INVALID,
    RESULT_NO_HANDSHAKE,
    RESULT_UNSUPPORTED,
    STATE_ARMED,
    STATE_DISARMED,
    STATE_FAULT,
    STATE_RUNNING,
)

PACKAGE_DIR = Path(__file__).resolve().parents[1]
REPO_ROOT = PACKAGE_DIR.parent
#: what the wheel build installs: libratfw.so and a copy of the firmware sources
NATIVE_DIR = PACKAGE_DIR / "_native"
INSTALLED_LIB = NATIVE_DIR / "libratfw.so"
#: a source checkout (or an editable install of one) builds from its own firmware/ tree
SOURCE_CHECKOUT = (REPO_ROOT / "firmware" / "CMakeLists.txt").is_file()
FIRMWARE_DIR = REPO_ROOT / "firmware" if SOURCE_CHECKOUT else NATIVE_DIR / "firmware"


def _build_root() -> Path:
    """Where libratfw builds go: firmware/build in a checkout, else the user's cache."""
    if SOURCE_CHECKOUT:
        return FIRMWARE_DIR / "build"
    import platformdirs

    from rat_hil.core.version import __version__

    return Path(platformdirs.user_cache_dir("rat-hil")) / f"firmware-{__version__}"


BUILD_ROOT = _build_root()
BUILD_DIR = BUILD_ROOT / "pylib"
LIB_PATH = BUILD_DIR / "lib" / "libratfw.so"

# enum values of ratfw.h: the dialect's (rat_hil.protocol owns them on the host; the
# firmware checks its own against the same XML at compile time)
STATE_NAMES = {k: v.lower() for k, v in _protocol.STATE_NAMES.items()}
STEP_ERROR, STEP_IDLE, STEP_TICK, STEP_CLUSTER_DONE = -1, 0, 1, 2
STEP_WAITING, STEP_OPEN, STEP_NO_SAMPLE = 3, 4, 5
OBS_MODES = {"mean": 0, "last": 1, "estimated": 2}
MAP_ACTION_CLAMPED, MAP_LIMITED = 1, 2
KEY_LEN = 32  # MAVLink 2 signing key (RATFW_KEY_LEN)
#: the transports of ratfw_host_set_link (enum ratfw_host_link)
LINKS = {"mavlink": 0, "can": 1}
#: bytes of one CAN frame record in ratfw_rx / the TX ring (RATFW_CAN_RECORD_LEN, docs/can.md)
CAN_RECORD_LEN = 13


# ---- C struct mirrors ------------------------------------------------------------------------
class SensorSample(ct.Structure):
    _fields_ = [
        ("acc", ct.c_float * 3),
        ("gyro", ct.c_float * 3),
        ("vel", ct.c_float * 3),
        ("quat", ct.c_float * 4),
        ("foot_force", ct.c_float * 4),
        ("contacts", ct.c_uint8),
    ]


class ServoOut(ct.Structure):
    _fields_ = [
        ("pulse_us", ct.c_uint16 * N_SERVOS),
        ("angle_rad", ct.c_float * N_SERVOS),
        ("tick", ct.c_uint32),
        ("cluster_id", ct.c_uint32),
        ("flags", ct.c_uint16),
        ("state", ct.c_uint8),
        ("enabled", ct.c_uint8),
        ("tick_in_cluster", ct.c_uint8),
    ]


class CClusterState(ct.Structure):
    _fields_ = [
        ("cluster_id", ct.c_uint32),
        ("tick", ct.c_uint32),
        ("vel", ct.c_float * 3),
        ("gyro", ct.c_float * 3),
        ("quat", ct.c_float * 4),
        ("flags", ct.c_uint16),
        ("n_air", ct.c_uint16),
        ("contacts", ct.c_uint8),
        ("n_ticks", ct.c_uint8),
    ]


class CClusterFilter(ct.Structure):
    _fields_ = [
        ("vel", ct.c_float * 3),
        ("gyro", ct.c_float * 3),
        ("quat", ct.c_float * 4),
        ("k", ct.c_uint32),
        ("n_air", ct.c_uint16),
        ("contacts", ct.c_uint8),
        ("obs_mode", ct.c_uint8),
    ]


class ServoCal(ct.Structure):
    _fields_ = [
        ("centre_us", ct.c_float),
        ("us_per_rad", ct.c_float),
        ("min_rad", ct.c_float),
        ("max_rad", ct.c_float),
        ("min_us", ct.c_uint16),
        ("max_us", ct.c_uint16),
        ("direction", ct.c_int8),
    ]


class ImuCal(ct.Structure):
    """ratfw_imu_cal_values_t: the IMU calibration as RAT_CALIB_IMU_SET carries it."""

    _fields_ = [
        ("gyro_bias", ct.c_float * 3),
        ("acc_offset", ct.c_float * 3),
        ("acc_scale", ct.c_float * 3),
        ("mounting", ct.c_float * 4),
    ]


class Config(ct.Structure):
    _fields_ = [
        ("tick_hz", ct.c_float),
        ("robot_id", ct.c_uint32),
        ("port_caps", ct.c_uint32),
        ("watchdog_ticks", ct.c_uint16),
        ("arm_slew_us", ct.c_uint16),
        ("n_step", ct.c_uint8),
        ("obs_mode", ct.c_uint8),
        ("lockstep", ct.c_uint8),
        ("telemetry", ct.c_uint8),
        ("hil", ct.c_uint8),
        ("system_id", ct.c_uint8),
        ("component_id", ct.c_uint8),
    ]


class Counters(ct.Structure):
    _fields_ = [
        (name, ct.c_uint32)
        for name in (
            "rx_frames",
            "rx_errors",
            "rx_ignored",
            "seq_skipped",
            "seq_repeated",
            "actions",
            "actions_denied",
            "overwritten_actions",
            "rejected_actions",
            "late_clusters",
            "clusters",
            "invalid_samples",
            "tx_frames",
            "tx_dropped",
            "watchdog_trips",
            "auto_steps",
            "auto_nan",
            "rx_timeouts",
            "repeated_actions",
            "rx_unsigned",
            "rx_bad_signature",
            "rx_replayed",
            "rx_foreign",
            "no_session",
            "rate_limited",
            "sessions",
            "unsigned_stops",
            "rx_future",
        )
    ]


class EstOut(ct.Structure):
    """ratfw_est_out_t: the estimator's output of one tick (rat_hil.estimation.c_estimator)."""

    _fields_ = [("vel", ct.c_float * 3), ("gyro", ct.c_float * 3), ("quat", ct.c_float * 4)]


class EstServoModel(ct.Structure):
    """ratfw_est_servo_model_t: the robot's servos as the estimator's leg odometry models
    them (rat_hil.estimation.params, the servo_* and joint_tau fields)."""

    _fields_ = [
        ("speed_rad_s", ct.c_float),
        ("joint_tau_s", ct.c_float),
        ("latency_ticks", ct.c_uint8),
    ]

    @classmethod
    def of(cls, params: Any) -> EstServoModel:
        """The servo model of estimator parameters (rat_hil.estimation.params.EstimatorParams:
        servo_speed, joint_tau, servo_latency_ticks)."""
        return cls(params.servo_speed, params.joint_tau, params.servo_latency_ticks)

    def __str__(self) -> str:
        return f"{self.speed_rad_s:g} rad/s, {self.joint_tau_s:g} s, {self.latency_ticks} ticks"


#: the estimator's leg table: rows (3 * leg + axis) x coefficients (RATFW_EST_LEG_*)
LEG_ROWS, LEG_TERMS = 12, 10


class EstLegs(ct.Structure):
    """ratfw_est_legs_t: the estimator's leg table, poly[leg][axis][term] (float32)."""

    _fields_ = [("poly", ((ct.c_float * LEG_TERMS) * 3) * N_FEET)]

    @classmethod
    def of(cls, table: Any) -> EstLegs:
        """From a (4, 3, 10) array of coefficients (rounded to float32)."""
        t = np.asarray(table, np.float32)
        if t.shape != (N_FEET, 3, LEG_TERMS):
            raise ValueError(f"a leg table is ({N_FEET}, 3, {LEG_TERMS}), got {t.shape}")
        out = cls()
        ct.memmove(ct.byref(out), t.tobytes(), ct.sizeof(out))
        return out

    def array(self) -> Any:
        """The (4, 3, 10) float32 coefficients."""
        return np.frombuffer(bytes(self), np.float32).reshape(N_FEET, 3, LEG_TERMS).copy()


#: enum ratfw_host_type values of the opaque (size-only) estimator state and its output
HOST_T_ESTIMATOR, HOST_T_EST_OUT = 8, 9
HOST_T_IMU_CAL = 10
HOST_T_EST_SERVO_MODEL = 11
HOST_T_EST_LEGS = 12

_ABI = {  # enum ratfw_host_type -> mirror
    1: SensorSample,
    2: ServoOut,
    3: CClusterState,
    4: CClusterFilter,
    5: ServoCal,
    6: Config,
    7: Counters,
    HOST_T_EST_OUT: EstOut,
    HOST_T_IMU_CAL: ImuCal,
    HOST_T_EST_SERVO_MODEL: EstServoModel,
    HOST_T_EST_LEGS: EstLegs,
}


# ---- building and loading --------------------------------------------------------------------
def _sources(policy_dir: Path | None = None) -> list[Path]:
    protocol = FIRMWARE_DIR / "protocol"
    files = [
        FIRMWARE_DIR / "CMakeLists.txt",
        *sorted(protocol.glob("*.xml")),
        *sorted(protocol.glob("*.dbc")),
    ]
    subs = ["core", "ports/host"] + (["policy"] if policy_dir is not None else [])
    for sub in subs:
        files += [p for p in (FIRMWARE_DIR / sub).rglob("*") if p.suffix in (".c", ".h", ".txt")]
    if policy_dir is not None:
        files += [Path(policy_dir) / "policy.c", Path(policy_dir) / "policy.h"]
    return files


def _stale(lib: Path, policy_dir: Path | None = None) -> bool:
    if not lib.is_file():
        return True
    built = lib.stat().st_mtime
    return any(p.stat().st_mtime > built for p in _sources(policy_dir) if p.is_file())


@contextlib.contextmanager
def exclusive_lock(path: Path) -> Iterator[None]:
    """Hold an exclusive lock on the file `path` (created): one process at a time builds or
    generates what it guards (parallel test workers, two SITLs started together)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        yield


def dir_lock(directory: Path) -> contextlib.AbstractContextManager[None]:
    """exclusive_lock on `.<name>.lock` beside `directory`."""
    return exclusive_lock(directory.parent / f".{directory.name}.lock")


def policy_build_dir(policy_dir: str | os.PathLike[str]) -> Path:
    """Build directory of the libratfw that carries the policy in policy_dir (by content)."""
    import hashlib

    d = Path(policy_dir)
    missing = [n for n in ("policy.c", "policy.h") if not (d / n).is_file()]
    if missing:
        raise FileNotFoundError(
            f"{d}: no {', '.join(missing)}; generate the policy's C with "
            "`rat-hil export POLICY.onnx --c DIR` "
            "(or python -m rat_hil.policy.to_c POLICY.onnx DIR)"
        )
    h = hashlib.sha256((d / "policy.c").read_bytes() + (d / "policy.h").read_bytes())
    return BUILD_ROOT / f"pylib-policy-{h.hexdigest()[:12]}"


def build(build_dir: Path = BUILD_DIR, quiet: bool = True, policy_dir: Path | None = None) -> Path:
    """Configure and build libratfw with cmake (with policy_dir: an on-board policy, autonomous
    mode); returns the library path."""
    cmake = shutil.which("cmake")
    if cmake is None:
        raise RuntimeError("cmake not found: needed to build the firmware library libratfw")
    build_dir.mkdir(parents=True, exist_ok=True)
    out = subprocess.DEVNULL if quiet else None
    cmds = [
        [
            cmake,
            "-S",
            str(FIRMWARE_DIR),
            "-B",
            str(build_dir),
            "-DCMAKE_BUILD_TYPE=Release",
            "-DRATFW_BUILD_TESTS=OFF",
            "-DRATFW_BUILD_TOOLS=OFF",
            f"-DPython3_EXECUTABLE={sys.executable}",
            *(
                ["-DRATFW_WITH_POLICY=ON", f"-DRATFW_POLICY_DIR={Path(policy_dir).resolve()}"]
                if policy_dir is not None
                else []
            ),
        ],
        [cmake, "--build", str(build_dir), "--target", "ratfw"],
    ]
    for cmd in cmds:
        proc = subprocess.run(cmd, stdout=out, stderr=subprocess.PIPE, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"building libratfw failed: {' '.join(cmd)}\n{proc.stderr}")
    return build_dir / "lib" / "libratfw.so"


def forget_other_source(build_dir: Path) -> None:
    """Empty a build dir configured from another source tree (CMake refuses to reuse it).

    An installed package builds in the user's cache, keyed by version only: a second venv with
    the same version (or a reinstall to another path) finds the first one's CMakeCache.txt."""
    cache = build_dir / "CMakeCache.txt"
    if not cache.is_file():
        return
    for line in cache.read_text(errors="replace").splitlines():
        if line.startswith("CMAKE_HOME_DIRECTORY:"):
            home = Path(line.partition("=")[2])
            if home.resolve() != FIRMWARE_DIR.resolve():
                shutil.rmtree(build_dir)
            return


def cmake_build(
    build_dir: Path,
    *,
    build_type: str = "Debug",
    tests: bool = True,
    sanitize: bool = False,
    targets: Sequence[str] = (),
    extra: Sequence[str] = (),
) -> Path:
    """Configure (once) and build the firmware tree in build_dir; returns build_dir.

    Used by the pytest suites (ctest, golden-vector tool).  Serialised with a file lock so
    that parallel test workers do not build the same tree at once.
    """
    cmake = shutil.which("cmake")
    if cmake is None:
        raise RuntimeError("cmake not found")
    forget_other_source(build_dir)
    build_dir.mkdir(parents=True, exist_ok=True)
    configure = [
        cmake,
        "-S",
        str(FIRMWARE_DIR),
        "-B",
        str(build_dir),
        f"-DCMAKE_BUILD_TYPE={build_type}",
        f"-DRATFW_BUILD_TESTS={'ON' if tests else 'OFF'}",
        f"-DRATFW_SANITIZE={'ON' if sanitize else 'OFF'}",
        f"-DPython3_EXECUTABLE={sys.executable}",
        *extra,
    ]
    build_cmd = [cmake, "--build", str(build_dir), "--parallel"]
    for target in targets:
        build_cmd += ["--target", target]
    with dir_lock(build_dir):
        for cmd in (configure, build_cmd):
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stdout}\n{proc.stderr}")
    return build_dir


def ensure_built(rebuild: bool = False, policy_dir: str | os.PathLike[str] | None = None) -> Path:
    """Path of the library; builds it when missing or stale (or when rebuild is set).

    policy_dir: the library with that on-board policy ($RATFW_LIB does not apply).
    """
    if policy_dir is not None:
        pdir = Path(policy_dir)
        build_dir = policy_build_dir(pdir)
        lib = build_dir / "lib" / "libratfw.so"
        with exclusive_lock(build_dir / ".build.lock"):
            if rebuild or _stale(lib, pdir):
                build(build_dir, policy_dir=pdir)
        return lib
    env = os.environ.get("RATFW_LIB")
    if env:
        return Path(env)
    if not SOURCE_CHECKOUT and INSTALLED_LIB.is_file() and not rebuild:
        return INSTALLED_LIB  # built by pip install; the package's sources cannot change
    with exclusive_lock(BUILD_DIR / ".build.lock"):  # one builder at a time
        if rebuild or _stale(LIB_PATH):
            build()
    return LIB_PATH


_lib: ct.CDLL | None = None
_libs: dict[str, ct.CDLL] = {}


def _declare(lib: ct.CDLL) -> None:
    p = ct.c_void_p
    sigs: dict[str, tuple[Any, list[Any]]] = {
        "ratfw_sizeof": (ct.c_size_t, []),
        "ratfw_host_sizeof": (ct.c_size_t, [ct.c_int]),
        "ratfw_host_version": (ct.c_ulong, []),
        "ratfw_host_set_link": (ct.c_int, [p, ct.c_int]),
        "ratfw_host_field": (ct.c_char_p, [ct.c_int, ct.c_uint, ct.POINTER(ct.c_size_t)]),
        "ratfw_config_default": (None, [ct.POINTER(Config)]),
        "ratfw_init": (ct.c_int, [p, ct.POINTER(Config)]),
        "ratfw_step": (ct.c_int, [p, ct.POINTER(SensorSample), ct.POINTER(ServoOut)]),
        "ratfw_tick_begin": (ct.c_int, [p, ct.POINTER(ServoOut)]),
        "ratfw_tick_end": (ct.c_int, [p, ct.POINTER(SensorSample)]),
        "ratfw_step_hil": (ct.c_int, [p, ct.POINTER(ServoOut)]),
        "ratfw_rx": (ct.c_size_t, [p, ct.c_char_p, ct.c_size_t]),
        "ratfw_tx_pop": (ct.c_size_t, [p, ct.c_void_p, ct.c_size_t]),
        "ratfw_tx_pending": (ct.c_size_t, [p]),
        "ratfw_hello": (ct.c_int, [p, ct.c_uint16]),
        "ratfw_session_open": (ct.c_int, [p]),
        "ratfw_session_end": (None, [p]),
        "ratfw_set_signing_key": (None, [p, ct.c_char_p, ct.c_uint64]),
        "ratfw_take_signing_key": (ct.c_int, [p, ct.c_char_p, ct.POINTER(ct.c_uint64)]),
        "ratfw_signing_timestamp": (ct.c_uint64, [p]),
        "ratfw_set_entropy": (None, [p, ct.c_uint64]),
        "ratfw_challenge": (ct.c_uint32, [p]),
        "ratfw_paired": (ct.c_int, [p]),
        "ratfw_command": (ct.c_int, [p, ct.c_uint8]),
        "ratfw_command_param": (ct.c_int, [p, ct.c_uint8, ct.c_uint32]),
        "ratfw_sitl_take_reset": (ct.c_int, [p, ct.POINTER(ct.c_uint32)]),
        "ratfw_capabilities": (ct.c_uint32, [p]),
        "ratfw_policy_id": (ct.c_char_p, []),
        "ratfw_frames_since_host": (ct.c_uint32, [p]),
        "ratfw_set_config": (ct.c_int, [p, ct.POINTER(Config)]),
        "ratfw_set_action": (ct.c_int, [p, ct.c_uint32, ct.POINTER(ct.c_float)]),
        "ratfw_set_calibration": (ct.c_int, [p, ct.c_uint8, ct.POINTER(ServoCal)]),
        "ratfw_hil_sample": (None, [p, ct.POINTER(SensorSample), ct.c_uint32]),
        "ratfw_state": (ct.c_uint8, [p]),
        "ratfw_fault": (ct.c_uint8, [p]),
        "ratfw_flags": (ct.c_uint16, [p]),
        "ratfw_config": (ct.POINTER(Config), [p]),
        "ratfw_counters": (ct.POINTER(Counters), [p]),
        "ratfw_last_cluster": (ct.POINTER(CClusterState), [p]),
        "ratfw_calibration": (ct.POINTER(ServoCal), [p, ct.c_uint8]),
        "ratfw_calibration_hash": (ct.c_uint32, [p]),
        "ratfw_set_imu_calibration": (ct.c_int, [p, ct.POINTER(ImuCal)]),
        "ratfw_imu_calibration": (ct.POINTER(ImuCal), [p]),
        "ratfw_imu_calibration_hash": (ct.c_uint32, [p]),
        "ratfw_imu_cal_hash": (ct.c_uint32, [ct.POINTER(ImuCal)]),
        "ratfw_set_foot_calibration": (ct.c_int, [p, ct.POINTER(ct.c_float)]),
        "ratfw_set_est_servo_model": (ct.c_int, [p, ct.POINTER(EstServoModel)]),
        "ratfw_set_est_legs": (ct.c_int, [p, ct.POINTER(EstLegs)]),
        "ratfw_set_est_leg_row": (ct.c_int, [p, ct.c_uint8, ct.POINTER(ct.c_float)]),
        "ratfw_est_legs": (ct.POINTER(EstLegs), [p]),
        "ratfw_est_legs_hash_of": (ct.c_uint32, [p]),
        "ratfw_est_legs_hash": (ct.c_uint32, [ct.POINTER(EstLegs)]),
        "ratfw_est_legs_default": (None, [ct.POINTER(EstLegs)]),
        "ratfw_foot_calibration": (ct.POINTER(ct.c_float), [p]),
        "ratfw_foot_calibration_hash": (ct.c_uint32, [p]),
        "ratfw_foot_cal_hash": (ct.c_uint32, [ct.POINTER(ct.c_float)]),
        "ratfw_tick_count": (ct.c_uint32, [p]),
        "ratfw_cluster_init": (None, [ct.POINTER(CClusterFilter), ct.c_uint8]),
        "ratfw_cluster_reset": (None, [ct.POINTER(CClusterFilter)]),
        "ratfw_cluster_begin": (None, [ct.POINTER(CClusterFilter)]),
        "ratfw_cluster_add": (
            None,
            [
                ct.POINTER(CClusterFilter),
                ct.POINTER(ct.c_float),
                ct.POINTER(ct.c_float),
                ct.POINTER(ct.c_float),
                ct.c_uint8,
            ],
        ),
        "ratfw_cluster_close": (
            ct.c_int,
            [ct.POINTER(CClusterFilter), ct.c_uint32, ct.c_uint16, ct.POINTER(CClusterState)],
        ),
        "ratfw_servo_cal_default": (None, [ct.POINTER(ServoCal)]),
        "ratfw_servo_cal_valid": (ct.c_int, [ct.POINTER(ServoCal)]),
        "ratfw_servo_map": (
            ct.c_uint32,
            [ct.POINTER(ServoCal), ct.c_float, ct.POINTER(ct.c_float), ct.POINTER(ct.c_uint16)],
        ),
        "ratfw_servo_angle_to_us": (
            ct.c_uint32,
            [ct.POINTER(ServoCal), ct.c_float, ct.POINTER(ct.c_float), ct.POINTER(ct.c_uint16)],
        ),
        "ratfw_servo_neutral_us": (ct.c_uint16, [ct.POINTER(ServoCal)]),
        "ratfw_servo_us_to_angle": (ct.c_float, [ct.POINTER(ServoCal), ct.c_float]),
        "ratfw_servo_cal_hash": (ct.c_uint32, [ct.POINTER(ServoCal), ct.c_uint32]),
    }
    for name, (res, args) in sigs.items():
        fn = getattr(lib, name)
        fn.restype = res
        fn.argtypes = args


def load(path: str | os.PathLike[str] | None = None) -> ct.CDLL:
    """Load (building if needed) libratfw once and check the struct layouts."""
    global _lib
    if _lib is not None and path is None:
        return _lib
    if path is not None and str(path) in _libs:
        return _libs[str(path)]
    lib = ct.CDLL(str(path if path is not None else ensure_built()))
    _declare(lib)
    problems = abi_mismatches(lib)
    if problems:
        raise RuntimeError(
            "libratfw ABI mismatch (the ctypes mirrors in rat_hil/native/ratfw.py and the C "
            "headers differ; rebuild with rat_hil.native.ratfw.ensure_built(rebuild=True) or "
            "update the mirror):\n  " + "\n  ".join(problems)
        )
    if path is None:
        _lib = lib
    else:
        _libs[str(path)] = lib
    return lib


def c_fields(lib: ct.CDLL, which: int) -> list[tuple[str, int]]:
    """(name, offset) of each field of a core type, as the C compiler laid it out."""
    out: list[tuple[str, int]] = []
    offset = ct.c_size_t()
    while (name := lib.ratfw_host_field(which, len(out), ct.byref(offset))) is not None:
        out.append((name.decode(), offset.value))
    return out


def abi_mismatches(lib: ct.CDLL) -> list[str]:
    """Differences between the ctypes mirrors and the C structs: size, field names, offsets."""
    problems = []
    for which, mirror in _ABI.items():
        size = lib.ratfw_host_sizeof(which)
        if size != ct.sizeof(mirror):
            problems.append(
                f"{mirror.__name__} is {size} bytes in C, {ct.sizeof(mirror)} in Python"
            )
        py = [(name, getattr(mirror, name).offset) for name, *_ in mirror._fields_]
        c = c_fields(lib, which)
        if py != c:
            pairs = enumerate(zip(c, py, strict=False))
            diff = next(
                (f"field {i}: C {a}, Python {b}" for i, (a, b) in pairs if a != b),
                f"C has {len(c)} fields, Python {len(py)}",
            )
            problems.append(f"{mirror.__name__} layout differs ({diff}, as (name, offset))")
    return problems


# ---- helpers ---------------------------------------------------------------------------------
def _f32_array(values: Iterable[float], n: int) -> Any:
    arr = np.asarray(list(values) if not isinstance(values, np.ndarray) else values, np.float32)
    if arr.shape != (n,):
        raise ValueError(f"expected {n} values, got shape {arr.shape}")
    return (ct.c_float * n)(*arr.tolist())


def contact_bits(contact: Any) -> int:
    """Contact bits from an int mask or a sequence of 4 booleans (FL, FR, RL, RR)."""
    if isinstance(contact, (int, np.integer)):
        return int(contact) & 0x0F
    return int(sum(1 << k for k in range(N_FEET) if bool(contact[k])))


def make_sample(reading: Any = None, **fields: Any) -> SensorSample:
    """A SensorSample from an object or mapping with vel, gyro, quat and contact/contacts
    (acc and foot_force optional), or from keyword arguments."""
    data: dict[str, Any] = {}
    if reading is not None:
        if isinstance(reading, dict):
            data.update(reading)
        else:
            for name in ("acc", "gyro", "vel", "quat", "foot_force", "contact", "contacts"):
                if hasattr(reading, name):
                    data[name] = getattr(reading, name)
    data.update(fields)
    s = SensorSample()
    for name, n in (("acc", 3), ("gyro", 3), ("vel", 3), ("quat", 4), ("foot_force", 4)):
        if name in data and data[name] is not None:
            setattr(s, name, _f32_array(data[name], n))
    if "quat" not in data:
        s.quat[0] = 1.0
    c = data.get("contacts", data.get("contact", 0))
    s.contacts = contact_bits(c)
    return s


def _to_cluster_state(c: CClusterState) -> ClusterState:
    return ClusterState(
        cluster_id=int(c.cluster_id),
        vel=np.array(c.vel[:], np.float32),
        gyro=np.array(c.gyro[:], np.float32),
        quat=np.array(c.quat[:], np.float32),
        contact=np.array([(c.contacts >> k) & 1 for k in range(N_FEET)], bool),
        n_air=int(c.n_air),
        n_ticks=int(c.n_ticks),
        flags=int(c.flags),
    )


@dataclass(frozen=True)
class Outputs:
    """Servo outputs of one tick (ratfw_servo_out_t)."""

    pulse_us: np.ndarray  # (8,) uint16, 0 = no pulse
    angle_rad: np.ndarray  # (8,) float32, applied (limited) angle
    tick: int
    cluster_id: int
    flags: int
    state: int
    enabled: bool
    tick_in_cluster: int

    @classmethod
    def from_c(cls, o: ServoOut) -> Outputs:
        return cls(
            pulse_us=np.array(o.pulse_us[:], np.uint16),
            angle_rad=np.array(o.angle_rad[:], np.float32),
            tick=int(o.tick),
            cluster_id=int(o.cluster_id),
            flags=int(o.flags),
            state=int(o.state),
            enabled=bool(o.enabled),
            tick_in_cluster=int(o.tick_in_cluster),
        )


# ---- the time-cluster filter -----------------------------------------------------------------
class CCluster:
    """The C time-cluster filter, with the interface of rat_hil.core.cluster.TimeCluster."""

    def __init__(self, mode: str = "mean") -> None:
        if mode not in OBS_MODES:
            raise ValueError(f"mode must be one of {tuple(OBS_MODES)}, got {mode!r}")
        self._lib = load()
        self.mode = mode
        self._c = CClusterFilter()
        self._lib.ratfw_cluster_init(ct.byref(self._c), OBS_MODES[mode])

    @property
    def k(self) -> int:
        return int(self._c.k)

    @property
    def n_air(self) -> int:
        return int(self._c.n_air)

    def reset(self) -> None:
        self._lib.ratfw_cluster_reset(ct.byref(self._c))

    def add(self, reading: Any) -> None:
        s = make_sample(reading)
        self._lib.ratfw_cluster_add(ct.byref(self._c), s.vel, s.gyro, s.quat, s.contacts)

    def close(self, cluster_id: int, flags: int = 0) -> ClusterState:
        out = CClusterState()
        if self._lib.ratfw_cluster_close(ct.byref(self._c), cluster_id, flags, ct.byref(out)):
            raise RuntimeError("cannot close a time cluster that received no tick")
        return _to_cluster_state(out)


# ---- servo mapping ---------------------------------------------------------------------------
def servo_cal(
    centre_us: float | None = None,
    us_per_rad: float | None = None,
    min_rad: float | None = None,
    max_rad: float | None = None,
    min_us: int | None = None,
    max_us: int | None = None,
    direction: int | None = None,
) -> ServoCal:
    """A servo calibration; unspecified fields take the firmware's defaults (its
    ratfw_servo_cal_default: the one owner, no copy of the numbers here)."""
    cal = ServoCal()
    load().ratfw_servo_cal_default(ct.byref(cal))
    given = {
        "centre_us": centre_us,
        "us_per_rad": us_per_rad,
        "min_rad": min_rad,
        "max_rad": max_rad,
        "min_us": min_us,
        "max_us": max_us,
        "direction": direction,
    }
    for name, value in given.items():
        if value is not None:
            setattr(cal, name, value)
    return cal


def servo_cal_valid(cal: ServoCal) -> bool:
    """Whether the firmware would take this calibration (ratfw_servo_cal_valid)."""
    return bool(load().ratfw_servo_cal_valid(ct.byref(cal)))


def _cal(cal: ServoCal | None) -> ServoCal:
    return cal if cal is not None else servo_cal()


def servo_map(action: float, cal: ServoCal | None = None) -> tuple[float, int, int]:
    """Normalised action -> (applied angle rad, pulse us, RATFW_MAP_* bits)."""
    q, us = ct.c_float(), ct.c_uint16()
    bits = load().ratfw_servo_map(ct.byref(_cal(cal)), action, ct.byref(q), ct.byref(us))
    return q.value, us.value, int(bits)


def angle_to_us(angle_rad: float, cal: ServoCal | None = None) -> tuple[float, int, int]:
    """Angle -> (applied angle rad, pulse us, bits)."""
    q, us = ct.c_float(), ct.c_uint16()
    bits = load().ratfw_servo_angle_to_us(ct.byref(_cal(cal)), angle_rad, ct.byref(q), ct.byref(us))
    return q.value, us.value, int(bits)


def us_to_angle(pulse_us: float, cal: ServoCal | None = None) -> float:
    """Pulse width -> servo angle (the SITL's inverse mapping)."""
    return float(load().ratfw_servo_us_to_angle(ct.byref(_cal(cal)), pulse_us))


def calibration_hash(cals: Sequence[ServoCal]) -> int:
    arr = (ServoCal * len(cals))(*cals)
    return int(load().ratfw_servo_cal_hash(arr, len(cals)))


def imu_cal(
    gyro_bias: Sequence[float] = (0.0, 0.0, 0.0),
    acc_offset: Sequence[float] = (0.0, 0.0, 0.0),
    acc_scale: Sequence[float] = (1.0, 1.0, 1.0),
    mounting: Sequence[float] = (1.0, 0.0, 0.0, 0.0),
) -> ImuCal:
    """An IMU calibration (the defaults are the firmware's identity)."""
    return ImuCal(
        _f32_array(gyro_bias, 3),
        _f32_array(acc_offset, 3),
        _f32_array(acc_scale, 3),
        _f32_array(mounting, 4),
    )


def imu_calibration_hash(cal: ImuCal) -> int:
    """ratfw_imu_cal_hash: what RAT_CALIB_IMU.imu_calibration_hash reports for these values."""
    return int(load().ratfw_imu_cal_hash(ct.byref(cal)))


def foot_calibration_hash(threshold: Sequence[float]) -> int:
    """ratfw_foot_cal_hash: what RAT_CALIB_FEET.foot_calibration_hash reports for these
    thresholds (NaN: none)."""
    return int(load().ratfw_foot_cal_hash(_f32_array(threshold, N_FEET)))


def est_legs_hash(table: Any) -> int:
    """ratfw_est_legs_hash: what RAT_EST_LEGS.leg_table_hash reports for this (4, 3, 10)
    table (as float32)."""
    return int(load().ratfw_est_legs_hash(ct.byref(EstLegs.of(table))))


def default_est_legs() -> Any:
    """ratfw_est_legs_default: the generated leg table (the twin's), (4, 3, 10) float32."""
    t = EstLegs()
    load().ratfw_est_legs_default(ct.byref(t))
    return t.array()


# ---- the whole firmware ----------------------------------------------------------------------
class Firmware:
    """One firmware instance (a caller-owned ratfw_t) driven from Python.

    Keyword arguments override the defaults of ratfw_config_default(): tick_hz, robot_id,
    watchdog_ticks (0 = off), n_step, obs_mode ("mean"/"last" or 0/1), lockstep, telemetry,
    hil, system_id, component_id, port_caps. lib_path: a libratfw other than the default one
    (e.g. ensure_built(policy_dir=...), a firmware with an on-board policy). link: the
    transport, "mavlink" (bytes of MAVLink 2 frames) or "can" (13-byte CAN frame records,
    docs/can.md) in rx() and out of tx().
    """

    def __init__(
        self,
        lib_path: str | os.PathLike[str] | None = None,
        link: str = "mavlink",
        **config: Any,
    ) -> None:
        self._lib = load(lib_path)
        size = self._lib.ratfw_sizeof()
        self._buf = (ct.c_uint64 * ((size + 7) // 8))()  # 8-byte aligned storage
        self._fw = ct.cast(self._buf, ct.c_void_p)
        cfg = Config()
        self._lib.ratfw_config_default(ct.byref(cfg))
        for key, value in config.items():
            if key == "obs_mode" and isinstance(value, str):
                value = OBS_MODES[value]
            if not hasattr(cfg, key):
                raise TypeError(f"unknown firmware config field {key!r}")
            setattr(cfg, key, value)
        if self._lib.ratfw_init(self._fw, ct.byref(cfg)) != RESULT_ACCEPTED:
            raise ValueError(f"invalid firmware configuration {config}")
        if link not in LINKS:
            raise ValueError(f"link must be one of {tuple(LINKS)}, got {link!r}")
        if link != "mavlink" and self._lib.ratfw_host_set_link(self._fw, LINKS[link]) != 0:
            raise RuntimeError(f"the firmware refused the {link} link")
        self.link = link
        self._out = ServoOut()
        self._tx = ct.create_string_buffer(4096)

    # ticks
    def step(self, sample: Any = None) -> tuple[int, Outputs]:
        s = sample if isinstance(sample, SensorSample) or sample is None else make_sample(sample)
        r = self._lib.ratfw_step(
            self._fw, ct.byref(s) if s is not None else None, ct.byref(self._out)
        )
        return int(r), Outputs.from_c(self._out)

    def tick_begin(self) -> tuple[int, Outputs]:
        r = self._lib.ratfw_tick_begin(self._fw, ct.byref(self._out))
        return int(r), Outputs.from_c(self._out)

    def tick_end(self, sample: Any = None) -> int:
        s = sample if isinstance(sample, SensorSample) or sample is None else make_sample(sample)
        return int(self._lib.ratfw_tick_end(self._fw, ct.byref(s) if s is not None else None))

    def step_hil(self) -> tuple[int, Outputs]:
        r = self._lib.ratfw_step_hil(self._fw, ct.byref(self._out))
        return int(r), Outputs.from_c(self._out)

    # link
    def rx(self, data: bytes) -> int:
        data = bytes(data)
        return int(self._lib.ratfw_rx(self._fw, data, len(data)))

    def set_link(self, link: str) -> int:
        """Change the transport ("mavlink" or "can"; disarmed only, ends the session):
        RESULT_ACCEPTED, RESULT_DENIED while armed."""
        if link not in LINKS:
            raise ValueError(f"link must be one of {tuple(LINKS)}, got {link!r}")
        r = int(self._lib.ratfw_host_set_link(self._fw, LINKS[link]))
        if r == RESULT_ACCEPTED:
            self.link = link
        return r

    def tx(self) -> bytes:
        """Drain every pending outgoing byte."""
        chunks = []
        while True:
            n = self._lib.ratfw_tx_pop(self._fw, self._tx, len(self._tx))
            if n == 0:
                return b"".join(chunks)
            chunks.append(self._tx.raw[:n])

    @property
    def tx_pending(self) -> int:
        return int(self._lib.ratfw_tx_pending(self._fw))

    # logical messages as direct calls
    def hello(self, protocol_version: int = PROTOCOL_VERSION) -> int:
        return int(self._lib.ratfw_hello(self._fw, protocol_version))

    def command(self, cmd: int, param: int = 0) -> int:
        return int(self._lib.ratfw_command_param(self._fw, cmd, param & 0xFFFFFFFF))

    def sitl_take_reset(self) -> int | None:
        """The seed of a RAT_CMD_SITL_RESET accepted since the last call, else None."""
        seed = ct.c_uint32()
        if self._lib.ratfw_sitl_take_reset(self._fw, ct.byref(seed)):
            return int(seed.value)
        return None

    def arm(self) -> int:
        """Open a session (if none is open) and arm."""
        if not self.session_open:
            self.hello()
        return self.command(CMD_ARM)

    @property
    def session_open(self) -> bool:
        return bool(self._lib.ratfw_session_open(self._fw))

    # signing (the port's side: load the stored key, store a new one)
    def set_signing_key(self, key: bytes, timestamp: int = 0) -> None:
        """Load a 32-byte key (all zero: unpaired) and the newest timestamp seen."""
        if len(key) != KEY_LEN:
            raise ValueError(f"a signing key has {KEY_LEN} bytes, got {len(key)}")
        self._lib.ratfw_set_signing_key(self._fw, bytes(key), int(timestamp))

    def take_signing_key(self) -> tuple[bytes, int] | None:
        """(key, timestamp) set by RAT_SETUP_SIGNING since the last call, else None."""
        buf = ct.create_string_buffer(KEY_LEN)
        ts = ct.c_uint64()
        if self._lib.ratfw_take_signing_key(self._fw, buf, ct.byref(ts)):
            return buf.raw[:KEY_LEN], int(ts.value)
        return None

    @property
    def signing_timestamp(self) -> int:
        return int(self._lib.ratfw_signing_timestamp(self._fw))

    def set_entropy(self, seed: int) -> None:
        """The port's entropy at boot (ratfw_set_entropy): a new session challenge."""
        self._lib.ratfw_set_entropy(self._fw, int(seed) & 0xFFFFFFFFFFFFFFFF)

    @property
    def challenge(self) -> int:
        """The nonce the next signed hello must carry (RAT_INFO.challenge)."""
        return int(self._lib.ratfw_challenge(self._fw))

    @property
    def paired(self) -> bool:
        return bool(self._lib.ratfw_paired(self._fw))

    def disarm(self) -> int:
        return self.command(CMD_DISARM)

    def set_config(self, **changes: Any) -> int:
        cfg = Config.from_buffer_copy(self._lib.ratfw_config(self._fw).contents)
        for key, value in changes.items():
            if key == "obs_mode" and isinstance(value, str):
                value = OBS_MODES[value]
            setattr(cfg, key, value)
        return int(self._lib.ratfw_set_config(self._fw, ct.byref(cfg)))

    def set_action(self, cluster_id: int, action: Sequence[float]) -> int:
        return int(self._lib.ratfw_set_action(self._fw, cluster_id, _f32_array(action, N_SERVOS)))

    def set_calibration(self, servo: int, cal: ServoCal) -> int:
        return int(self._lib.ratfw_set_calibration(self._fw, servo, ct.byref(cal)))

    def set_imu_calibration(self, cal: ImuCal) -> int:
        return int(self._lib.ratfw_set_imu_calibration(self._fw, ct.byref(cal)))

    @property
    def imu_calibration(self) -> ImuCal:
        return ImuCal.from_buffer_copy(self._lib.ratfw_imu_calibration(self._fw).contents)

    @property
    def imu_calibration_hash(self) -> int:
        return int(self._lib.ratfw_imu_calibration_hash(self._fw))

    def set_foot_calibration(self, threshold: Sequence[float]) -> int:
        """ratfw_set_foot_calibration: 4 thresholds (NaN: that foot keeps the port's bit)."""
        return int(self._lib.ratfw_set_foot_calibration(self._fw, _f32_array(threshold, N_FEET)))

    def set_est_servo_model(self, model: EstServoModel) -> int:
        """ratfw_set_est_servo_model: the robot's servo model for the estimator (the port's
        job at boot; only while DISARMED)."""
        return int(self._lib.ratfw_set_est_servo_model(self._fw, ct.byref(model)))

    def set_est_legs(self, table: Any) -> int:
        """ratfw_set_est_legs: the estimator's leg table, (4, 3, 10) (a port's job at boot, as
        from its storage; only while DISARMED)."""
        return int(self._lib.ratfw_set_est_legs(self._fw, ct.byref(EstLegs.of(table))))

    @property
    def est_legs(self) -> Any:
        """The leg table in use, (4, 3, 10) float32."""
        return self._lib.ratfw_est_legs(self._fw).contents.array()

    @property
    def est_legs_hash(self) -> int:
        return int(self._lib.ratfw_est_legs_hash_of(self._fw))

    @property
    def foot_calibration(self) -> tuple[float, ...]:
        p = self._lib.ratfw_foot_calibration(self._fw)
        return tuple(float(p[k]) for k in range(N_FEET))

    @property
    def foot_calibration_hash(self) -> int:
        return int(self._lib.ratfw_foot_calibration_hash(self._fw))

    def hil_sample(self, sample: Any, host_tick: int) -> None:
        s = sample if isinstance(sample, SensorSample) else make_sample(sample)
        self._lib.ratfw_hil_sample(self._fw, ct.byref(s), host_tick)

    # inspection
    @property
    def state(self) -> int:
        return int(self._lib.ratfw_state(self._fw))

    @property
    def fault(self) -> int:
        return int(self._lib.ratfw_fault(self._fw))

    @property
    def flags(self) -> int:
        return int(self._lib.ratfw_flags(self._fw))

    @property
    def tick_count(self) -> int:
        return int(self._lib.ratfw_tick_count(self._fw))

    @property
    def config(self) -> dict[str, Any]:
        c = self._lib.ratfw_config(self._fw).contents
        return {name: getattr(c, name) for name, _ in Config._fields_}

    @property
    def counters(self) -> dict[str, int]:
        c = self._lib.ratfw_counters(self._fw).contents
        return {name: int(getattr(c, name)) for name, _ in Counters._fields_}

    @property
    def last_cluster(self) -> ClusterState:
        return _to_cluster_state(self._lib.ratfw_last_cluster(self._fw).contents)

    @property
    def last_cluster_tick(self) -> int:
        return int(self._lib.ratfw_last_cluster(self._fw).contents.tick)

    def calibration(self, servo: int) -> ServoCal:
        ptr = self._lib.ratfw_calibration(self._fw, servo)
        if not ptr:
            raise IndexError(servo)
        return ServoCal.from_buffer_copy(ptr.contents)

    @property
    def calibration_hash(self) -> int:
        return int(self._lib.ratfw_calibration_hash(self._fw))

    @property
    def frames_since_host(self) -> int:
        """Watchdog frames since the last valid host frame (not the lockstep cluster ticks)."""
        return int(self._lib.ratfw_frames_since_host(self._fw))

    @property
    def policy_id(self) -> str:
        """Id of the on-board policy ("" for a firmware without one)."""
        return (self._lib.ratfw_policy_id() or b"").decode("ascii")

    @property
    def capabilities(self) -> int:
        """RAT_INFO.capabilities: the core's bits and the port's (port_caps)."""
        return int(self._lib.ratfw_capabilities(self._fw))


__all__ = [
    "CCluster",
    "Firmware",
    "Outputs",
    "SensorSample",
    "ServoCal",
    "ImuCal",
    "imu_cal",
    "imu_calibration_hash",
    "foot_calibration_hash",
    "angle_to_us",
    "build",
    "calibration_hash",
    "cmake_build",
    "ensure_built",
    "load",
    "make_sample",
    "servo_cal",
    "servo_cal_valid",
    "servo_map",
    "us_to_angle",
]
