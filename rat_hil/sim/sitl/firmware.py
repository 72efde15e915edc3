"""Sitl: the firmware core (libratfw through ctypes) behind the twin bridge, so that a host
talks to it exactly as to a robot on /dev/ttyUSB0: pyserial, MAVLink (or, with --can, CAN
through a Lawicel adapter: rat_hil.sim.sitl.can), firmware, filter, servos, physics. With the
port's storage a robot keeps in flash (a signing key and a calibration store, files here) and
its state changes reported as events.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rat_hil.core.config import N_SERVOS
from rat_hil.link.codec import Codec
from rat_hil.link.messages import StatusText
from rat_hil.link.truth import RAT_INFO_MSGID_BYTES, scene_text
from rat_hil.native.binding import (
    OBS_MODES,
    STEP_CLUSTER_DONE,
    STEP_ERROR,
    STEP_OPEN,
    STEP_WAITING,
    imu_cal,
    servo_cal,
)
from rat_hil.native.build import BUILD_ROOT, dir_lock, ensure_built
from rat_hil.native.firmware import Firmware
from rat_hil.native.structs import EstServoModel
from rat_hil.protocol import (
    CAP_SITL,
    CAP_SITL_TRUTH,
    RESULT_ACCEPTED,
    STATE_ARMED,
    STATE_DISARMED,
    STATE_FAULT,
    STATE_NAMES,
    policy_id,
)
from rat_hil.protocol.limits import KEY_LEN
from rat_hil.sim.sitl.bridge import TwinBridge
from rat_hil.sim.sitl.options import Event, SitlOptions

#: a servo's fields in the SITL's calibration store, in servo_cal's argument order
STORE_FIELDS = ("centre_us", "us_per_rad", "min_rad", "max_rad", "min_us", "max_us", "direction")


class Sitl(TwinBridge):
    """The firmware core (libratfw through ctypes) + the twin + the host's pty."""

    def __init__(
        self, options: SitlOptions | None = None, on_event: Callable[[Event], None] | None = None
    ) -> None:
        super().__init__(options, on_event)
        opt = self.opt
        config: dict[str, Any] = {"tick_hz": opt.tick_hz, "lockstep": int(self._fw_lockstep)}
        if opt.watchdog_ticks is not None:
            config["watchdog_ticks"] = opt.watchdog_ticks
        # RAT_INFO says what this is: the SITL (accepts RAT_CMD_SITL_RESET), with truth or not
        config["port_caps"] = CAP_SITL | (CAP_SITL_TRUTH if opt.truth else 0)
        lib = ensure_built(policy_dir=opt.policy_c) if opt.policy_c else None
        self.fw = Firmware(lib_path=lib, link="can" if opt.can else "mavlink", **config)
        if opt.est_servo_latency is not None:
            self._set_est_servo_model(opt.est_servo_latency)
        self.can_bus: Any = None  # rat_hil.sim.sitl.can.SitlCanBus with --can
        if opt.can:
            from rat_hil.sim.sitl.can import NodePty, SitlCanBus

            self.can_bus = SitlCanBus()
            self.side_ports = [NodePty(self.can_bus, link) for link in opt.can_nodes]
        elif opt.can_nodes:
            raise ValueError("--can-node needs --can (a node of the SITL's CAN bus)")
        self._load_key()
        self._load_calibration()
        self._state = self.fw.state

    def _set_est_servo_model(self, latency_ticks: int) -> None:
        from dataclasses import replace

        from rat_hil.estimation.params import DEFAULT_PARAMS

        # EstimatorParams checks the range, with the message the CLI shows
        model = EstServoModel.of(replace(DEFAULT_PARAMS, servo_latency_ticks=latency_ticks))
        if self.fw.set_est_servo_model(model) != RESULT_ACCEPTED:
            raise ValueError(f"the firmware refused the servo model {model}")

    # -- CAN bus faults (--can; SIGUSR2) ------------------------------------------------------
    def request_bus_off(self) -> None:
        """From a signal handler: a bus-off episode (can.BUS_OFF_S) at the next loop."""
        self._bus_off_requested = True
        self.stop_wake()

    def _handle_requests(self) -> None:
        super()._handle_requests()
        if getattr(self, "_bus_off_requested", False):
            self._bus_off_requested = False
            bus = self.can_bus
            if bus is None:
                return
            records = bus.start_bus_off()  # the error frames that drove it there
            self.fw.rx(records)
            self._event(
                "bus_off", frame=self.frames, seconds=bus.bus_off_s, error_frames=len(records) // 13
            )

    def close(self) -> None:
        with contextlib.suppress(OSError, ValueError):
            self._store_key(timestamp_only=True)
        super().close()

    # -- signing key (the port's storage: a file here, flash on the robot) ---------------------
    def _load_key(self) -> None:
        self._key_stored_at = (0, 0.0)  # (timestamp, monotonic time) of the last write
        # the port's entropy at every boot: the session challenge never repeats (a recorded
        # hello then never opens a session, however the timestamps were kept)
        self.fw.set_entropy(int.from_bytes(os.urandom(8), "little"))
        path = self.opt.key_file
        if path is None or not os.path.exists(path):
            return
        blob = Path(path).read_bytes()
        if len(blob) != KEY_LEN + 8:
            raise ValueError(f"--key-file {path}: not a SITL key file ({len(blob)} bytes)")
        ts = int.from_bytes(blob[KEY_LEN:], "little")
        self.fw.set_signing_key(blob[:KEY_LEN], ts)

    def _store_key(self, timestamp_only: bool = False) -> None:
        """Write a key that RAT_SETUP_SIGNING set (or, at exit, the newest timestamp: a
        replay of older frames after a restart is refused)."""
        path = self.opt.key_file
        if path is None:
            return
        new = self.fw.take_signing_key()
        if new is None and not timestamp_only:
            # also every second while the newest timestamp moves (the MAVLink guidance:
            # stored periodically), so that a SIGKILL loses at most a second of it
            ts, at = self._key_stored_at
            timestamp_only = time.monotonic() - at >= 1.0 and self.fw.signing_timestamp != ts
        if new is None and not (timestamp_only and os.path.exists(path)):
            return
        if new is None:
            key = Path(path).read_bytes()[:KEY_LEN]
            ts = self.fw.signing_timestamp
            self._key_stored_at = (ts, time.monotonic())
        else:
            key, ts = new
            self._event("paired" if any(key) else "unpaired", frame=self.frames)
        tmp = f"{path}.tmp"
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(key + int(ts).to_bytes(8, "little"))
        os.replace(tmp, path)

    # -- calibration storage (the port's: a file here, flash on the robot) -------------------
    def _load_calibration(self) -> None:
        self._cal_hash = self._hashes()
        path = self.opt.calibration_store
        if path is None or not os.path.exists(path):
            return
        try:
            data = json.loads(Path(path).read_text())
            rows = data["servos"]
            if len(rows) != N_SERVOS:
                raise ValueError(f"{len(rows)} servos")
            for k, row in enumerate(rows):
                cal = servo_cal(*(row[f] for f in STORE_FIELDS))
                if self.fw.set_calibration(k, cal) != RESULT_ACCEPTED:
                    raise ValueError(f"servo {k}: the firmware refuses {row}")
            imu = data.get("imu")  # absent in an older store: the identity
            if imu is not None and self.fw.set_imu_calibration(imu_cal(**imu)) != RESULT_ACCEPTED:
                raise ValueError(f"imu: the firmware refuses {imu}")
            feet = data.get("feet")  # absent in an older store: none (null: a foot without)
            if (
                feet is not None
                and self.fw.set_foot_calibration(
                    [math.nan if t is None else float(t) for t in feet["threshold"]]
                )
                != RESULT_ACCEPTED
            ):
                raise ValueError(f"feet: the firmware refuses {feet}")
            legs = data.get("legs")  # absent in an older store: the generated table
            if legs is not None and self.fw.set_est_legs(legs["table"]) != RESULT_ACCEPTED:
                raise ValueError("legs: the firmware refuses the estimator's leg table")
            servo = data.get("servo_model")  # absent in an older store: the boot's model
            if (
                servo is not None
                and self.fw.set_est_servo_model(
                    EstServoModel(
                        servo["speed_rad_s"], servo["joint_tau_s"], servo["latency_ticks"]
                    )
                )
                != RESULT_ACCEPTED
            ):
                raise ValueError(f"servo_model: the firmware refuses {servo}")
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ValueError(
                f"--calibration-store {path}: not a SITL calibration store "
                f"({exc}); delete it to start from the default table"
            ) from exc
        self._cal_hash = self._hashes()

    def _hashes(self) -> tuple[int, int, int, int, int]:
        fw = self.fw
        return (
            fw.calibration_hash,
            fw.imu_calibration_hash,
            fw.foot_calibration_hash,
            fw.est_legs_hash,
            fw.est_servo_model_hash,
        )

    def _store_calibration(self) -> None:
        """Write the table, the IMU and the foot calibration and the estimator's leg table and
        servo model when RAT_CALIB_SET / RAT_CALIB_IMU_SET / RAT_CALIB_FEET_SET /
        RAT_EST_LEGS_SET / RAT_EST_SERVO_SET changed them (as a robot writes its flash)."""
        path = self.opt.calibration_store
        if path is None or self._hashes() == self._cal_hash:
            return
        self._cal_hash = self._hashes()
        imu = self.fw.imu_calibration
        servo = self.fw.est_servo_model
        rows = []
        for k in range(N_SERVOS):
            cal = self.fw.calibration(k)
            rows.append({f: getattr(cal, f) for f in STORE_FIELDS})
        tmp = f"{path}.tmp"
        Path(tmp).write_text(
            json.dumps(
                {
                    "calibration_hash": f"{self._cal_hash[0]:08x}",
                    "servos": rows,
                    "imu": {
                        "gyro_bias": list(imu.gyro_bias),
                        "acc_offset": list(imu.acc_offset),
                        "acc_scale": list(imu.acc_scale),
                        "mounting": list(imu.mounting),
                    },
                    "imu_calibration_hash": f"{self._cal_hash[1]:08x}",
                    # JSON has no NaN: null is a foot without a threshold
                    "feet": {
                        "threshold": [
                            None if math.isnan(t) else t for t in self.fw.foot_calibration
                        ]
                    },
                    "foot_calibration_hash": f"{self._cal_hash[2]:08x}",
                    "legs": {"table": self.fw.est_legs.astype(float).tolist()},
                    "leg_table_hash": f"{self._cal_hash[3]:08x}",
                    "servo_model": {
                        "speed_rad_s": servo.speed_rad_s,
                        "joint_tau_s": servo.joint_tau_s,
                        "latency_ticks": servo.latency_ticks,
                    },
                    "servo_model_hash": f"{self._cal_hash[4]:08x}",
                },
                indent=1,
            )
            + "\n"
        )
        os.replace(tmp, path)
        self._event(
            "calibration_stored",
            hash=f"{self._cal_hash[0]:08x}",
            imu_hash=f"{self._cal_hash[1]:08x}",
            foot_hash=f"{self._cal_hash[2]:08x}",
            leg_table_hash=f"{self._cal_hash[3]:08x}",
            servo_model_hash=f"{self._cal_hash[4]:08x}",
            frame=self.frames,
        )

    def _from_session_host(self) -> bool:
        return self.fw.frames_since_host == 0  # the session's host, not just anyone

    def _fw_state(self) -> int:
        return self.fw.state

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
            "state",
            state=STATE_NAMES.get(new, str(new)),
            previous=STATE_NAMES.get(old, str(old)),
            frame=self.frames,
            tick=self.fw.tick_count,
            frames_since_host=since,
            seconds_since_host=since_s,
            watchdog_trips=self.fw.counters["watchdog_trips"],
            watchdog_ticks=int(self.fw.config["watchdog_ticks"]),
            watchdog_frames=self.fw.frames_since_host,
        )
        if new == STATE_ARMED and old in (STATE_DISARMED, STATE_FAULT):
            self._new_episode(self.fw.sitl_take_reset())

    def _feed_host(self, data: bytes) -> int:
        if self.can_bus is not None:  # the adapter's: answers to the host, frames to the bus
            data = self.can_bus.from_node(0, data)
        return self._feed_firmware(data)

    def _feed_node(self, records: bytes) -> int:
        frames = self._feed_firmware(records) if records else 0
        if frames and self._from_session_host():
            self._host_frame_at = (self.frames, time.monotonic())
        return frames

    def _feed_firmware(self, data: bytes) -> int:
        frames = self.fw.rx(data) if data else 0
        self._store_key()  # RAT_SETUP_SIGNING may have set a key: the port stores it
        self._store_calibration()  # and RAT_CALIB_SET a servo's calibration
        if frames:
            config = self.fw.config  # RAT_CONFIG_SET may change it
            lockstep = bool(config["lockstep"])
            if lockstep != self._fw_lockstep:
                self._event("mode", lockstep=lockstep, frame=self.frames)
            self._fw_lockstep = lockstep
            self._fw_estimated = int(config["obs_mode"]) == OBS_MODES["estimated"]
        self._check_state()
        return frames

    def _firmware_out(self) -> bytes:
        """The firmware's pending frames; after a RAT_INFO (a host's handshake) the SITL's
        scene (rat_hil.link.truth.SCENE_TEXT_PREFIX), so the host knows it before arming."""
        data = self.fw.tx()
        bus = self.can_bus
        if bus is not None:  # records onto the bus; the host's adapter turns them into lines
            if bus.from_firmware(data):
                bus.sitl_message(
                    StatusText(
                        tick=self.fw.tick_count,
                        severity=self.codec.dialect.RAT_SEVERITY_INFO,
                        text=scene_text(self.opt.terrain),
                        from_sitl=True,
                    )
                )
            return bus.take(0)
        # fw.tx() returns whole frames; the byte pre-filter spares a parse of every chunk
        if (
            data
            and RAT_INFO_MSGID_BYTES in data
            and any(
                m.get_type() == "RAT_INFO" for m in Codec(dialect=self.codec.dialect).feed(data)
            )
        ):
            text = scene_text(self.opt.terrain).encode()
            info = self.codec.dialect.RAT_SEVERITY_INFO
            data += self.codec.pack(
                "rat_statustext", tick=self.fw.tick_count, severity=info, text=text
            )
        return data

    def _send_truth(self, cluster_id: int, tick: int) -> None:
        """RAT_SITL_TRUTH right after the cluster state it belongs to."""
        self._queue(self._firmware_out())  # the cluster state (and the tick's frames) go first
        self._queue(self._truth_frame(cluster_id, tick))

    def _frame(self) -> str:
        """One firmware frame; returns "wait", "idle" or "cluster"."""
        fw = self.fw
        result, out = fw.tick_begin()
        self.frames += 1
        if result != STEP_OPEN:
            self._check_state()  # the watchdog trips inside tick_begin
            if result == STEP_WAITING:
                return "wait"
            raise RuntimeError(f"ratfw_tick_begin returned {result}")
        in_cluster = out.tick_in_cluster > 0
        sample = self._physics_tick(bool(out.enabled), out.pulse_us, out.angle_rad, in_cluster)
        end = fw.tick_end(sample)
        if end == STEP_CLUSTER_DONE and self.opt.truth:
            self._send_truth(fw.last_cluster.cluster_id, fw.last_cluster_tick)
        elif end == STEP_ERROR:
            raise RuntimeError("ratfw_tick_end returned an error")
        self._check_state()
        return "cluster" if in_cluster else "idle"


def policy_c_from_onnx(onnx_path: str | os.PathLike[str]) -> str:
    """Generate an ONNX policy's C (rat_hil.policy.to_c) into <build root>/policies/<id>/
    (firmware/build in a checkout, the user's cache otherwise); returns the directory (for
    SitlOptions.policy_c). Needs onnx."""
    path = Path(onnx_path)
    out = BUILD_ROOT / "policies" / policy_id(path)
    with dir_lock(out):  # written in place: one generator at a time
        if not (out / "policy.c").is_file() or not (out / "policy.h").is_file():
            from rat_hil.policy.to_c import onnx_to_c  # (onnx: seconds to import; when needed)

            onnx_to_c(path, out)
    return str(out)
