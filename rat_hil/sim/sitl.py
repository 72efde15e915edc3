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

TwinBridge holds what the SITL and the HITL (rat_hil/sim/hitl.py: the firmware image on an
emulated Cortex-M4) share: the host's pty, the twin with its servo model, limp servos, episodes
and ground truth, events, and this frame schedule. A subclass supplies the firmware.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import json
import math
import os
import queue
import select
import signal
import subprocess
import sys
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rat_hil.core.config import DEFAULT_TICK_HZ
from rat_hil.link.codec import Codec
from rat_hil.link.messages import SitlTruth, StatusText
from rat_hil.link.truth import (
    RAT_INFO_MSGID_BYTES,
    SITL_COMPONENT_ID,
    scene_text,
    truth_fields,
)
from rat_hil.native import ratfw as fwlib
from rat_hil.protocol import (
    FIRMWARE_SYSTEM_ID,
    STATE_ARMED,
    STATE_DISARMED,
    STATE_FAULT,
    STATE_NAMES,
    STATE_RUNNING,
    policy_id,
)
from rat_hil.protocol.limits import MAX_DELTA_PER_TICK_MILLI
from rat_hil.sim.pty_link import PtyLink

#: A paced frame that starts later than this after its slot moves the frame clock
#: (TwinBridge.max_lag_s; docs/timing.md)
FRAME_SLIP_S = 0.002


#: --miscalibrate: the largest injected servo zero error (rad) and scale error (fraction)
MISCAL_ZERO_RAD = 0.3
MISCAL_SCALE = 0.10


@dataclass(frozen=True)
class ServoErrors:
    """Known errors of the twin's servos (`rat-hil sitl --miscalibrate SEED`): servo k turns
    to direction[k] * scale[k] * q_nominal + zero_rad[k] for a pulse whose nominal (default
    calibration) angle is q_nominal, as a servo mounted off by a spline tooth, reversed, or
    with another gear ratio would."""

    seed: int
    zero_rad: tuple[float, ...]
    direction: tuple[int, ...]
    scale: tuple[float, ...]

    @classmethod
    def draw(cls, seed: int) -> ServoErrors:
        rng = np.random.default_rng(seed)
        n = fwlib.N_SERVOS
        zero = rng.uniform(-MISCAL_ZERO_RAD, MISCAL_ZERO_RAD, n)
        direction = rng.choice([-1, 1], n)
        scale = rng.uniform(1.0 - MISCAL_SCALE, 1.0 + MISCAL_SCALE, n)
        return cls(
            int(seed), tuple(map(float, zero)), tuple(map(int, direction)), tuple(map(float, scale))
        )

    def ideal_calibration(self) -> list[dict[str, float]]:
        """Per servo, the calibration that makes the commanded angle the servo's angle:
        direction d, us_per_rad = k0 / s, neutral_us = 1500 - z * d * us_per_rad (k0, 1500:
        the default's us per rad and centre)."""
        nominal = fwlib.servo_cal()
        out = []
        for z, d, s in zip(self.zero_rad, self.direction, self.scale, strict=True):
            per_rad = float(nominal.us_per_rad) / s
            out.append(
                {
                    "neutral_us": float(nominal.centre_us) - z * d * per_rad,
                    "direction": d,
                    "us_per_rad": per_rad,
                }
            )
        return out

    def as_dict(self) -> dict[str, Any]:
        import mujoco_twin

        ideal = self.ideal_calibration()
        return {
            "seed": self.seed,
            "servos": [
                {
                    "servo": k,
                    "name": name,
                    "zero_rad": self.zero_rad[k],
                    "direction": self.direction[k],
                    "scale": self.scale[k],
                    "ideal": ideal[k],
                }
                for k, name in enumerate(mujoco_twin.ACTUATOR_NAMES)
            ],
        }


#: --miscalibrate: the largest injected fixed gyro bias (rad/s per axis), accelerometer bias
#: (m/s^2 per axis) and scale error (fraction per axis), and IMU mounting tilt (deg)
MISCAL_GYRO_BIAS = 0.05
MISCAL_ACC_BIAS = 0.3
MISCAL_ACC_SCALE = 0.03
MISCAL_TILT_DEG = 5.0
#: --miscalibrate: the largest foot-sensor offset (N) and gain error (fraction)
MISCAL_FOOT_OFFSET_N = 0.1
MISCAL_FOOT_GAIN = 0.2


@dataclass(frozen=True)
class ImuErrors:
    """Known IMU errors of a miscalibrated twin, fixed parts on top of the IMU model's own
    (mujoco_twin.ImuSpec: turn-on bias and scale drawn at every episode, as a real part's):
    a gyro bias, an accelerometer bias and scale error per axis, and a mounting tilt of the
    sensor axes (roll and pitch, yaw 0: only the tilt is what a level robot shows). Drawn
    from its own stream of the seed, so the servo errors of a seed are the same with or
    without it (and the gyro bias is drawn first, as it was before the others existed)."""

    seed: int
    gyro_bias: tuple[float, float, float]
    acc_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    acc_scale: tuple[float, float, float] = (0.0, 0.0, 0.0)  # fraction: reads (1 + s) x
    mount_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @classmethod
    def draw(cls, seed: int) -> ImuErrors:
        rng = np.random.default_rng([int(seed), 1])
        gyro = rng.uniform(-MISCAL_GYRO_BIAS, MISCAL_GYRO_BIAS, 3)
        acc = rng.uniform(-MISCAL_ACC_BIAS, MISCAL_ACC_BIAS, 3)
        scale = rng.uniform(-MISCAL_ACC_SCALE, MISCAL_ACC_SCALE, 3)
        # uniform on the disk of roll^2 + pitch^2 <= tilt^2: the tilt is then <= MISCAL_TILT_DEG
        rho = MISCAL_TILT_DEG * np.sqrt(rng.uniform())
        phi = rng.uniform(0.0, 2.0 * np.pi)
        return cls(
            int(seed),
            _vec3(gyro),
            _vec3(acc),
            _vec3(scale),
            (float(rho * np.cos(phi)), float(rho * np.sin(phi)), 0.0),
        )

    def spec(self, base: Any) -> Any:
        """The twin's ImuSpec `base` with these errors."""
        return dataclasses.replace(
            base,
            gyro_offset=self.gyro_bias,
            acc_offset=self.acc_bias,
            acc_scale_offset=self.acc_scale,
            mount_rpy_deg=self.mount_rpy_deg,
        )

    def tilt_deg(self) -> float:
        """The angle between the sensor's z axis and the trunk's (what a level robot shows)."""
        import mujoco_twin

        m = mujoco_twin.ImuSpec(mount_rpy_deg=self.mount_rpy_deg).mount_matrix()
        return float(np.degrees(np.arccos(np.clip(m[2, 2], -1.0, 1.0))))

    def as_dict(self) -> dict[str, Any]:
        return {
            "gyro_bias_rad_s": list(self.gyro_bias),
            "acc_bias_m_s2": list(self.acc_bias),
            "acc_scale_error": list(self.acc_scale),
            "mount_rpy_deg": list(self.mount_rpy_deg),
            "tilt_deg": self.tilt_deg(),
            "note": "fixed parts, added to the IMU model's turn-on bias and scale draws "
            "of every episode (mujoco_twin.ImuSpec)",
        }


@dataclass(frozen=True)
class FootErrors:
    """Known foot-sensor errors: foot k reports gain[k] * force + offset[k] (N).

    The contact bits the SITL's port gives the firmware are then what an uncalibrated board
    makes of these readings: reading > the twin's threshold (mujoco_twin's
    DEFAULT_CONTACT_THRESHOLD, the one the twin applies to the true force). So a miscalibrated
    robot's contacts are wrong (a positive offset above the threshold: a foot always "on the
    ground"; a negative one or a low gain: late touch-downs, early lift-offs) until
    `rat-hil calibrate --only feet` uploads a threshold per foot (RAT_CALIB_FEET_SET), with
    which the firmware makes the bits itself from the same readings. Without --miscalibrate
    the sample, contacts included, is the twin's, bitwise."""

    seed: int
    offset_n: tuple[float, ...]
    gain: tuple[float, ...]

    @classmethod
    def draw(cls, seed: int) -> FootErrors:
        rng = np.random.default_rng([int(seed), 2])
        offset = rng.uniform(-MISCAL_FOOT_OFFSET_N, MISCAL_FOOT_OFFSET_N, fwlib.N_FEET)
        gain = rng.uniform(1.0 - MISCAL_FOOT_GAIN, 1.0 + MISCAL_FOOT_GAIN, fwlib.N_FEET)
        return cls(int(seed), tuple(map(float, offset)), tuple(map(float, gain)))

    def reading(self, force: np.ndarray) -> np.ndarray:
        return np.asarray(self.gain) * np.asarray(force, np.float64) + np.asarray(self.offset_n)

    def as_dict(self) -> dict[str, Any]:
        return {"offset_n": list(self.offset_n), "gain": list(self.gain)}


def _vec3(v: Any) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def miscalibration(seed: int) -> dict[str, Any]:
    """What `--miscalibrate SEED` injects, as its JSON file holds it."""
    return {
        **ServoErrors.draw(seed).as_dict(),
        "imu": ImuErrors.draw(seed).as_dict(),
        "feet": FootErrors.draw(seed).as_dict(),
    }


#: SITL-only test stand: the trunk's mass and inertia are multiplied by this while it is held,
#: so the legs' reactions cannot move it (what a hand holding a robot does)
HOLD_MASS_FACTOR = 1e6


@dataclass(frozen=True)
class Fixture:
    """SITL-only, no firmware has it: the trunk held still in the air at this orientation
    (world, w x y z) and height, as a hand or a jig holds a robot for an IMU calibration or
    lifts it off the floor (TwinBridge.hold; tests/calibration_operator.py uses it)."""

    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    height_m: float = 0.3

    @classmethod
    def facing(cls, up: Any) -> Fixture:
        """Held so that the trunk-frame direction `up` points up: the shortest rotation of
        `up` onto the world's z (calibration's placements say where up is)."""
        u = np.asarray(up, np.float64)
        u = u / np.linalg.norm(u)
        z = np.array([0.0, 0.0, 1.0])
        axis = np.cross(u, z)
        n = float(np.linalg.norm(axis))
        if n < 1e-12:
            return cls((1.0, 0.0, 0.0, 0.0) if u[2] > 0 else (0.0, 1.0, 0.0, 0.0))
        half = 0.5 * float(np.arctan2(n, u @ z))
        axis *= np.sin(half) / n
        return cls((float(np.cos(half)), float(axis[0]), float(axis[1]), float(axis[2])))


class ServoModel:
    """What the twin's (physical) servos do with a pulse: the default calibration, inverted
    (and, with errors, turned by them).

    Deliberately not the firmware's current calibration: a wrong calibration uploaded to the
    firmware moves the twin wrongly, as it would move a real robot wrongly.
    """

    def __init__(self, errors: ServoErrors | None = None) -> None:
        self.cal = fwlib.servo_cal()
        self.errors = errors

    def angles(self, pulse_us: Any) -> np.ndarray:
        q = np.array([fwlib.us_to_angle(float(us), self.cal) for us in pulse_us])
        if self.errors is None:
            return q
        e = self.errors
        return np.asarray(e.direction) * np.asarray(e.scale) * q + np.asarray(e.zero_rad)

    def chain(self, action: np.ndarray) -> np.ndarray:
        """Host action -> firmware servo map (float32, 1 us pulses) -> servo angle.

        The twin targets that the SITL applies for an action: with these, SimRobot's physics
        can be made bitwise identical to the SITL's (tests/test_sitl_link.py).
        """
        pulses = [fwlib.servo_map(float(a), self.cal)[1] for a in np.asarray(action, np.float32)]
        return self.angles(pulses)


#: a servo's fields in the SITL's calibration store, in fwlib.servo_cal's argument order
STORE_FIELDS = ("centre_us", "us_per_rad", "min_rad", "max_rad", "min_us", "max_us", "direction")


# ---- the SITL -----------------------------------------------------------------------------------
@dataclass
class SitlOptions:
    terrain: str = "plane"
    #: pace every tick at the tick rate (a robot's timing); default: lockstep as fast as possible
    realtime: bool = False
    tick_hz: float = DEFAULT_TICK_HZ
    #: "pulse": the twin gets the angle its servo makes of the pulse width (what a robot does);
    #: "angle": the firmware's float angle, without the 1 us pulse quantisation
    servo_input: str = "pulse"
    #: firmware lockstep at start (the host may change it with RAT_CONFIG_SET); None = not realtime
    lockstep: bool | None = None
    watchdog_ticks: int | None = None
    reset_noise: float = 0.0
    #: seed of episode k (k = 0, 1, ...) is seed + k, unless the host sent RAT_CMD_SITL_RESET
    seed: int | None = None
    truth: bool = True
    #: directory with the generated C of an on-board policy (rat-hil export --c): the SITL
    #: runs a libratfw built with it (autonomous mode, RAT_CAP_POLICY)
    policy_c: str | None = None
    #: the SITL's signing key storage (the robot keeps it in flash): 32-byte key + 8-byte
    #: little-endian newest timestamp; missing = unpaired. `rat-hil pair` writes it.
    key_file: str | None = None
    #: apply ServoErrors.draw(miscalibrate) to the twin's servos (a miscalibrated robot)
    miscalibrate: int | None = None
    #: the SITL's calibration storage (the robot keeps it in flash): the firmware's servo
    #: table as JSON, loaded at start and written whenever RAT_CALIB_SET changes it;
    #: missing = the default table
    calibration_store: str | None = None
    #: the firmware's CAN link, and a Lawicel (slcan) adapter on the pty instead of raw
    #: bytes (rat_hil.sim.sitl_can; the host: --port slcan://PATH)
    can: bool = False
    #: more nodes on the SITL's CAN bus, each an slcan adapter on its own pty linked here
    can_nodes: tuple[str, ...] = ()
    #: the firmware's servo model for its estimator, as a robot's port sets it at boot
    #: (ratfw_set_est_servo_model): command latency in ticks, the default slew and joint lag;
    #: None: the firmware's default (the legacy twin's servo, latency 0)
    est_servo_latency: int | None = None
    #: the twin's physics (a mujoco_twin TwinParams, e.g. a robot's fitted profile: `rat-hil
    #: sitl --twin`); None: the legacy twin
    twin_params: Any = None


Event = dict[str, Any]


class TwinBridge:
    """The host's pty, the twin and the frame schedule; a subclass supplies the firmware:
    _feed_host (host bytes in), _firmware_out (bytes to the host), _frame (one firmware frame),
    _fw_state. run() loops until stop(); safe to stop() from another thread."""

    def __init__(
        self, options: SitlOptions | None = None, on_event: Callable[[Event], None] | None = None
    ) -> None:
        import mujoco_twin

        self.opt = opt = options or SitlOptions()
        if opt.servo_input not in ("pulse", "angle"):
            raise ValueError(f"servo_input must be 'pulse' or 'angle', got {opt.servo_input!r}")
        self.on_event = on_event
        self.tick_s = 1.0 / opt.tick_hz
        #: the firmware's lockstep setting as last known (RAT_CONFIG_SET may change it)
        self._fw_lockstep = (not opt.realtime) if opt.lockstep is None else opt.lockstep
        if opt.miscalibrate is not None and opt.servo_input != "pulse":
            raise ValueError(
                "miscalibrate acts on what the servos make of the pulses: it needs "
                "servo_input 'pulse'"
            )
        errors = None if opt.miscalibrate is None else ServoErrors.draw(opt.miscalibrate)
        self.servo = ServoModel(errors)
        # The IMU model always runs; its readings replace the exact acc/gyro of the sample only
        # when the firmware estimates (RAT_OBS_MODE_ESTIMATED), so that the other modes stay
        # the paper's privileged observation, unchanged.
        imu = mujoco_twin.ImuSpec()
        self.foot_errors: FootErrors | None = None
        if opt.miscalibrate is not None:
            imu = ImuErrors.draw(opt.miscalibrate).spec(imu)
            self.foot_errors = FootErrors.draw(opt.miscalibrate)
        self.twin = mujoco_twin.Twin(
            opt.terrain, tick_hz=opt.tick_hz, imu=imu, params=opt.twin_params
        )
        # the SITL-only test stand (hold()): requested by another thread, applied by this one
        self._fixture: Fixture | None = None  # what holds the trunk now (this thread's)
        self._fixture_pending = False  # _fixture is to be put in place at the next tick
        self._fixture_requests: queue.SimpleQueue[Fixture | None] = queue.SimpleQueue()
        self._root = int(self.twin.model.jnt_bodyid[0])  # the trunk: the free joint's body
        self._root_mass = float(self.twin.model.body_mass[self._root])
        self._root_inertia = self.twin.model.body_inertia[self._root].copy()
        self._imu_started = False  # the IMU was re-seeded at the episode's first cluster tick
        self._fw_estimated = False  # RAT_OBS_MODE_ESTIMATED: the firmware gets the IMU samples
        self._gain = self.twin.model.actuator_gainprm[:, 0].copy()
        self._bias = self.twin.model.actuator_biasprm[:, 1:3].copy()
        self._limp = False
        self.codec = Codec(FIRMWARE_SYSTEM_ID, SITL_COMPONENT_ID)
        self.episodes = 0
        self.episode_seed: int | None = None  # seed of the current episode's start pose
        self._start = np.zeros(3)
        self.frames = 0  # firmware frames (ratfw_tick_begin calls: the firmware's frame clock)
        self.physics_ticks = 0
        self._host_frame_at: tuple[int, float] | None = None  # (frame, wall time) of last rx
        self._out = bytearray()
        self.out_dropped = 0
        self._stop = False
        self._unplug_requested = False
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self.master: int | None = None
        self.slave: int | None = None
        #: more ports of the robot's bus (the CAN SITL's --can-node ptys): read and pumped by
        #: run() beside the host's pty; their records go to _feed_node
        self.side_ports: list[Any] = []
        self.slave_path = ""
        #: the --link symlink (removed at close only if it is still this SITL's)
        self.link: PtyLink | None = None
        #: a paced frame that starts later than this after its slot moves the schedule: the
        #: clock slips instead of running catch-up frames back to back (docs/timing.md)
        self.max_lag_s = FRAME_SLIP_S
        #: shows the twin (rat_hil.sim.sitl_view.SitlView: `rat-hil sitl --viewer`), updated by
        #: run() after each frame, on run()'s thread; None: nothing shown
        self.view: Any = None

    # -- what a firmware backend supplies ----------------------------------------------------
    def _fw_state(self) -> int:
        raise NotImplementedError

    def _feed_host(self, data: bytes) -> int:
        """Give received host bytes to the firmware; returns the valid frames among them."""
        raise NotImplementedError

    def _firmware_out(self) -> bytes:
        """Bytes the firmware sent to the host since the last call (truth included)."""
        raise NotImplementedError

    def _from_session_host(self) -> bool:
        """Whether the frames just fed came from the session's host (they fed the watchdog);
        a backend that cannot tell says yes."""
        return True

    def _feed_node(self, records: bytes) -> int:
        """Records from another node of the bus (side_ports) for the firmware."""
        return 0

    def _frame(self) -> str:
        """One firmware frame; returns "wait", "idle" or "cluster"."""
        raise NotImplementedError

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
            self.link = PtyLink.make(link, self.slave_path)
        self._event("pty", path=self.slave_path, link=str(link) if link else None)
        return self.slave_path

    def unplug(self) -> None:
        """Fault injection: the cable is pulled. The host sees the port vanish; the firmware
        keeps running and sees silence (its watchdog must disarm)."""
        if self.master is None:
            return
        self._close_pty()
        self._event("unplugged", frame=self.frames)

    def _close_pty(self) -> None:
        for fd in (self.master, self.slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self.master = self.slave = None
        self._out.clear()

    def _handle_requests(self) -> None:
        """What other threads or signal handlers asked for (request_unplug, ...)."""
        if self._unplug_requested:
            self._unplug_requested = False
            self.unplug()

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
        if self.view is not None:
            self.view.close()
            self.view = None
        # the link first, while the pty is still ours: once it is closed another SITL may get
        # the same /dev/pts number and link it; a link a newer SITL replaced stays (PtyLink)
        if self.link is not None:
            with contextlib.suppress(OSError):
                self.link.remove()
            self.link = None
        self._close_pty()
        for side in self.side_ports:
            side.close()
        for fd in (self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)

    # -- events ---------------------------------------------------------------------------------
    def _event(self, kind: str, **fields: Any) -> None:
        if self.on_event is not None:
            self.on_event({"event": kind, "t": round(time.monotonic(), 6), **fields})

    def _new_episode(self, requested: int | None) -> None:
        """Arming starts an episode: the twin is put back at the start pose, drawn with the
        seed of the host's last RAT_CMD_SITL_RESET (LinkRobot.reset(seed)), else with
        --seed + episode (None without --seed)."""
        if requested is not None:
            seed: int | None = requested
        else:
            seed = None if self.opt.seed is None else self.opt.seed + self.episodes
        self.twin.reset(seed=seed, noise=self.opt.reset_noise)
        self._home_qpos = self.twin.data.qpos.copy()
        self._fixture_pending = self._fixture is not None  # a held robot stays held
        self._imu_started = False
        self._set_limp(False)
        self.episodes += 1
        self.episode_seed = seed
        self._start = self.twin.trunk_position().copy()
        self._event(
            "episode",
            episode=self.episodes,
            frame=self.frames,
            seed=seed,
            requested=requested is not None,
        )

    def _truth_frame(self, cluster_id: int, tick: int) -> bytes:
        """RAT_SITL_TRUTH of the twin now, for the cluster state (cluster_id, tick)."""
        fields = truth_fields(self.twin.trunk_position(), self._start, self.twin.end_mark_x)
        bus = getattr(self, "can_bus", None)
        if bus is not None:  # the CAN SITL: its frames through the DBC (cantools)
            fields["position"] = tuple(fields["position"])
            bus.sitl_message(
                SitlTruth(cluster_id=cluster_id, tick=tick, episode=self.episodes, **fields)
            )
            return bus.take(0)
        return self.codec.pack(
            "rat_sitl_truth", cluster_id=cluster_id, tick=tick, episode=self.episodes, **fields
        )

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
        data = self._firmware_out()
        if data:
            self._queue(data)
        for side in self.side_ports:
            side.pump()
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
        frames = self._feed_host(data)
        if frames and self._from_session_host():
            self._host_frame_at = (self.frames, time.monotonic())
        return frames > 0

    # -- the SITL-only test stand ---------------------------------------------------------------
    def hold(self, fixture: Fixture | None) -> None:
        """SITL-only (no robot has it): hold the trunk still in the air (a Fixture), or put it
        back on its feet at the episode's start pose (None). Safe from another thread: applied
        at the next physics tick (a host stepping the robot sees it from its next cluster on)."""
        self._fixture_requests.put(fixture)

    def _apply_fixture(self) -> None:
        import mujoco

        m, d, b = self.twin.model, self.twin.data, self._root
        f = self._fixture
        if self._fixture_pending:
            self._fixture_pending = False
            factor = HOLD_MASS_FACTOR if f is not None else 1.0
            m.body_mass[b] = self._root_mass * factor
            m.body_inertia[b] = self._root_inertia * factor
            home = getattr(self, "_home_qpos", d.qpos.copy())
            if f is None:
                # back on its feet as the episode started (the settled keyframe, legs too: a
                # robot put down with its legs as they hung may rest on three of its feet)
                d.qpos[:] = home
                d.qvel[:] = 0.0
                d.xfrc_applied[b] = 0.0
            else:
                d.qpos[:2] = home[:2]
                d.qpos[2] = f.height_m
                q = np.asarray(f.quat, np.float64)
                d.qpos[3:7] = q / np.linalg.norm(q)
                d.qvel[:6] = 0.0
            mujoco.mj_forward(m, d)
        if f is not None:
            # gravity of the (heavy) trunk cancelled at its centre of mass: it stays where it
            # is, and its accelerometer reads what a held one does (the reaction to gravity)
            d.xfrc_applied[b, :3] = -m.opt.gravity * m.body_mass[b]
            d.xfrc_applied[b, 3:] = 0.0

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

    def _physics_tick(
        self, enabled: bool, pulse_us: Any, angle_rad: Any = None, in_cluster: bool = False
    ) -> Any:
        """One tick of the twin under these outputs; returns its sensor sample.

        Outputs off (no pulses): limp servos. The servo input is the angle the servo makes of
        the pulse (servo_input "pulse"), or the firmware's float angle ("angle"). With an
        estimating firmware the sample's acc/gyro are the IMU model's."""
        if enabled:
            if self.opt.servo_input == "pulse" or angle_rad is None:
                targets = self.servo.angles(pulse_us)
            else:
                targets = np.asarray(angle_rad, np.float64)
            self.twin.set_servo_targets(targets)
            self._set_limp(False)
        else:
            self._set_limp(True)
        if in_cluster and not self._imu_started and self.twin.imu is not None:
            # The frames between the arm and the first action are a timing accident of the
            # link; the IMU's stream starts with the episode's first cluster, as on SimRobot.
            self.twin.imu.reset(self.episode_seed)
            self._imu_started = True
        while not self._fixture_requests.empty():  # the newest request wins
            self._fixture = self._fixture_requests.get()
            self._fixture_pending = True
        if self._fixture is not None or self._fixture_pending:
            self._apply_fixture()
        self.twin.step_tick()
        self.physics_ticks += 1
        sample = self.twin.read_sample()
        if self._fw_estimated:
            sample = dataclasses.replace(sample, acc=sample.imu_acc, gyro=sample.imu_gyro)
        if self.foot_errors is not None:  # the foot sensors' readings, and an uncalibrated
            # board's contact bits from them (FootErrors)
            reading = self.foot_errors.reading(sample.foot_force)
            sample = dataclasses.replace(
                sample, foot_force=reading, contact=reading > self.twin.contact_threshold_n
            )
        return sample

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
            rlist += [p.master for p in self.side_ports if p.master is not None]
            wlist = [self.master] if self.master is not None and self._out else []
            readable, _, _ = select.select(rlist, wlist, [], timeout)
            if self._wake_r in readable:
                with contextlib.suppress(BlockingIOError):
                    os.read(self._wake_r, 64)
                self._handle_requests()
                continue
            if (
                self.master is not None
                and self.master in readable
                and self._read_rx()
                and self._eager_allowed()
                and fw_active(self._fw_state())
            ):
                eager = True  # an action may have arrived: the waiting boundary can go on
            for side in self.side_ports:
                if side.master is not None and side.master in readable:
                    self._feed_node(side.read())
            now = time.monotonic()
            if eager or now >= next_frame:
                kind = self._frame()
                if self.view is not None:
                    self.view.update(self.twin)
                if eager or now - next_frame > self.max_lag_s:
                    # Started late (the process was descheduled): the clock slips instead of
                    # running catch-up frames back to back, which would leave the host less
                    # than the tick after a cluster state that a robot's timer gives it.
                    next_frame = now + tick_s
                else:
                    next_frame += tick_s
                eager = kind == "cluster" and self._eager_allowed()
            self._pump_tx()

    def _eager_allowed(self) -> bool:
        return not self.opt.realtime and self._fw_lockstep


def fw_active(state: int) -> bool:
    return state in (STATE_ARMED, STATE_RUNNING)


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
        config["port_caps"] = fwlib.CAP_SITL | (fwlib.CAP_SITL_TRUTH if opt.truth else 0)
        lib = fwlib.ensure_built(policy_dir=opt.policy_c) if opt.policy_c else None
        self.fw = fwlib.Firmware(lib_path=lib, link="can" if opt.can else "mavlink", **config)
        if opt.est_servo_latency is not None:
            self._set_est_servo_model(opt.est_servo_latency)
        self.can_bus: Any = None  # rat_hil.sim.sitl_can.SitlCanBus with --can
        if opt.can:
            from rat_hil.sim.sitl_can import NodePty, SitlCanBus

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
        model = fwlib.EstServoModel.of(replace(DEFAULT_PARAMS, servo_latency_ticks=latency_ticks))
        if self.fw.set_est_servo_model(model) != fwlib.RESULT_ACCEPTED:
            raise ValueError(f"the firmware refused the servo model {model}")

    # -- CAN bus faults (--can; SIGUSR2) ------------------------------------------------------
    def request_bus_off(self) -> None:
        """From a signal handler: a bus-off episode (sitl_can.BUS_OFF_S) at the next loop."""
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
        if len(blob) != fwlib.KEY_LEN + 8:
            raise ValueError(f"--key-file {path}: not a SITL key file ({len(blob)} bytes)")
        ts = int.from_bytes(blob[fwlib.KEY_LEN :], "little")
        self.fw.set_signing_key(blob[: fwlib.KEY_LEN], ts)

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
            key = Path(path).read_bytes()[: fwlib.KEY_LEN]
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
            if len(rows) != fwlib.N_SERVOS:
                raise ValueError(f"{len(rows)} servos")
            for k, row in enumerate(rows):
                cal = fwlib.servo_cal(*(row[f] for f in STORE_FIELDS))
                if self.fw.set_calibration(k, cal) != fwlib.RESULT_ACCEPTED:
                    raise ValueError(f"servo {k}: the firmware refuses {row}")
            imu = data.get("imu")  # absent in an older store: the identity
            if (
                imu is not None
                and self.fw.set_imu_calibration(fwlib.imu_cal(**imu)) != fwlib.RESULT_ACCEPTED
            ):
                raise ValueError(f"imu: the firmware refuses {imu}")
            feet = data.get("feet")  # absent in an older store: none (null: a foot without)
            if (
                feet is not None
                and self.fw.set_foot_calibration(
                    [math.nan if t is None else float(t) for t in feet["threshold"]]
                )
                != fwlib.RESULT_ACCEPTED
            ):
                raise ValueError(f"feet: the firmware refuses {feet}")
            legs = data.get("legs")  # absent in an older store: the generated table
            if legs is not None and self.fw.set_est_legs(legs["table"]) != fwlib.RESULT_ACCEPTED:
                raise ValueError("legs: the firmware refuses the estimator's leg table")
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ValueError(
                f"--calibration-store {path}: not a SITL calibration store "
                f"({exc}); delete it to start from the default table"
            ) from exc
        self._cal_hash = self._hashes()

    def _hashes(self) -> tuple[int, int, int, int]:
        fw = self.fw
        return (
            fw.calibration_hash,
            fw.imu_calibration_hash,
            fw.foot_calibration_hash,
            fw.est_legs_hash,
        )

    def _store_calibration(self) -> None:
        """Write the table, the IMU and the foot calibration and the estimator's leg table
        when RAT_CALIB_SET / RAT_CALIB_IMU_SET / RAT_CALIB_FEET_SET / RAT_EST_LEGS_SET changed
        them (as a robot writes its flash)."""
        path = self.opt.calibration_store
        if path is None or self._hashes() == self._cal_hash:
            return
        self._cal_hash = self._hashes()
        imu = self.fw.imu_calibration
        rows = []
        for k in range(fwlib.N_SERVOS):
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
            self._fw_estimated = int(config["obs_mode"]) == fwlib.OBS_MODES["estimated"]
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
        if result != fwlib.STEP_OPEN:
            self._check_state()  # the watchdog trips inside tick_begin
            if result == fwlib.STEP_WAITING:
                return "wait"
            raise RuntimeError(f"ratfw_tick_begin returned {result}")
        in_cluster = out.tick_in_cluster > 0
        sample = self._physics_tick(bool(out.enabled), out.pulse_us, out.angle_rad, in_cluster)
        end = fw.tick_end(sample)
        if end == fwlib.STEP_CLUSTER_DONE and self.opt.truth:
            self._send_truth(fw.last_cluster.cluster_id, fw.last_cluster_tick)
        elif end == fwlib.STEP_ERROR:
            raise RuntimeError("ratfw_tick_end returned an error")
        self._check_state()
        return "cluster" if in_cluster else "idle"


class SitlProcess:
    """`rat-hil sitl --events` as a child process (tests, benchmarks, scripts).

    with SitlProcess("plane") as sitl:
        robot = LinkRobot(sitl.path).connect()
        ...
        sitl.wait_event(lambda e: e["event"] == "state" and e["state"] == "DISARMED")
    """

    #: the rat-hil verb it runs (rat_hil.sim.hitl.HitlProcess: "hitl")
    verb = "sitl"

    def __init__(
        self,
        terrain: str = "plane",
        *args: str,
        link: str | None = None,
        start_timeout_s: float = 60.0,
    ) -> None:
        self.argv = [
            sys.executable,
            "-m",
            "rat_hil.cli.main",
            self.verb,
            "--terrain",
            terrain,
            "--events",
            *args,
        ]
        if link is not None:
            self.argv += ["--link", str(link)]
        self.start_timeout_s = start_timeout_s
        #: the SITL's CAN link (--can): the host's port is slcan://<pty>
        self.can = "--can" in args
        self.path = ""
        self.events: list[Event] = []
        self.stderr: list[str] = []
        self._cond = threading.Condition()
        self.proc: subprocess.Popen[str] | None = None

    @property
    def port(self) -> str:
        """The --port a host gives for this SITL (the pty, or slcan://pty with --can)."""
        return f"slcan://{self.path}" if self.can else self.path

    def __enter__(self) -> SitlProcess:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> str:
        self.proc = subprocess.Popen(
            self.argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1
        )
        threading.Thread(target=self._read_stdout, daemon=True).start()
        threading.Thread(target=self._read_stderr, daemon=True).start()
        with self._cond:
            ok = self._cond.wait_for(
                lambda: self.path or self.proc.poll() is not None, self.start_timeout_s
            )
        if not self.path:
            self.stop()
            raise RuntimeError(
                f"{self.verb} did not start (ok={ok}): {''.join(self.stderr)[-2000:]}"
            )
        return self.path

    def _read_stdout(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for line in self.proc.stdout:
            line = line.strip()
            with self._cond:
                if not self.path and line and not line.startswith("{"):
                    self.path = line
                elif line.startswith("{"):
                    self.events.append(json.loads(line))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def _read_stderr(self) -> None:
        assert self.proc is not None and self.proc.stderr is not None
        for line in self.proc.stderr:
            self.stderr.append(line)

    def wait_event(
        self, accept: Callable[[Event], bool], timeout_s: float = 5.0, after: int = 0
    ) -> Event:
        """The first event (from index `after`) that `accept`s; TimeoutError if none comes."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for event in self.events[after:]:
                    if accept(event):
                        return event
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(
                        f"no such {self.verb} event within {timeout_s} s; events: "
                        f"{self.events[-5:]}"
                    )
                self._cond.wait(left)

    def signal(self, sig: int) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(sig)

    def unplug(self) -> None:
        """Pull the cable: SIGUSR1 makes the SITL close its pty (the firmware runs on)."""
        self.signal(signal.SIGUSR1)

    def stop(self, timeout_s: float = 10.0) -> int | None:
        proc = self.proc
        if proc is None:
            return None
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout_s)
        return proc.returncode


def policy_c_from_onnx(onnx_path: str | os.PathLike[str]) -> str:
    """Generate an ONNX policy's C (rat_hil.policy.to_c) into <build root>/policies/<id>/
    (firmware/build in a checkout, the user's cache otherwise); returns the directory (for
    SitlOptions.policy_c). Needs onnx."""
    path = Path(onnx_path)
    out = fwlib.BUILD_ROOT / "policies" / policy_id(path)
    with fwlib.dir_lock(out):  # written in place: one generator at a time
        if not (out / "policy.c").is_file() or not (out / "policy.h").is_file():
            from rat_hil.policy.to_c import onnx_to_c  # (onnx: seconds to import; when needed)

            onnx_to_c(path, out)
    return str(out)


def sim_robot_with_servo_chain(
    terrain: str = "plane", obs_mode: str = "mean", estimator_params: Any = None, chain: Any = None
) -> Any:
    """A SimRobot whose twin gets the SITL's servo targets for each action (ServoModel.chain).

    SimRobot sets q = a * pi/2; the SITL sets the angle its servo makes of the firmware's
    pulse for a. Routing SimRobot's targets through the same chain removes the only physical
    difference, so its cluster states must equal LinkRobot+SITL's (the parity reference).
    """
    from rat_hil.core.config import TimingConfig
    from rat_hil.robot.sim import SimRobot, firmware_angles

    sim = SimRobot(terrain, TimingConfig(obs_mode=obs_mode), estimator_params=estimator_params)
    chain = chain or ServoModel().chain  # (sitl --devices: rat_hil.sim.sitl_devices' chain)
    limit = FirmwareActionLimit(sim.timing.n_step)
    set_targets = sim.twin.set_servo_targets
    limited: list[np.ndarray] = []  # the action as the firmware executes it, this cluster

    def set_limited_targets(q: np.ndarray) -> None:
        limited[:] = [limit(np.asarray(q) / (np.pi / 2))]
        set_targets(chain(limited[0]))

    sim.twin.set_servo_targets = set_limited_targets
    # the estimator's servo angles are the firmware's too: of the limited action
    sim.commanded_angles = lambda action: firmware_angles(limited[0])  # type: ignore[method-assign]
    reset = sim.reset

    def reset_both(seed: int | None = None) -> Any:
        limit.reset()  # an arm: the firmware's previous action is neutral
        return reset(seed)

    sim.reset = reset_both  # type: ignore[method-assign]
    return sim


class FirmwareActionLimit:
    """The firmware's own limit on a host action (ratfw.c limit_host_action), in float32 as
    there: clamp to [-1, 1], then to within 0.2 * n_step of the previous cluster's action."""

    def __init__(self, n_step: int) -> None:
        per_tick = np.float32(MAX_DELTA_PER_TICK_MILLI) / np.float32(1000.0)
        self.delta = np.float32(per_tick * np.float32(n_step))
        self.prev = np.zeros(fwlib.N_SERVOS, np.float32)

    def reset(self) -> None:
        self.prev[:] = 0.0

    def __call__(self, action: np.ndarray) -> np.ndarray:
        a = np.clip(np.asarray(action, np.float32), np.float32(-1.0), np.float32(1.0))
        a = np.clip(a, self.prev - self.delta, self.prev + self.delta).astype(np.float32)
        self.prev = a
        return a
