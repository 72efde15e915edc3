"""The whole firmware core in Python (``Firmware``: a caller-owned ratfw_t from libratfw; ticks,
link bytes in and out, session, configuration, calibrations), e.g. for the SITL.

    from rat_hil.native.firmware import Firmware
    fw = Firmware(n_step=5, lockstep=True, watchdog_ticks=0)
"""

from __future__ import annotations

import ctypes as ct
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rat_hil.core.cluster import ClusterState
from rat_hil.core.config import N_FEET, N_SERVOS
from rat_hil.native.binding import (
    LINKS,
    OBS_MODES,
    f32_array,
    load,
    make_sample,
    to_cluster_state,
)
from rat_hil.native.structs import (
    Config,
    Counters,
    EstLegs,
    EstServoModel,
    ImuCal,
    SensorSample,
    ServoCal,
    ServoOut,
)
from rat_hil.protocol import CMD_ARM, CMD_DISARM, PROTOCOL_VERSION, RESULT_ACCEPTED
from rat_hil.protocol.limits import KEY_LEN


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
        return int(self._lib.ratfw_set_action(self._fw, cluster_id, f32_array(action, N_SERVOS)))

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
        return int(self._lib.ratfw_set_foot_calibration(self._fw, f32_array(threshold, N_FEET)))

    def set_est_servo_model(self, model: EstServoModel) -> int:
        """ratfw_set_est_servo_model: the robot's servo model for the estimator (the port's
        job at boot; only while DISARMED)."""
        return int(self._lib.ratfw_set_est_servo_model(self._fw, ct.byref(model)))

    @property
    def est_servo_model(self) -> EstServoModel:
        """The servo model in use (a copy)."""
        m = self._lib.ratfw_est_servo_model(self._fw).contents
        return EstServoModel(m.speed_rad_s, m.joint_tau_s, m.latency_ticks)

    @property
    def est_servo_model_hash(self) -> int:
        return int(self._lib.ratfw_est_servo_model_hash_of(self._fw))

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
        return to_cluster_state(self._lib.ratfw_last_cluster(self._fw).contents)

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
