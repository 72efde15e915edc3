"""`rat-hil sitl --devices`: the firmware core with its real drivers against register models of
the board's parts, fed by the twin.

The ideal SITL (rat_hil.sim.sitl.Sitl) hands the core the twin's sample and gives the twin the
firmware's pulses. Here the board layer of the robot's ports (firmware/ports/board: ratboard,
the C drivers of firmware/drivers behind the core's tick, in libratdrv.so) sits in between,
on the simulated I2C bus of rat_hil.devices:

    ratfw_tick_begin -> ratboard_output -> PCA9685 model -> pulse per channel -> twin tick
    twin sample -> MPU-6050 model (FIFO at 500 Hz) and ADS1115 model (foot volts)
                -> ratboard_input (FIFO mean, ADC volts -> N, contact bits) -> ratfw_tick_end

Time: the bus has its own clock (each transfer advances it by its bus time, the drivers'
waits too). Tick n covers (t_n, t_n + 1/60 s]; its twin step is computed once its pulses are
written, and the MPU-6050 model samples only up to the time the twin has computed (TwinMPU6050:
an IMU cannot sample the future), so the FIFO frames the driver reads at the end of tick n are
tick n's sample, 8 or 9 of them at 500 Hz. The foot ADC converts during the read, after the
step: tick n's forces too.

What the sensors change (the parity bound, tests/test_board_ports.py): the twin's targets
come from the PCA9685's 12-bit counts (4.07 us at 60 Hz) instead of 1 us pulses
(device_servo_chain gives SimRobot the same targets, so the physics stays bitwise equal); the
IMU sample is the twin's quantised to one LSB (+-16 g: 4.79 mm/s^2, +-2000 deg/s: 1.06
mrad/s; the FIFO mean of identical frames is that value), so a cluster's mean gyro differs
from the ideal SITL's by at most half an LSB plus float32 rounding; a foot's force is
quantised by the ADC (ADS1115 at +-2.048 V: 62.5 uV, 0.16 mN with 2.5 N/V), so a contact bit
can differ only on a tick where that foot's force is within one ADC LSB of the threshold.
Velocity and orientation have no sensor on the board (ratboard: 0 and the identity); the
SITL puts the twin's in the sample, as the ideal SITL does, so the privileged observation
modes keep working (the estimated mode, a robot's, ignores them).

The board's status goes to the host as RAT_BOARD_STATUS (component 2) once a second and when
its safe state changes (`rat-hil doctor`), MAVLink link only.
"""

from __future__ import annotations

import ctypes as ct
import json
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from rat_hil.core.config import DEFAULT_TICK_HZ
from rat_hil.devices import driver_lib as dl
from rat_hil.devices.ads1x15 import ADS1x15
from rat_hil.devices.bus import I2CBus
from rat_hil.devices.mpu6050 import MPU6050
from rat_hil.devices.pca9685 import PCA9685
from rat_hil.devices.rig import ADS1X15_ADDR, MPU6050_ADDR, PCA9685_ADDR
from rat_hil.native.binding import servo_map
from rat_hil.native.structs import SensorSample, ServoOut
from rat_hil.sim.sitl import STATE_NAMES, Event, ServoModel, Sitl, SitlOptions

#: the board's bus speed (docs/hardware.md: 400 kHz, the MPU-6050's maximum)
BUS_HZ = 400_000.0
#: RAT_BOARD_STATUS every this many frames (1 s at 60 Hz)
STATUS_EVERY_FRAMES = 60
FIRMWARE_SYSTEM_ID = 1


class TwinMPU6050(MPU6050):
    """The MPU-6050 model whose samples stop at `horizon_s`, the time up to which the twin
    has computed the world: frames are taken there, lazily, once the twin has stepped."""

    def __init__(self) -> None:
        self.horizon_s = math.inf
        super().__init__()

    def advance(self, t_s: float) -> None:
        super().advance(min(t_s, self.horizon_s))


# ---- the board layer's mirrors (firmware/ports/board/ratboard.h) --------------------------
class BoardCfg(ct.Structure):
    _fields_ = [
        ("feet", ct.c_uint8),
        ("adc_variant", ct.c_uint8),
        ("adc_schedule", ct.c_uint8),
        ("bus_recovery", ct.c_uint8),
        ("max_bad_ticks", ct.c_uint16),
        ("foot_n_per_v", ct.c_float),
        ("foot_v_zero", ct.c_float),
        ("contact_n", ct.c_float),
        ("pwm", dl.PwmCfg),
        ("pwm_cal", dl.PwmCal),
        ("imu", dl.ImuCfg),
        ("gpio", dl.GpioCfg),
        ("gpio_read", dl.GPIO_FN),
        ("gpio_ctx", ct.c_void_p),
        ("output_enable", dl.OE_FN),
        ("oe_ctx", ct.c_void_p),
    ]


class Board(ct.Structure):
    _fields_ = [
        ("cfg", BoardCfg),
        ("bus", ct.POINTER(dl.I2C)),
        ("pwm", dl.Pca9685),
        ("imu", dl.Mpu6050),
        ("adc", dl.Ads1x15),
        ("gpio", dl.GpioFeet),
        ("board", dl.BoardState),
        ("last", dl.BoardSample),
        ("init_rc", ct.c_int),
        ("invalid", ct.c_uint32),
        ("was_safe", ct.c_uint8),
    ]


def load_board_lib() -> ct.CDLL:
    """libratdrv.so (driver_lib) with the board layer's signatures, mirrors checked."""
    lib = dl.load()
    if getattr(lib, "_ratboard_ready", False):
        return lib
    lib.ratboard_sizeof.restype = ct.c_size_t
    lib.ratboard_sizeof.argtypes = [ct.c_int]
    for which, mirror in ((0, Board), (1, BoardCfg)):
        if lib.ratboard_sizeof(which) != ct.sizeof(mirror):
            raise RuntimeError(
                f"libratdrv: sizeof {mirror.__name__} is "
                f"{lib.ratboard_sizeof(which)} in C, {ct.sizeof(mirror)} here"
            )
    p = ct.POINTER
    sigs = {
        "ratboard_cfg_default": (None, [p(BoardCfg)]),
        "ratboard_init": (ct.c_int, [p(Board), p(BoardCfg), p(dl.I2C)]),
        "ratboard_output": (ct.c_int, [p(Board), p(ServoOut)]),
        "ratboard_input": (ct.c_int, [p(Board), p(SensorSample)]),
        "ratboard_recover": (ct.c_int, [p(Board)]),
        "ratboard_safe_changed": (ct.c_int, [p(Board)]),
        "ratboard_status_frame": (
            ct.c_size_t,
            [p(Board), ct.c_uint32, ct.c_uint8, p(ct.c_uint8), p(ct.c_uint8), ct.c_size_t],
        ),
    }
    for name, (res, args) in sigs.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = res, args
    lib._ratboard_ready = True
    return lib


def board_cfg_default() -> BoardCfg:
    cfg = BoardCfg()
    load_board_lib().ratboard_cfg_default(ct.byref(cfg))
    return cfg


# ---- the parts on their bus, fed by the twin ------------------------------------------------
class TwinRig:
    """PCA9685, MPU-6050 and ADS1115 models on one bus at their addresses (rat_hil.devices.rig),
    fed by the twin tick by tick (see the module docstring for the clock). Used by the SITL's
    --devices (the C board layer in this process) and by `hitl --board linux-aarch64` (the
    board layer in the ARM binary, the bus over a socket: rat_hil.sim.hitl_linux)."""

    def __init__(self, tick_s: float, foot_n_per_v: float, speed_hz: float = BUS_HZ) -> None:
        self.tick_s = tick_s
        self.v_per_n = 1.0 / foot_n_per_v
        self.bus = I2CBus(speed_hz=speed_hz)
        self.pca = PCA9685()
        self.mpu = TwinMPU6050()
        self.adc = ADS1x15(part="ADS1115")
        self.foot_v = [0.0, 0.0, 0.0, 0.0]
        self.adc.source = lambda t: self.foot_v
        self.bus.attach(PCA9685_ADDR, self.pca)
        self.bus.attach(MPU6050_ADDR, self.mpu)
        self.bus.attach(ADS1X15_ADDR, self.adc)
        self.t_tick: float | None = None  # end of the last tick the twin computed

    def booted(self) -> None:
        """The drivers' init is done: the tick clock starts now."""
        self.t_tick = self.bus.t_s
        self.mpu.horizon_s = self.bus.t_s

    def pulses_us(self, channels: Sequence[int]) -> list[float]:
        """What servo k sees now (its channel's high time, 0 = no pulse)."""
        return [self.pca.pulse_us(int(ch)) for ch in channels]

    def feed(
        self, acc: Sequence[float], gyro: Sequence[float], foot_force: Sequence[float]
    ) -> None:
        """The twin has computed this tick: its IMU reading is sampled over the tick, its foot
        forces are what the ADC converts from now on; the bus clock is at the tick's end."""
        if self.t_tick is None:
            self.booted()
        assert self.t_tick is not None
        # a tick whose I2C work overran the period starts late: the clock slips
        self.t_tick = max(self.t_tick + self.tick_s, self.bus.t_s)
        self.mpu.acc = [float(v) for v in acc]
        self.mpu.gyro = [float(v) for v in gyro]
        self.foot_v = [float(f) * self.v_per_n for f in foot_force]
        self.mpu.horizon_s = self.t_tick
        if self.bus.t_s < self.t_tick:
            self.bus.advance(self.t_tick - self.bus.t_s)


class DeviceBoard:
    """The C board layer (ratboard) on a TwinRig's bus, through driver_lib's I2C ops."""

    def __init__(self, tick_s: float, contact_n: float, speed_hz: float = BUS_HZ) -> None:
        self.lib = load_board_lib()
        self.cfg = board_cfg_default()
        self.cfg.contact_n = contact_n  # the twin's: what a contact is, as the ideal SITL
        self.rig = TwinRig(tick_s, self.cfg.foot_n_per_v, speed_hz)
        self.drv = dl.Drivers(self.rig.bus)  # its I2C ops table calls the bus
        self.board = Board()
        self.init_rc = self.drv._check(
            self.lib.ratboard_init(ct.byref(self.board), ct.byref(self.cfg), ct.byref(self.drv.i2c))
        )
        self.rig.booted()
        self.channels = [int(c) for c in self.cfg.pwm_cal.channel]
        self._out = ServoOut()
        self._seq = ct.c_uint8(0)

    def output(self, enabled: bool, pulse_us: Sequence[int]) -> list[float]:
        """The tick's pulses through the drivers; returns what each servo sees."""
        for k, us in enumerate(pulse_us):
            self._out.pulse_us[k] = int(us)
        self._out.enabled = int(bool(enabled))
        self.drv._check(self.lib.ratboard_output(ct.byref(self.board), ct.byref(self._out)))
        return self.rig.pulses_us(self.channels)

    def input(
        self, acc: Sequence[float], gyro: Sequence[float], foot_force: Sequence[float]
    ) -> SensorSample:
        """Feed the twin's tick to the models and read them through the drivers."""
        self.rig.feed(acc, gyro, foot_force)
        s = SensorSample()
        self.drv._check(self.lib.ratboard_input(ct.byref(self.board), ct.byref(s)))
        return s

    def safe_changed(self) -> bool:
        return bool(self.lib.ratboard_safe_changed(ct.byref(self.board)))

    def status_frame(self, tick: int) -> bytes:
        buf = (ct.c_uint8 * 300)()
        n = self.lib.ratboard_status_frame(
            ct.byref(self.board), tick, FIRMWARE_SYSTEM_ID, ct.byref(self._seq), buf, len(buf)
        )
        return bytes(buf[:n])

    @property
    def counts_per_us(self) -> float:
        return 1.0 / float(self.board.pwm.us_per_count)

    def counts(self, pulse_us: int) -> int:
        return int(self.lib.ratdrv_pca9685_counts(ct.byref(self.board.pwm), int(pulse_us)))


class PulseTrace:
    """JSON lines {"frame", "state", "pulse_us": [8]} of what the servo board puts out."""

    def __init__(self, path: str) -> None:
        self._f = open(path, "w", buffering=1)  # noqa: SIM115 - line by line: a reader sees it live

    def write(self, frame: int, state: int, pulses: Sequence[float]) -> None:
        self._f.write(
            json.dumps(
                {
                    "frame": int(frame),
                    "state": STATE_NAMES.get(state, state),
                    "pulse_us": [round(p, 2) for p in pulses],
                }
            )
            + "\n"
        )

    def close(self) -> None:
        self._f.close()


def read_pulse_trace(path: str) -> list[dict[str, Any]]:
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]


def full_off_outside_arm(trace: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """What a pulse trace shows: frames before the first ARMED and after the last DISARMED
    (following an arm) and whether every servo was full-off in them."""
    states = [r["state"] for r in trace]
    first = next((i for i, st in enumerate(states) if st in ("ARMED", "RUNNING")), None)
    if first is None:
        return {"armed": False}
    last = max(i for i, st in enumerate(states) if st in ("ARMED", "RUNNING"))
    before, after = trace[:first], trace[last + 1 :]
    driven = [r for r in trace[first : last + 1] if any(r["pulse_us"])]
    on = [p for r in driven for p in r["pulse_us"] if p]
    return {
        "armed": True,
        "frames": len(trace),
        "frames_before_arm": len(before),
        "frames_after_disarm": len(after),
        "full_off_before_arm": all(not any(r["pulse_us"]) for r in before),
        "full_off_after_disarm": all(not any(r["pulse_us"]) for r in after),
        "frames_driven_while_armed": len(driven),
        "pulse_us_range_while_driven": [min(on), max(on)] if on else None,
    }


# ---- the SITL -------------------------------------------------------------------------------
class DeviceSitl(Sitl):
    """Sitl with the board layer and the device models between the core and the twin."""

    def __init__(
        self,
        options: SitlOptions | None = None,
        on_event: Callable[[Event], None] | None = None,
        pulse_trace: str | None = None,
    ) -> None:
        """pulse_trace: a file of JSON lines, one per frame: the firmware's state and what each
        servo's PCA9685 channel puts out (the proof that nothing is driven before ARM)."""
        opt = options or SitlOptions()
        if opt.servo_input != "pulse":
            raise ValueError("--devices: the servos see the PCA9685's pulses (servo_input 'pulse')")
        super().__init__(opt, on_event)
        self.devices = DeviceBoard(self.tick_s, self.twin.contact_threshold_n)
        self._status_pending = bytearray()
        self._trace = PulseTrace(pulse_trace) if pulse_trace else None
        self._event(
            "devices",
            init=dl.ERR_NAMES.get(self.devices.init_rc, "?"),
            safe=bool(self.devices.board.board.safe),
            reason=dl.REASON_NAMES.get(int(self.devices.board.board.reason), "?"),
        )

    def _physics_tick(
        self, enabled: bool, pulse_us: Any, angle_rad: Any = None, in_cluster: bool = False
    ) -> Any:
        dev = self.devices
        seen = dev.output(enabled, pulse_us)
        if self._trace is not None:
            self._trace.write(self.frames, self.fw.state, seen)
        on = any(p > 0.0 for p in seen)
        sample = super()._physics_tick(on, seen, None, in_cluster)
        s = dev.input(sample.acc, sample.gyro, sample.foot_force)
        # no sensor on the board measures them: the twin's (module docstring)
        for k in range(3):
            s.vel[k] = float(sample.vel[k])
        for k in range(4):
            s.quat[k] = float(sample.quat[k])
        return s

    def _frame(self) -> str:
        kind = super()._frame()
        if self.can_bus is None and (
            self.devices.safe_changed() or self.frames % STATUS_EVERY_FRAMES == 0
        ):
            self._status_pending += self.devices.status_frame(self.fw.tick_count)
        return kind

    def close(self) -> None:
        if self._trace is not None:
            self._trace.close()
        super().close()

    def _firmware_out(self) -> bytes:
        data = super()._firmware_out()
        if self._status_pending:
            data += bytes(self._status_pending)
            self._status_pending.clear()
        return data


def device_servo_chain(board: DeviceBoard | None = None) -> Callable[[np.ndarray], np.ndarray]:
    """ServoModel.chain with the PCA9685 between firmware and servo: action -> firmware's
    1 us pulse -> the driver's 12-bit count -> the chip's high time -> servo angle. Routing
    SimRobot's targets through it removes the only physical difference of --devices."""
    board = board or DeviceBoard(1.0 / DEFAULT_TICK_HZ, 0.05)
    servo = ServoModel()
    count_us = board.rig.pca.count_us

    def chain(action: np.ndarray) -> np.ndarray:
        pulses = [servo_map(float(a), servo.cal)[1] for a in np.asarray(action, np.float32)]
        return servo.angles([board.counts(us) * count_us for us in pulses])

    return chain
