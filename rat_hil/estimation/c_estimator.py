"""ctypes binding of the firmware's estimator (ratfw_estimator.c in libratfw).

    est = CEstimator(tick_hz=60.0)
    out = est.step(acc, gyro, contacts, angles)   # EstimatorOutput, float32 values

The same C code as on the MCU; SimRobot's "estimated" observation runs it, so the sim path and
the firmware path (SITL, robot) share one estimator.
"""

from __future__ import annotations

import ctypes as ct
from collections.abc import Sequence
from typing import Any

import numpy as np

from rat_hil.core.config import DEFAULT_TICK_HZ, N_SERVOS
from rat_hil.estimation.output import EstimatorOutput, contact_array
from rat_hil.estimation.params import EstimatorParams
from rat_hil.native.binding import load

# the mirrors live with the others: load() checks their layout
from rat_hil.native.structs import HOST_T_ESTIMATOR, EstLegs, EstOut, EstServoModel

_F3 = ct.c_float * 3
_F8 = ct.c_float * N_SERVOS
_declared: set[int] = set()
#: ratfw_est_step with raw pointers, for step_ticks: the rows of numpy arrays go to C as they
#: are (the declared argtypes take ctypes arrays, one conversion per argument and tick)
_STEP_RAW = ct.CFUNCTYPE(
    None, ct.c_void_p, ct.c_void_p, ct.c_void_p, ct.c_uint8, ct.c_void_p, ct.c_void_p
)
_OUT_FLOATS = ct.sizeof(EstOut) // ct.sizeof(ct.c_float)


def _lib() -> Any:
    lib = load()
    if id(lib) not in _declared:
        p = ct.c_void_p
        lib.ratfw_est_init.argtypes = [p, ct.c_float]
        lib.ratfw_est_init.restype = None
        lib.ratfw_est_reset.argtypes = [p]
        lib.ratfw_est_reset.restype = None
        lib.ratfw_est_step.argtypes = [p, _F3, _F3, ct.c_uint8, _F8, ct.POINTER(EstOut)]
        lib.ratfw_est_step.restype = None
        lib.ratfw_est_biases.argtypes = [p, _F3, _F3]
        lib.ratfw_est_biases.restype = None
        lib.ratfw_est_set_servo_model.argtypes = [p, ct.POINTER(EstServoModel)]
        lib.ratfw_est_set_servo_model.restype = ct.c_int
        lib.ratfw_est_set_legs.argtypes = [p, ct.POINTER(EstLegs)]
        lib.ratfw_est_set_legs.restype = ct.c_int
        lib.ratfw_est_set_lin_acc_comp.argtypes = [p, ct.c_float]
        lib.ratfw_est_set_lin_acc_comp.restype = ct.c_int
        lib.ratfw_est_rearm.argtypes = [p]
        lib.ratfw_est_rearm.restype = None
        lib.ratfw_host_est_step_batch.argtypes = [p, ct.c_uint32, ct.c_uint32, p, p, p, p, p]
        lib.ratfw_host_est_step_batch.restype = None
        _declared.add(id(lib))
    return lib


def _bits(contacts: int | Sequence[bool] | np.ndarray) -> int:
    c = contact_array(contacts).tolist()
    return (c[0] << 0) | (c[1] << 1) | (c[2] << 2) | (c[3] << 3)


class CEstimator:
    """The C estimator with Python-side state storage (ratfw_est_t, caller-owned)."""

    def __init__(
        self, tick_hz: float = DEFAULT_TICK_HZ, servo_model: EstimatorParams | None = None
    ) -> None:
        """`servo_model`: the robot's servo model and leg table, from these parameters'
        servo_speed, joint_tau, servo_latency_ticks and legs, and their lin_acc_comp (the
        rest of the C core's tuning is compiled in; None: the default servo model, the
        generated leg table, the legacy twin's, and no linear acceleration compensation)."""
        self._lib = _lib()
        size = int(self._lib.ratfw_host_sizeof(HOST_T_ESTIMATOR))  # ratfw_est_t: opaque
        self._buf = ct.create_string_buffer(size)
        self._e = ct.cast(self._buf, ct.c_void_p)
        self._out = EstOut()
        self._acc, self._gyro, self._ang = _F3(), _F3(), _F8()
        self._step_raw: Any = None
        self._lib.ratfw_est_init(self._e, float(tick_hz))
        if servo_model is not None:
            m = EstServoModel.of(servo_model)
            if self._lib.ratfw_est_set_servo_model(self._e, ct.byref(m)) != 0:
                raise ValueError(f"the firmware's estimator refused the servo model {m}")
            comp = servo_model.lin_acc_comp
            if comp and self._lib.ratfw_est_set_lin_acc_comp(self._e, float(comp)) != 0:
                raise ValueError(f"the firmware's estimator refused lin_acc_comp {comp!r}")
            if servo_model.legs is not None:
                legs = EstLegs.of(servo_model.legs)
                if self._lib.ratfw_est_set_legs(self._e, ct.byref(legs)) != 0:
                    raise ValueError(
                        "the firmware's estimator refused the leg table (a coefficient not "
                        "finite or above 1 in magnitude)"
                    )

    def reset(self) -> None:
        """ratfw_est_reset: start over as at power-up (servo model and leg table kept)."""
        self._lib.ratfw_est_reset(self._e)

    def rearm(self) -> None:
        """ratfw_est_rearm: an episode's start on a robot (attitude and biases kept, heading
        zeroed, velocity and leg odometry restarted)."""
        self._lib.ratfw_est_rearm(self._e)

    def step_ticks(
        self, acc: np.ndarray, gyro: np.ndarray, contacts: np.ndarray, angles: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """k ticks of `step` with the same commanded angles (one time cluster): acc, gyro
        (k, 3), contacts (k, 4) bool -> vel (k, 3), gyro (k, 3), quat (k, 4), float32, bit
        for bit k step() calls (the same float32 inputs, the same C function)."""
        if self._step_raw is None:
            self._step_raw = _STEP_RAW(ct.cast(self._lib.ratfw_est_step, ct.c_void_p).value)
        a32 = np.ascontiguousarray(acc, np.float32)
        g32 = np.ascontiguousarray(gyro, np.float32)
        ang = np.ascontiguousarray(angles, np.float32)
        c = np.asarray(contacts, bool)
        bits = (c[:, 0] | (c[:, 1] << 1) | (c[:, 2] << 2) | (c[:, 3] << 3)).tolist()
        k = a32.shape[0]
        out = np.empty((k, _OUT_FLOATS), np.float32)
        pa, pg, po, pang = a32.ctypes.data, g32.ctypes.data, out.ctypes.data, ang.ctypes.data
        step, e = self._step_raw, self._e
        for i in range(k):
            step(e, pa + 12 * i, pg + 12 * i, bits[i], pang, po + 4 * _OUT_FLOATS * i)
        return out[:, 0:3], out[:, 3:6], out[:, 6:10]

    def step(
        self, acc: Any, gyro: Any, contacts: int | Sequence[bool] | np.ndarray, angles: Any
    ) -> EstimatorOutput:
        self._acc[:] = np.asarray(acc, np.float64).tolist()
        self._gyro[:] = np.asarray(gyro, np.float64).tolist()
        self._ang[:] = np.asarray(angles, np.float64).tolist()
        self._lib.ratfw_est_step(
            self._e, self._acc, self._gyro, _bits(contacts), self._ang, ct.byref(self._out)
        )
        ab, gb = _F3(), _F3()
        self._lib.ratfw_est_biases(self._e, ab, gb)
        o = self._out
        return EstimatorOutput(  # copies of the C floats, bit for bit
            vel=np.frombuffer(o.vel, np.float32).copy(),
            gyro=np.frombuffer(o.gyro, np.float32).copy(),
            quat=np.frombuffer(o.quat, np.float32).copy(),
            acc_bias=np.frombuffer(ab, np.float32).copy(),
            gyro_bias=np.frombuffer(gb, np.float32).copy(),
        )


def step_ticks_batch(
    estimators: Sequence[CEstimator],
    acc: np.ndarray,
    gyro: np.ndarray,
    contacts: np.ndarray,
    angles: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CEstimator.step_ticks of g estimators in one C call (ratfw_host_est_step_batch, the
    same ratfw_est_step per tick, without the GIL): acc, gyro (g, k, 3), contacts (g, k, 4)
    bool, angles (g, 8) -> vel (g, k, 3), gyro (g, k, 3), quat (g, k, 4), float32."""
    g, k = acc.shape[:2]
    a32 = np.ascontiguousarray(acc, np.float32)
    g32 = np.ascontiguousarray(gyro, np.float32)
    c8 = np.ascontiguousarray(contacts, np.uint8)
    ang = np.ascontiguousarray(angles, np.float32)
    if c8.shape != (g, k, 4) or ang.shape != (g, N_SERVOS) or g32.shape != a32.shape:
        raise ValueError("step_ticks_batch: shapes (g, k, 3), (g, k, 3), (g, k, 4), (g, 8)")
    out = np.empty((g, k, _OUT_FLOATS), np.float32)
    ptrs = (ct.c_void_p * g)(*[e._e.value for e in estimators])
    _lib().ratfw_host_est_step_batch(
        ptrs,
        g,
        k,
        a32.ctypes.data,
        g32.ctypes.data,
        c8.ctypes.data,
        ang.ctypes.data,
        out.ctypes.data,
    )
    return out[..., 0:3], out[..., 3:6], out[..., 6:10]
