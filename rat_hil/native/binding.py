"""ctypes binding of the firmware core (libratfw, firmware/ports/host): the library loaded once
with its functions' signatures, the enum values of ratfw.h, and the core's pure functions: the
time-cluster filter (for C-vs-Python parity), the servo mapping (the SITL uses the inverse,
pulse -> angle) and the calibration hashes. The whole firmware is rat_hil.native.firmware,
the build rat_hil.native.build, the structure mirrors rat_hil.native.structs.

    from rat_hil.native.binding import CCluster, servo_map
"""

from __future__ import annotations

import ctypes as ct
import os
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from rat_hil import protocol as _protocol
from rat_hil.core.cluster import ClusterState
from rat_hil.core.config import N_FEET
from rat_hil.core.config import OBS_MODES as _OBS_MODES
from rat_hil.native.build import ensure_built
from rat_hil.native.structs import (
    CClusterFilter,
    CClusterState,
    Config,
    Counters,
    EstLegs,
    EstServoModel,
    ImuCal,
    SensorSample,
    ServoCal,
    ServoOut,
    abi_mismatches,
)

# enum values of ratfw.h: the dialect's (rat_hil.protocol owns them on the host; the
# firmware checks its own against the same XML at compile time)
STATE_NAMES = {k: v.lower() for k, v in _protocol.STATE_NAMES.items()}
STEP_ERROR, STEP_IDLE, STEP_TICK, STEP_CLUSTER_DONE = -1, 0, 1, 2
STEP_WAITING, STEP_OPEN, STEP_NO_SAMPLE = 3, 4, 5
OBS_MODES = {mode: i for i, mode in enumerate(_OBS_MODES)}  # core.config: index = value
MAP_ACTION_CLAMPED, MAP_LIMITED = 1, 2
#: the transports of ratfw_host_set_link (enum ratfw_host_link)
LINKS = {"mavlink": 0, "can": 1}
#: bytes of one CAN frame record in ratfw_rx / the TX ring (RATFW_CAN_RECORD_LEN, docs/can.md)
CAN_RECORD_LEN = 13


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
        "ratfw_est_servo_model": (ct.POINTER(EstServoModel), [p]),
        "ratfw_est_servo_model_hash_of": (ct.c_uint32, [p]),
        "ratfw_est_servo_model_hash": (ct.c_uint32, [ct.POINTER(EstServoModel)]),
        "ratfw_est_servo_model_check": (ct.c_uint8, [ct.POINTER(EstServoModel)]),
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
        "ratfw_host_servo_map_batch": (None, [ct.POINTER(ServoCal), ct.c_uint32, p, p]),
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
            "libratfw ABI mismatch (the ctypes mirrors in rat_hil/native/structs.py and the C "
            "headers differ; rebuild with rat_hil.native.build.ensure_built(rebuild=True) or "
            "update the mirror):\n  " + "\n  ".join(problems)
        )
    if path is None:
        _lib = lib
    else:
        _libs[str(path)] = lib
    return lib


# ---- samples ---------------------------------------------------------------------------------
def f32_array(values: Iterable[float], n: int) -> Any:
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
            setattr(s, name, f32_array(data[name], n))
    if "quat" not in data:
        s.quat[0] = 1.0
    c = data.get("contacts", data.get("contact", 0))
    s.contacts = contact_bits(c)
    return s


def to_cluster_state(c: CClusterState) -> ClusterState:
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
        return to_cluster_state(out)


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


def servo_map_batch(actions: Any, cal: ServoCal | None = None) -> np.ndarray:
    """The applied angles (rad, float32, actions' shape) of servo_map for every action, in
    one call (ratfw_host_servo_map_batch: ratfw_servo_map on each float32 action)."""
    a = np.ascontiguousarray(actions, np.float32)
    out = np.empty_like(a)
    load().ratfw_host_servo_map_batch(ct.byref(_cal(cal)), a.size, a.ctypes.data, out.ctypes.data)
    return out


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
        f32_array(gyro_bias, 3),
        f32_array(acc_offset, 3),
        f32_array(acc_scale, 3),
        f32_array(mounting, 4),
    )


def imu_calibration_hash(cal: ImuCal) -> int:
    """ratfw_imu_cal_hash: what RAT_CALIB_IMU.imu_calibration_hash reports for these values."""
    return int(load().ratfw_imu_cal_hash(ct.byref(cal)))


def foot_calibration_hash(threshold: Sequence[float]) -> int:
    """ratfw_foot_cal_hash: what RAT_CALIB_FEET.foot_calibration_hash reports for these
    thresholds (NaN: none)."""
    return int(load().ratfw_foot_cal_hash(f32_array(threshold, N_FEET)))


def est_legs_hash(table: Any) -> int:
    """ratfw_est_legs_hash: what RAT_EST_LEGS.leg_table_hash reports for this (4, 3, 10)
    table (as float32)."""
    return int(load().ratfw_est_legs_hash(ct.byref(EstLegs.of(table))))


def est_servo_model_hash(model: EstServoModel) -> int:
    """ratfw_est_servo_model_hash: what RAT_EST_SERVO.servo_model_hash reports for it."""
    return int(load().ratfw_est_servo_model_hash(ct.byref(model)))


def est_servo_model_check(model: EstServoModel) -> int:
    """ratfw_est_servo_model_check: the RAT_EST_SERVO.refused bits of a model (0: valid)."""
    return int(load().ratfw_est_servo_model_check(ct.byref(model)))


def default_est_legs() -> Any:
    """ratfw_est_legs_default: the generated leg table (the twin's), (4, 3, 10) float32."""
    t = EstLegs()
    load().ratfw_est_legs_default(ct.byref(t))
    return t.array()
