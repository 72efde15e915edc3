"""The ctypes mirrors of the firmware core's C structures (ratfw.h and the estimator's
headers), and their check against the compiled library: each mirror's size, field names and
offsets as the C compiler laid them out (ratfw_host_sizeof / ratfw_host_field;
rat_hil.native.binding.load refuses a library that differs)."""

from __future__ import annotations

import ctypes as ct
from typing import Any

import numpy as np

from rat_hil.core.config import N_FEET, N_SERVOS  # checked against C: abi_mismatches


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

ABI = {  # enum ratfw_host_type -> mirror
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
    for which, mirror in ABI.items():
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
