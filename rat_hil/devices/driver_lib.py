"""ctypes binding of the C device drivers (firmware/drivers, libratdrv.so) with their I2C
ops calling back into a Python bus (``bus.I2CBus`` and its device models).

The library is built on demand like libratfw (rat_hil.native.build): ``$RATDRV_LIB`` if set,
else ``<firmware build root>/pylib-drivers/lib/libratdrv.so`` from the firmware's CMake
(target ratdrv_host, tests off), rebuilt when a driver source is newer. Struct sizes are
checked against the C ones (``ratdrv_host_sizeof``) before use.

    from rat_hil.devices.bus import I2CBus
    from rat_hil.devices.driver_lib import Drivers
    bus = I2CBus(); ...attach the models...
    drv = Drivers(bus)                  # the C drivers on this bus
    drv.init_pwm(); drv.init_imu(); drv.init_adc(); drv.init_board()
    drv.output([1500] * 8, armed=True); sample = drv.input()
"""

from __future__ import annotations

import ctypes as ct
import os
import shutil
import subprocess
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from rat_hil.core.config import N_SERVOS
from rat_hil.devices.bus import BusStuck, BusTimeout, I2CBus, I2CError
from rat_hil.native.build import BUILD_ROOT, FIRMWARE_DIR, exclusive_lock

DRIVERS_DIR = FIRMWARE_DIR / "drivers"
BOARD_DIR = FIRMWARE_DIR / "ports" / "board"
BUILD_DIR = BUILD_ROOT / "pylib-drivers"
LIB_PATH = BUILD_DIR / "lib" / "libratdrv.so"

# enum ratdrv_err
OK, E_NACK, E_TIMEOUT, E_BUS_STUCK, E_ARG = 0, -1, -2, -3, -4
E_WHO_AM_I, E_FIFO_OVERFLOW, E_DEVICE_RESET, E_NO_DATA, E_NOT_READY, E_VERIFY = (
    -5,
    -6,
    -7,
    -8,
    -9,
    -10,
)
N_ERR = 11
ERR_NAMES = {
    OK: "ok",
    E_NACK: "nack",
    E_TIMEOUT: "timeout",
    E_BUS_STUCK: "bus_stuck",
    E_ARG: "arg",
    E_WHO_AM_I: "who_am_i",
    E_FIFO_OVERFLOW: "fifo_overflow",
    E_DEVICE_RESET: "device_reset",
    E_NO_DATA: "no_data",
    E_NOT_READY: "not_ready",
    E_VERIFY: "verify",
}
# enum ratdrv_board_reason
REASON_NAMES = {
    0: "none",
    1: "pwm_init",
    2: "imu_init",
    3: "feet_init",
    4: "pwm_reset",
    5: "bad_ticks",
}
FEET_NONE, FEET_ADC, FEET_GPIO = 0, 1, 2
ADS1015, ADS1115 = 0, 1
ADS_SINGLE_SHOT, ADS_CONTINUOUS = 0, 1

XFER_FN = ct.CFUNCTYPE(
    ct.c_int,
    ct.c_void_p,
    ct.c_uint8,
    ct.POINTER(ct.c_uint8),
    ct.c_size_t,
    ct.POINTER(ct.c_uint8),
    ct.c_size_t,
)
DELAY_FN = ct.CFUNCTYPE(None, ct.c_void_p, ct.c_uint32)
RECOVER_FN = ct.CFUNCTYPE(ct.c_int, ct.c_void_p)
GPIO_FN = ct.CFUNCTYPE(ct.c_int, ct.c_void_p, ct.c_uint16)
OE_FN = ct.CFUNCTYPE(ct.c_int, ct.c_void_p, ct.c_int)


# ---- struct mirrors (ratdrv/*.h) -----------------------------------------------------------
class I2C(ct.Structure):
    _fields_ = [
        ("xfer", XFER_FN),
        ("delay_us", DELAY_FN),
        ("recover", RECOVER_FN),
        ("ctx", ct.c_void_p),
        ("n_xfers", ct.c_uint32),
        ("n_bytes", ct.c_uint32),
        ("n_failed", ct.c_uint32),
    ]


class Faults(ct.Structure):
    _fields_ = [("count", ct.c_uint32 * N_ERR), ("last", ct.c_int8)]

    def as_dict(self) -> dict[str, int]:
        return {ERR_NAMES[-k]: int(self.count[k]) for k in range(1, N_ERR) if self.count[k]}


class PwmCfg(ct.Structure):
    _fields_ = [
        ("osc_hz", ct.c_float),
        ("pwm_hz", ct.c_float),
        ("addr", ct.c_uint8),
        ("soft_reset", ct.c_uint8),
    ]


class PwmCal(ct.Structure):
    _fields_ = [
        ("channel", ct.c_uint8 * N_SERVOS),
        ("min_us", ct.c_uint16 * N_SERVOS),
        ("max_us", ct.c_uint16 * N_SERVOS),
    ]


class Pca9685(ct.Structure):
    _fields_ = [
        ("bus", ct.POINTER(I2C)),
        ("cfg", PwmCfg),
        ("cal", PwmCal),
        ("us_per_count", ct.c_float),
        ("prescale", ct.c_uint8),
        ("mode1", ct.c_uint8),
        ("ready", ct.c_uint8),
        ("first_ch", ct.c_uint8),
        ("last_ch", ct.c_uint8),
        ("driving", ct.c_uint8),
        ("resets_detected", ct.c_uint32),
        ("writes", ct.c_uint32),
        ("faults", Faults),
    ]


class ImuCfg(ct.Structure):
    _fields_ = [
        ("addr", ct.c_uint8),
        ("who_am_i", ct.c_uint8),
        ("dlpf_cfg", ct.c_uint8),
        ("smplrt_div", ct.c_uint8),
    ]


class ImuSample(ct.Structure):
    _fields_ = [("acc", ct.c_float * 3), ("gyro", ct.c_float * 3), ("n_frames", ct.c_uint16)]


class Mpu6050(ct.Structure):
    _fields_ = [
        ("bus", ct.POINTER(I2C)),
        ("cfg", ImuCfg),
        ("ready", ct.c_uint8),
        ("who_am_i_read", ct.c_uint8),
        ("overflows", ct.c_uint32),
        ("frames", ct.c_uint32),
        ("ticks", ct.c_uint32),
        ("faults", Faults),
    ]


class AdcCfg(ct.Structure):
    _fields_ = [
        ("addr", ct.c_uint8),
        ("variant", ct.c_uint8),
        ("schedule", ct.c_uint8),
        ("pga", ct.c_uint8),
        ("dr", ct.c_uint8),
    ]


class Ads1x15(ct.Structure):
    _fields_ = [
        ("bus", ct.POINTER(I2C)),
        ("cfg", AdcCfg),
        ("ready", ct.c_uint8),
        ("next_ch", ct.c_uint8),
        ("fresh", ct.c_uint8),
        ("seen", ct.c_uint8),
        ("raw", ct.c_int16 * 4),
        ("volts", ct.c_float * 4),
        ("fsr_v", ct.c_float),
        ("conv_us", ct.c_uint32),
        ("faults", Faults),
    ]


class GpioCfg(ct.Structure):
    _fields_ = [("pin", ct.c_uint16 * 4), ("active_low", ct.c_uint8), ("n_debounce", ct.c_uint8)]


class GpioFeet(ct.Structure):
    _fields_ = [
        ("read", GPIO_FN),
        ("ctx", ct.c_void_p),
        ("cfg", GpioCfg),
        ("integ", ct.c_uint8 * 4),
        ("contacts", ct.c_uint8),
        ("faults", Faults),
    ]


class BoardCfg(ct.Structure):
    _fields_ = [
        ("max_bad_ticks", ct.c_uint16),
        ("feet", ct.c_uint8),
        ("bus_recovery", ct.c_uint8),
        ("output_enable", OE_FN),
        ("oe_ctx", ct.c_void_p),
    ]


class BoardSample(ct.Structure):
    _fields_ = [
        ("imu", ImuSample),
        ("foot", ct.c_float * 4),
        ("contacts", ct.c_uint8),
        ("foot_fresh", ct.c_uint8),
        ("valid", ct.c_uint8),
    ]


class BoardState(ct.Structure):
    _fields_ = [
        ("cfg", BoardCfg),
        ("bus", ct.POINTER(I2C)),
        ("pwm", ct.POINTER(Pca9685)),
        ("imu", ct.POINTER(Mpu6050)),
        ("adc", ct.POINTER(Ads1x15)),
        ("gpio", ct.POINTER(GpioFeet)),
        ("safe", ct.c_uint8),
        ("reason", ct.c_uint8),
        ("last_error", ct.c_int8),
        ("tick_bad", ct.c_uint8),
        ("armed", ct.c_uint8),
        ("oe_on", ct.c_uint8),
        ("bad_ticks", ct.c_uint16),
        ("ticks", ct.c_uint32),
        ("bad_ticks_total", ct.c_uint32),
        ("safe_entries", ct.c_uint32),
        ("bus_recoveries", ct.c_uint32),
    ]


_MIRRORS = (I2C, Pca9685, Mpu6050, Ads1x15, GpioFeet, BoardState, BoardSample)


# ---- building and loading ------------------------------------------------------------------
def _sources() -> list[Path]:
    dirs = (DRIVERS_DIR, BOARD_DIR)  # libratdrv.so has the board layer too
    return [p for d in dirs for p in d.rglob("*") if p.suffix in (".c", ".h", ".txt")]


def build(quiet: bool = True) -> Path:
    cmake = shutil.which("cmake")
    if cmake is None:
        raise RuntimeError("cmake not found: needed to build the driver library libratdrv")
    BUILD_DIR.mkdir(parents=True, exist_ok=True)
    out = subprocess.DEVNULL if quiet else None
    for cmd in (
        [
            cmake,
            "-S",
            str(FIRMWARE_DIR),
            "-B",
            str(BUILD_DIR),
            "-DCMAKE_BUILD_TYPE=Release",
            "-DRATFW_BUILD_TESTS=OFF",
            "-DRATFW_BUILD_TOOLS=OFF",
            f"-DPython3_EXECUTABLE={sys.executable}",
        ],
        [cmake, "--build", str(BUILD_DIR), "--target", "ratdrv_host"],
    ):
        proc = subprocess.run(cmd, stdout=out, stderr=subprocess.PIPE, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"building libratdrv failed: {' '.join(cmd)}\n{proc.stderr}")
    return LIB_PATH


def ensure_built(rebuild: bool = False) -> Path:
    env = os.environ.get("RATDRV_LIB")
    if env:
        return Path(env)
    with exclusive_lock(BUILD_DIR / ".build.lock"):
        built = LIB_PATH.stat().st_mtime if LIB_PATH.is_file() else None
        if rebuild or built is None or any(p.stat().st_mtime > built for p in _sources()):
            build()
    return LIB_PATH


_lib: ct.CDLL | None = None


def load() -> ct.CDLL:
    global _lib
    if _lib is not None:
        return _lib
    lib = ct.CDLL(str(ensure_built()))
    lib.ratdrv_host_sizeof.restype = ct.c_size_t
    lib.ratdrv_host_sizeof.argtypes = [ct.c_int]
    for kind, mirror in enumerate(_MIRRORS):
        c_size = lib.ratdrv_host_sizeof(kind)
        if c_size != ct.sizeof(mirror):
            raise RuntimeError(
                f"libratdrv: sizeof {mirror.__name__} is {c_size} in C, "
                f"{ct.sizeof(mirror)} in the ctypes mirror"
            )
    p = ct.POINTER
    sigs = {
        "ratdrv_pca9685_cfg_default": (None, [p(PwmCfg)]),
        "ratdrv_pca9685_cal_default": (None, [p(PwmCal)]),
        "ratdrv_pca9685_prescale": (ct.c_uint8, [ct.c_float, ct.c_float]),
        "ratdrv_pca9685_counts": (ct.c_uint16, [p(Pca9685), ct.c_uint16]),
        "ratdrv_pca9685_init": (ct.c_int, [p(Pca9685), p(I2C), p(PwmCfg), p(PwmCal)]),
        "ratdrv_pca9685_reinit": (ct.c_int, [p(Pca9685)]),
        "ratdrv_pca9685_write": (ct.c_int, [p(Pca9685), p(ct.c_uint16)]),
        "ratdrv_pca9685_all_off": (ct.c_int, [p(Pca9685)]),
        "ratdrv_pca9685_check": (ct.c_int, [p(Pca9685)]),
        "ratdrv_mpu6050_cfg_default": (None, [p(ImuCfg)]),
        "ratdrv_mpu6050_rate_hz": (ct.c_float, [p(ImuCfg)]),
        "ratdrv_mpu6050_init": (ct.c_int, [p(Mpu6050), p(I2C), p(ImuCfg)]),
        "ratdrv_mpu6050_reinit": (ct.c_int, [p(Mpu6050)]),
        "ratdrv_mpu6050_read": (ct.c_int, [p(Mpu6050), p(ImuSample)]),
        "ratdrv_ads1x15_cfg_default": (None, [p(AdcCfg), ct.c_uint8]),
        "ratdrv_ads1x15_config_word": (ct.c_uint16, [p(AdcCfg), ct.c_uint8]),
        "ratdrv_ads1x15_init": (ct.c_int, [p(Ads1x15), p(I2C), p(AdcCfg)]),
        "ratdrv_ads1x15_read": (ct.c_int, [p(Ads1x15)]),
        "ratdrv_gpio_feet_init": (ct.c_int, [p(GpioFeet), GPIO_FN, ct.c_void_p, p(GpioCfg)]),
        "ratdrv_gpio_feet_read": (ct.c_int, [p(GpioFeet)]),
        "ratdrv_board_init": (
            ct.c_int,
            [p(BoardState), p(BoardCfg), p(I2C), p(Pca9685), p(Mpu6050), p(Ads1x15), p(GpioFeet)],
        ),
        "ratdrv_board_output": (ct.c_int, [p(BoardState), p(ct.c_uint16), ct.c_int]),
        "ratdrv_board_input": (ct.c_int, [p(BoardState), p(BoardSample)]),
        "ratdrv_board_recover": (ct.c_int, [p(BoardState)]),
    }
    for name, (res, args) in sigs.items():
        fn = getattr(lib, name)
        fn.restype = res
        fn.argtypes = args
    _lib = lib
    return lib


# ---- the drivers on a Python bus -----------------------------------------------------------
def _code(e: I2CError) -> int:
    if isinstance(e, BusStuck):
        return E_BUS_STUCK
    if isinstance(e, BusTimeout):
        return E_TIMEOUT
    return E_NACK


@dataclass
class Sample:
    """One board tick's sample, as the C board returned it."""

    rc: int
    valid: bool
    acc: tuple[float, float, float]
    gyro: tuple[float, float, float]
    n_frames: int
    foot: tuple[float, float, float, float]
    foot_fresh: int
    contacts: int


class Drivers:
    """The C drivers (one PCA9685, one MPU-6050, optionally an ADS1x15 or GPIO feet, the
    board) with their I2C ops on `bus`. Python exceptions never cross into C: a bus error
    becomes its ratdrv_err code, anything else is re-raised after the C call returns."""

    def __init__(self, bus: I2CBus, gpio_levels: Sequence[int] | None = None) -> None:
        self.lib = load()
        self.bus = bus
        self.gpio_levels = list(gpio_levels) if gpio_levels is not None else [0, 0, 0, 0]
        self._error: BaseException | None = None
        self._xfer = XFER_FN(self._on_xfer)
        self._delay = DELAY_FN(self._on_delay)
        self._recover = RECOVER_FN(self._on_recover)
        self._gpio = GPIO_FN(self._on_gpio)
        self._oe = OE_FN(self._on_oe)
        #: the OE line (with init_board(oe=...)): called with True = outputs enabled
        self.on_oe: Callable[[bool], None] | None = None
        self.i2c = I2C(self._xfer, self._delay, self._recover, None, 0, 0, 0)
        self.pwm = Pca9685()
        self.imu = Mpu6050()
        self.adc = Ads1x15()
        self.feet = GpioFeet()
        self.board = BoardState()
        self.feet_kind = FEET_NONE

    # callbacks: never raise into C
    def _on_xfer(self, _ctx, addr, wr, n_wr, rd, n_rd) -> int:  # type: ignore[no-untyped-def]
        try:
            data = ct.string_at(wr, n_wr) if n_wr else b""
            got = self.bus.transfer(int(addr), data, int(n_rd))
            if n_rd:
                ct.memmove(rd, got, n_rd)
            return OK
        except I2CError as e:
            return _code(e)
        except BaseException as e:  # noqa: BLE001 - a model bug: report it after the C call
            self._error = e
            return E_NACK

    def _on_delay(self, _ctx, us) -> None:  # type: ignore[no-untyped-def]
        self.bus.delay_us(int(us))

    def _on_recover(self, _ctx) -> int:  # type: ignore[no-untyped-def]
        return OK if self.bus.recover() else E_BUS_STUCK

    def _on_gpio(self, _ctx, pin) -> int:  # type: ignore[no-untyped-def]
        v = self.gpio_levels[int(pin) % len(self.gpio_levels)]
        return int(v)

    def _on_oe(self, _ctx, enable) -> int:  # type: ignore[no-untyped-def]
        try:
            if self.on_oe is not None:
                self.on_oe(bool(enable))
            return OK
        except BaseException as e:  # noqa: BLE001 - reported after the C call
            self._error = e
            return E_NACK

    def _check(self, rc: int) -> int:
        if self._error is not None:
            e, self._error = self._error, None
            raise e
        return int(rc)

    # ---- devices ---------------------------------------------------------------------------
    def init_pwm(
        self,
        pwm_hz: float = 0.0,
        osc_hz: float = 0.0,
        channels: Sequence[int] | None = None,
        min_us: Sequence[int] | None = None,
        max_us: Sequence[int] | None = None,
        soft_reset: bool = True,
    ) -> int:
        cfg = PwmCfg()
        self.lib.ratdrv_pca9685_cfg_default(ct.byref(cfg))
        cfg.pwm_hz, cfg.osc_hz, cfg.soft_reset = pwm_hz, osc_hz, int(soft_reset)
        cal = PwmCal()
        self.lib.ratdrv_pca9685_cal_default(ct.byref(cal))
        for k in range(N_SERVOS):
            if channels is not None:
                cal.channel[k] = channels[k]
            if min_us is not None:
                cal.min_us[k] = min_us[k]
            if max_us is not None:
                cal.max_us[k] = max_us[k]
        return self._check(
            self.lib.ratdrv_pca9685_init(
                ct.byref(self.pwm), ct.byref(self.i2c), ct.byref(cfg), ct.byref(cal)
            )
        )

    def pwm_write(self, pulse_us: Sequence[int]) -> int:
        arr = (ct.c_uint16 * N_SERVOS)(*pulse_us)
        return self._check(self.lib.ratdrv_pca9685_write(ct.byref(self.pwm), arr))

    def counts(self, pulse_us: int) -> int:
        return int(self.lib.ratdrv_pca9685_counts(ct.byref(self.pwm), pulse_us))

    def init_imu(self, dlpf_cfg: int = 0xFF, smplrt_div: int = 1, who_am_i: int = 0) -> int:
        cfg = ImuCfg()
        self.lib.ratdrv_mpu6050_cfg_default(ct.byref(cfg))
        cfg.dlpf_cfg, cfg.smplrt_div = dlpf_cfg, smplrt_div
        if who_am_i:
            cfg.who_am_i = who_am_i
        return self._check(
            self.lib.ratdrv_mpu6050_init(ct.byref(self.imu), ct.byref(self.i2c), ct.byref(cfg))
        )

    def imu_read(self) -> tuple[int, ImuSample]:
        s = ImuSample()
        rc = self._check(self.lib.ratdrv_mpu6050_read(ct.byref(self.imu), ct.byref(s)))
        return rc, s

    def init_adc(
        self,
        variant: int = ADS1115,
        schedule: int = ADS_SINGLE_SHOT,
        pga: int | None = None,
        dr: int | None = None,
    ) -> int:
        cfg = AdcCfg()
        self.lib.ratdrv_ads1x15_cfg_default(ct.byref(cfg), variant)
        cfg.schedule = schedule
        if pga is not None:
            cfg.pga = pga
        if dr is not None:
            cfg.dr = dr
        self.feet_kind = FEET_ADC
        return self._check(
            self.lib.ratdrv_ads1x15_init(ct.byref(self.adc), ct.byref(self.i2c), ct.byref(cfg))
        )

    def adc_read(self) -> int:
        return self._check(self.lib.ratdrv_ads1x15_read(ct.byref(self.adc)))

    def init_gpio_feet(
        self, pins: Sequence[int] = (0, 1, 2, 3), active_low: int = 0, n_debounce: int = 2
    ) -> int:
        cfg = GpioCfg((ct.c_uint16 * 4)(*pins), active_low, n_debounce)
        self.feet_kind = FEET_GPIO
        return self._check(
            self.lib.ratdrv_gpio_feet_init(ct.byref(self.feet), self._gpio, None, ct.byref(cfg))
        )

    # ---- the board ---------------------------------------------------------------------------
    def init_board(
        self,
        max_bad_ticks: int = 0,
        bus_recovery: bool = True,
        oe: Callable[[bool], None] | None = None,
    ) -> int:
        """oe: the PCA9685's OE line (True: outputs enabled); None: not wired."""
        self.on_oe = oe
        cfg = BoardCfg(max_bad_ticks, self.feet_kind, int(bus_recovery))
        if oe is not None:
            cfg.output_enable = self._oe
        return self._check(
            self.lib.ratdrv_board_init(
                ct.byref(self.board),
                ct.byref(cfg),
                ct.byref(self.i2c),
                ct.byref(self.pwm),
                ct.byref(self.imu),
                ct.byref(self.adc),
                ct.byref(self.feet),
            )
        )

    def output(self, pulse_us: Sequence[int], armed: bool) -> int:
        arr = (ct.c_uint16 * N_SERVOS)(*pulse_us)
        return self._check(self.lib.ratdrv_board_output(ct.byref(self.board), arr, int(armed)))

    def input(self) -> Sample:
        s = BoardSample()
        rc = self._check(self.lib.ratdrv_board_input(ct.byref(self.board), ct.byref(s)))
        return Sample(
            rc=rc,
            valid=bool(s.valid),
            acc=tuple(s.imu.acc),  # type: ignore[arg-type]
            gyro=tuple(s.imu.gyro),  # type: ignore[arg-type]
            n_frames=int(s.imu.n_frames),
            foot=tuple(s.foot),  # type: ignore[arg-type]
            foot_fresh=int(s.foot_fresh),
            contacts=int(s.contacts),
        )

    def recover(self) -> int:
        return self._check(self.lib.ratdrv_board_recover(ct.byref(self.board)))

    @property
    def safe(self) -> bool:
        return bool(self.board.safe)

    @property
    def reason(self) -> str:
        return REASON_NAMES.get(int(self.board.reason), str(self.board.reason))
