"""The board's I2C traffic per tick, the agreement with Adafruit's drivers, and fault cases:
the C drivers (firmware/drivers, through rat_hil.devices.driver_lib) against the register
models (rat_hil.devices) on the simulated bus.

    python -m rat_hil.bench.board [--ticks 240]
    python -m rat_hil.bench.board --only cortex_m4_instructions   # one section, the rest kept

Traffic: every transfer the C drivers make in a tick (the PCA9685's MODE1 check and its
one burst, the MPU-6050's INT_STATUS, FIFO_COUNT and FIFO read, the foot ADC's
conversions) as the bus counts it: bytes on the wire (address bytes included) and bus time
in SCL periods (9 per byte, 1 per START / repeated START / STOP: rat_hil.devices.bus) at
100 and 400 kHz, beside the ADC's conversion waits and the 60 Hz tick. Reference: the
same registers set and read by Adafruit's CircuitPython PCA9685, MPU6050 and ADS1x15
drivers (the [test] extra) through a busio.I2C adapter. Faults: each case injected into a
running armed board and the state the drivers and the board ended in. Instructions per tick
on the Cortex-M4F: rat_hil.bench.drivers_cm4 (the drivers and the board layer against fake
chips in a bare image on QEMU netduinoplus2, -icount shift=0).
Writes docs/results/board.{md,json}.
"""

from __future__ import annotations

import argparse
import math
import random
import shutil
import subprocess
import tempfile
import textwrap
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from rat_hil.core.config import DEFAULT_TICK_HZ
from rat_hil.devices import driver_lib as dl
from rat_hil.devices.bus import Transfer, transfer_bits
from rat_hil.devices.mpu6050 import STANDARD_GRAVITY
from rat_hil.devices.pca9685 import LED0_ON_L
from rat_hil.devices.rig import ADS1X15_ADDR, MPU6050_ADDR, PCA9685_ADDR, Rig, make_rig

TICK_MS = 1000.0 / DEFAULT_TICK_HZ
SPEEDS_HZ = (100_000.0, 400_000.0)
NEUTRAL_US = [1500] * dl.N_SERVOS
#: the foot-sensor set-ups measured: (name, ADC part or None, C schedule, DR field)
FEET_SETUPS: tuple[tuple[str, str | None, int, int | None], ...] = (
    ("ads1015_single_shot_3300sps", "ADS1015", dl.ADS_SINGLE_SHOT, 6),
    ("ads1115_single_shot_860sps", "ADS1115", dl.ADS_SINGLE_SHOT, 7),
    ("ads1115_continuous_860sps", "ADS1115", dl.ADS_CONTINUOUS, 7),
    ("gpio_switches", None, dl.ADS_SINGLE_SHOT, None),
)
DEVICE_NAMES = {
    PCA9685_ADDR: "pca9685",
    MPU6050_ADDR: "mpu6050",
    ADS1X15_ADDR: "ads1x15",
    0: "general_call",
}


def boot(
    speed_hz: float = 400_000.0,
    adc: str | None = "ADS1115",
    schedule: int = dl.ADS_SINGLE_SHOT,
    dr: int | None = None,
    max_bad_ticks: int = 0,
    who_am_i: int | None = None,
    oe: bool = False,
) -> tuple[Rig, dl.Drivers]:
    """Models on a bus and the C drivers initialised on it (board included); oe: the
    PCA9685's OE pin wired to a GPIO the board drives (pulled up: outputs off at power-up)."""
    rig = make_rig(speed_hz, adc)
    rig.pca.oe_high = oe
    if who_am_i is not None:
        rig.mpu.who_am_i = who_am_i
    drv = dl.Drivers(rig.bus)
    drv.init_pwm()
    drv.init_imu()
    if adc is not None:
        drv.init_adc(dl.ADS1015 if adc == "ADS1015" else dl.ADS1115, schedule, dr=dr)
    else:
        drv.init_gpio_feet()
    pca = rig.pca

    def oe_line(enable: bool) -> None:
        pca.oe_high = not enable

    drv.init_board(max_bad_ticks=max_bad_ticks, oe=oe_line if oe else None)
    return rig, drv


class TickRunner:
    """Runs board ticks at the tick rate on the bus's clock and tallies each tick's transfers."""

    def __init__(self, rig: Rig, drv: dl.Drivers, tick_hz: float = DEFAULT_TICK_HZ) -> None:
        self.rig, self.drv, self.period = rig, drv, 1.0 / tick_hz
        self.t_next = math.ceil(rig.bus.t_s / self.period) * self.period
        self.current: list[Transfer] = []
        self.late = 0
        rig.bus.on_transfer = self.current.append

    def tick(self, pulses: Sequence[int], armed: bool) -> dict[str, Any]:
        bus = self.rig.bus
        if bus.t_s < self.t_next:
            bus.advance(self.t_next - bus.t_s)
        elif bus.t_s > self.t_next + 1e-9:
            self.late += 1  # the previous tick ran past this one's start
        start = bus.t_s
        self.current.clear()
        rc_out = self.drv.output(pulses, armed)
        sample = self.drv.input()
        self.t_next += self.period
        ok = [x for x in self.current if x.error is None]
        per_dev: dict[str, int] = {}
        for x in self.current:
            name = DEVICE_NAMES.get(x.addr, hex(x.addr))
            per_dev[name] = per_dev.get(name, 0) + (x.wire_bytes if x.error is None else 1)
        bus_s = sum(transfer_bits(len(x.wr), x.n_rd) for x in ok) / bus.speed_hz
        return {
            "rc_out": rc_out,
            "sample": sample,
            "safe": self.drv.safe,
            "transfers": len(self.current),
            "bytes": sum(per_dev.values()),
            "bytes_by_device": per_dev,
            "bus_ms": bus_s * 1e3,
            "elapsed_ms": (bus.t_s - start) * 1e3,
        }


# ---- traffic ---------------------------------------------------------------------------------
def traffic(ticks: int = 240, warmup: int = 5) -> list[dict[str, Any]]:
    rows = []
    for name, part, schedule, dr in FEET_SETUPS:
        for speed in SPEEDS_HZ:
            rig, drv = boot(speed, part, schedule, dr)
            run = TickRunner(rig, drv)
            for _ in range(warmup):
                run.tick(NEUTRAL_US, armed=True)
            late0 = run.late
            recs = [run.tick(NEUTRAL_US, armed=True) for _ in range(ticks)]
            n_bytes = [r["bytes"] for r in recs]
            bus_ms = [r["bus_ms"] for r in recs]
            busy_ms = [r["elapsed_ms"] for r in recs]
            by_dev: dict[str, float] = {}
            for r in recs:
                for k, v in r["bytes_by_device"].items():
                    by_dev[k] = by_dev.get(k, 0.0) + v / ticks
            rows.append(
                {
                    "feet": name,
                    "i2c_khz": speed / 1e3,
                    "ticks": ticks,
                    "i2c_bytes_per_tick_mean": sum(n_bytes) / ticks,
                    "i2c_bytes_per_tick_max": max(n_bytes),
                    "i2c_bytes_per_tick_by_device": {
                        k: round(v, 2) for k, v in sorted(by_dev.items())
                    },
                    "transfers_per_tick": sum(r["transfers"] for r in recs) / ticks,
                    "i2c_bus_ms_per_tick_mean": sum(bus_ms) / ticks,
                    "i2c_bus_ms_per_tick_max": max(bus_ms),
                    "i2c_tick_busy_ms_mean": sum(busy_ms) / ticks,
                    "i2c_tick_busy_ms_max": max(busy_ms),
                    "tick_ms": TICK_MS,
                    "i2c_bus_share_of_tick_max": max(bus_ms) / TICK_MS,
                    "late_ticks": run.late - late0,
                    "valid_samples": sum(r["sample"].valid for r in recs),
                    "imu_frames_per_tick": sum(r["sample"].n_frames for r in recs) / ticks,
                }
            )
    return rows


# ---- agreement with Adafruit's CircuitPython drivers ------------------------------------------
def _adafruit_mpu_view(i2c: Any) -> Any:
    """An adafruit_mpu6050.MPU6050 on the bus without its __init__ (which resets the chip):
    its register properties read what the C driver configured."""
    import adafruit_mpu6050
    from adafruit_bus_device.i2c_device import I2CDevice

    view = object.__new__(adafruit_mpu6050.MPU6050)
    view.i2c_device = I2CDevice(i2c, MPU6050_ADDR)
    return view


def reference(seeds: Sequence[int] = (1, 2, 3)) -> dict[str, Any]:
    """Adafruit's drivers and the C drivers on the same models: the same register values."""
    import adafruit_bus_device.i2c_device as i2c_device_mod
    import adafruit_mpu6050
    import adafruit_pca9685
    from adafruit_ads1x15 import ads1x15, ads1015, ads1115
    from adafruit_ads1x15.analog_in import AnalogIn

    from rat_hil.devices.circuitpython import BusioI2C, sleeping

    mods = (adafruit_pca9685, adafruit_mpu6050, i2c_device_mod, ads1x15)
    out: dict[str, Any] = {"library_versions": {}, "seeds": list(seeds)}
    for m in (adafruit_pca9685, adafruit_mpu6050, ads1x15):
        out["library_versions"][m.__name__] = getattr(m, "__version__", "?")

    # PCA9685: the prescale for 60 Hz; pulses written by one, read by the other
    pca: dict[str, Any] = {"cases": 0, "mismatches": 0}
    for seed in seeds:
        rng = random.Random(seed)
        rig_a = make_rig(adc=None)
        i2c = BusioI2C(rig_a.bus)
        with sleeping(rig_a.bus, *mods):
            ada = adafruit_pca9685.PCA9685(i2c)
            ada.frequency = DEFAULT_TICK_HZ
        pca["adafruit_prescale"] = rig_a.pca.prescale
        pca["adafruit_frequency_hz"] = ada.frequency
        rig_c, drv = boot(adc=None)
        pca["c_prescale"] = rig_c.pca.prescale
        pulses = [rng.randint(700, 2300) for _ in range(dl.N_SERVOS)]
        drv.output(pulses, armed=True)
        # Adafruit reads what the C driver wrote: duty_cycle = OFF count << 4
        ada_c = adafruit_pca9685.PCA9685.__new__(adafruit_pca9685.PCA9685)
        ada_c.i2c_device = i2c_device_mod.I2CDevice(BusioI2C(rig_c.bus), PCA9685_ADDR)
        ada_c.channels = adafruit_pca9685.PCAChannels(ada_c)
        ada_c.reference_clock_speed = 25_000_000
        for k, us in enumerate(pulses):
            pca["cases"] += 1
            counts = drv.counts(us)
            if ada_c.channels[k].duty_cycle != counts << 4 or rig_c.pca.pulse_counts(k) != counts:
                pca["mismatches"] += 1
            # and the other way: Adafruit writes the same counts, the model's pulse agrees
            ada.channels[k].duty_cycle = counts << 4
            if abs(rig_a.pca.pulse_us(k) - rig_c.pca.pulse_us(k)) > 1e-9:
                pca["mismatches"] += 1
        pca["c_frequency_readback_hz"] = ada_c.frequency
    pca["agree"] = pca["mismatches"] == 0 and pca["adafruit_prescale"] == pca["c_prescale"]
    out["pca9685"] = pca

    # MPU-6050: the configuration the C driver set, read by Adafruit; the SI values of both
    mpu: dict[str, Any] = {"cases": 0, "max_acc_diff_m_s2": 0.0, "max_gyro_diff_rad_s": 0.0}
    for seed in seeds:
        rng = random.Random(100 + seed)
        acc = [rng.uniform(-12.0, 12.0) for _ in range(3)]
        gyro = [rng.uniform(-6.0, 6.0) for _ in range(3)]
        rig_c, drv = boot(adc=None)
        rig_c.mpu.acc, rig_c.mpu.gyro = acc, gyro
        run = TickRunner(rig_c, drv)
        run.tick(NEUTRAL_US, armed=False)
        s = run.tick(NEUTRAL_US, armed=False)["sample"]
        view = _adafruit_mpu_view(BusioI2C(rig_c.bus))
        view._accel_scale = 1.0 / [16384, 8192, 4096, 2048][view._accel_range]
        mpu["adafruit_reads_c_config"] = {
            "accelerometer_range": view.accelerometer_range,
            "gyro_range": view.gyro_range,
            "filter_bandwidth": view.filter_bandwidth,
            "sample_rate_divisor": view.sample_rate_divisor,
            "clock_source": view.clock_source,
            "sleep": bool(view.sleep),
        }
        a_ada, g_ada = view.acceleration, view.gyro  # the data registers: the last sample
        rig_a = make_rig(adc=None)
        rig_a.mpu.acc, rig_a.mpu.gyro = acc, gyro
        with sleeping(rig_a.bus, *mods):
            ada = adafruit_mpu6050.MPU6050(BusioI2C(rig_a.bus))
            ada.accelerometer_range = adafruit_mpu6050.Range.RANGE_16_G
            ada.gyro_range = adafruit_mpu6050.GyroRange.RANGE_2000_DPS
            rig_a.bus.advance(0.01)
            a_own, g_own = ada.acceleration, ada.gyro
        mpu["cases"] += 1
        mpu["max_acc_diff_m_s2"] = max(
            mpu["max_acc_diff_m_s2"],
            *(abs(x - y) for x, y in zip(s.acc, a_ada, strict=True)),
            *(abs(x - y) for x, y in zip(a_own, a_ada, strict=True)),
        )
        mpu["max_gyro_diff_rad_s"] = max(
            mpu["max_gyro_diff_rad_s"],
            *(abs(x - y) for x, y in zip(s.gyro, g_ada, strict=True)),
            *(abs(x - y) for x, y in zip(g_own, g_ada, strict=True)),
        )
    # float32 arithmetic in C against Python's doubles: far below one LSB (4.8 mm/s^2,
    # 1.1 mrad/s at +-16 g / +-2000 deg/s)
    lsb_acc = STANDARD_GRAVITY / 2048
    lsb_gyro = math.radians(1 / 16.4)
    mpu["acc_lsb_m_s2"], mpu["gyro_lsb_rad_s"] = lsb_acc, lsb_gyro
    mpu["agree"] = (
        mpu["max_acc_diff_m_s2"] < 0.01 * lsb_acc
        and mpu["max_gyro_diff_rad_s"] < 0.01 * lsb_gyro
        and mpu["adafruit_reads_c_config"]
        == {
            "accelerometer_range": 3,
            "gyro_range": 3,
            "filter_bandwidth": 2,
            "sample_rate_divisor": 1,
            "clock_source": 1,
            "sleep": False,
        }
    )
    out["mpu6050"] = mpu

    # ADS1015 / ADS1115: the same inputs converted by both drivers
    ads: dict[str, Any] = {"cases": 0, "mismatches": 0, "config_words_equal": True}
    for part, cls, dr_sps, dr_field in (
        ("ADS1115", ads1115.ADS1115, 860, 7),
        ("ADS1015", ads1015.ADS1015, 3300, 6),
    ):
        for seed in seeds:
            rng = random.Random(200 + seed)
            volts = [rng.uniform(-0.2, 2.2) for _ in range(4)]
            rig_c, drv = boot(adc=part, dr=dr_field)
            rig_c.adc.volts = volts
            TickRunner(rig_c, drv).tick(NEUTRAL_US, armed=False)
            c_cfg = rig_c.adc.reg[1]
            rig_a = make_rig(adc=part)
            rig_a.adc.volts = volts
            with sleeping(rig_a.bus, *mods):
                ada = cls(BusioI2C(rig_a.bus), gain=2, data_rate=dr_sps)
                raw_ada = [AnalogIn(ada, k).value for k in range(4)]
            if (rig_a.adc.reg[1] & 0x7FFF) != (c_cfg & 0x7FFF):
                ads["config_words_equal"] = False
            for k in range(4):
                ads["cases"] += 1
                if raw_ada[k] != int(drv.adc.raw[k]) & 0xFFFF and raw_ada[k] != int(drv.adc.raw[k]):
                    ads["mismatches"] += 1
    ads["agree"] = ads["mismatches"] == 0 and ads["config_words_equal"]
    out["ads1x15"] = ads
    out["agree"] = pca["agree"] and mpu["agree"] and ads["agree"]
    return out


# ---- fault cases -------------------------------------------------------------------------------
def _state(rig: Rig, drv: dl.Drivers) -> dict[str, Any]:
    pulses = rig.pca.pulses_us()[: dl.N_SERVOS]
    return {
        "board_safe": drv.safe,
        "reason": drv.reason,
        "last_error": dl.ERR_NAMES.get(int(drv.board.last_error), str(drv.board.last_error)),
        "bad_ticks_total": int(drv.board.bad_ticks_total),
        "servo_outputs": "full-off" if not any(pulses) else "driven",
        "servo_pulse_us_max": round(max(pulses), 1),
        "pwm_ready": bool(drv.pwm.ready),
        "imu_ready": bool(drv.imu.ready),
        "pwm_faults": drv.pwm.faults.as_dict(),
        "imu_faults": drv.imu.faults.as_dict(),
        "adc_faults": drv.adc.faults.as_dict(),
    }


def _run_case(
    name: str,
    what: str,
    inject: Callable[[Rig, dl.Drivers], None],
    ticks_after: int = 30,
    then: Callable[[Rig, dl.Drivers, TickRunner, float], dict[str, Any]] | None = None,
    who_am_i: int | None = None,
) -> dict[str, Any]:
    """The case without and with the OE line wired; the record is the one without, plus
    what the OE line changed (`with_oe_line`)."""
    case: dict[str, Any] = {"fault": name, "injected": what}
    for oe in (False, True):
        rig, drv = boot(who_am_i=who_am_i, oe=oe)
        run = TickRunner(rig, drv)
        booted = _state(rig, drv)
        for _ in range(10):
            run.tick(NEUTRAL_US, armed=True)
        t_inject = rig.bus.t_s
        inject(rig, drv)
        recs, driven_while_safe = [], 0
        for _ in range(ticks_after):
            r = run.tick(NEUTRAL_US, armed=True)
            r["pulse_max_us"] = max(rig.pca.pulses_us()[: dl.N_SERVOS])
            driven_while_safe += int(r["safe"] and r["pulse_max_us"] > 0)
            recs.append(r)
        safe_at = next((i for i, r in enumerate(recs) if r["safe"]), None)
        rec: dict[str, Any] = {
            "state_at_boot": {k: booted[k] for k in ("board_safe", "reason", "last_error")},
            "ticks_after_injection": ticks_after,
            "valid_samples_after": sum(r["sample"].valid for r in recs),
            # 0: already safe when the fault was injected (a fault at boot)
            "safe_after_ticks": 0
            if booted["board_safe"]
            else None
            if safe_at is None
            else safe_at + 1,
            # ticks in the safe state whose servos the chip still drove (the bus could not
            # reach it to switch them off)
            "ticks_safe_but_servos_driven": driven_while_safe,
            "ended": _state(rig, drv),
        }
        if then is not None:
            rec.update(then(rig, drv, run, t_inject))
        if not oe:
            case.update(rec)
        else:
            case["with_oe_line"] = {
                k: rec[k] for k in ("safe_after_ticks", "ticks_safe_but_servos_driven")
            } | {"servo_outputs": rec["ended"]["servo_outputs"]}
    return case


def faults() -> list[dict[str, Any]]:
    cases = []
    cases.append(
        _run_case(
            "nack_storm",
            "every transfer NACKed for 40 ticks (bus.inject_nack on any address)",
            lambda rig, drv: rig.bus.inject_nack(duration_s=40 / DEFAULT_TICK_HZ),
            ticks_after=60,
        )
    )
    cases.append(
        _run_case(
            "stuck_bus_recoverable",
            "SDA held low by a slave; freed by the bus recovery (nine SCL pulses) the board calls",
            lambda rig, drv: rig.bus.inject_stuck(recoverable=True),
        )
    )
    cases.append(
        _run_case(
            "stuck_bus_hard",
            "SDA held low for good (recovery fails)",
            lambda rig, drv: rig.bus.inject_stuck(recoverable=False),
        )
    )
    cases.append(
        _run_case(
            "fifo_overflow",
            "the loop stalls 0.5 s (no tick reads the IMU): 250 frames into the 1024-byte FIFO",
            lambda rig, drv: rig.bus.advance(0.5),
        )
    )

    def reset_then(rig: Rig, drv: dl.Drivers, run: TickRunner, t0: float) -> dict[str, Any]:
        # channel writes to the reset chip before the board recovered it: none expected
        writes_after_reset = sum(
            1
            for x in rig.bus.log
            if x.t_s >= t0 and x.addr == PCA9685_ADDR and x.wr[:1] == bytes([LED0_ON_L])
        )
        run.tick(NEUTRAL_US, armed=False)
        rc = drv.recover()
        run.tick(NEUTRAL_US, armed=True)
        run.tick(NEUTRAL_US, armed=True)
        return {
            "channel_writes_after_reset": writes_after_reset,
            "recover_while_disarmed": dl.ERR_NAMES[rc],
            "after_recover": _state(rig, drv),
        }

    cases.append(
        _run_case(
            "pca9685_reset_mid_run",
            "the PCA9685 power-on resets (brown-out of its supply)",
            lambda rig, drv: rig.pca.power_on_reset(),
            ticks_after=10,
            then=reset_then,
        )
    )
    cases.append(
        _run_case(
            "wrong_who_am_i_at_boot",
            "the IMU answers WHO_AM_I 0x70 (an MPU-6500, not 0x68)",
            lambda rig, drv: None,
            ticks_after=10,
            who_am_i=0x70,
        )
    )
    cases.append(
        _run_case(
            "mpu6050_reset_mid_run",
            "the MPU-6050 power-on resets (asleep, FIFO off)",
            lambda rig, drv: rig.mpu.power_on_reset(),
            ticks_after=10,
        )
    )
    cases.append(
        _run_case(
            "adc_nack_storm",
            "the foot ADC (0x48) NACKs for 40 ticks",
            lambda rig, drv: rig.bus.inject_nack(
                addr=ADS1X15_ADDR, duration_s=40 / DEFAULT_TICK_HZ
            ),
            ticks_after=60,
        )
    )
    return cases


# ---- Cortex-M4F footprint ---------------------------------------------------------------------
CM4_BUILD = dl.firmware_lib.BUILD_ROOT / "bench-board-cm4"
_SIZES_C = """#include "ratdrv/ratdrv_board.h"
#include <stdint.h>
extern const uint32_t ratdrv_arm_sizes[7];
const uint32_t ratdrv_arm_sizes[7] = {sizeof(ratdrv_i2c_t), sizeof(ratdrv_pca9685_t),
    sizeof(ratdrv_mpu6050_t), sizeof(ratdrv_ads1x15_t), sizeof(ratdrv_gpio_feet_t),
    sizeof(ratdrv_board_t), sizeof(ratdrv_board_sample_t)};
"""
_STATE_NAMES = ("i2c", "pca9685", "mpu6050", "ads1x15", "gpio_feet", "board", "board_sample")


def cortex_m4() -> dict[str, Any] | None:
    """Flash and static RAM per driver object and the caller-owned state's sizes, built by
    the firmware's CMake with its Cortex-M4F toolchain file (MinSizeRel, the core's flags);
    None without arm-none-eabi-gcc."""
    import json
    import shlex
    import sys

    tools = {t: shutil.which(f"arm-none-eabi-{t}") for t in ("gcc", "size", "objcopy")}
    if any(v is None for v in tools.values()):
        return None
    fw = dl.firmware_lib.FIRMWARE_DIR
    subprocess.run(
        [
            "cmake",
            "-S",
            str(fw),
            "-B",
            str(CM4_BUILD),
            "--toolchain",
            str(fw / "cmake" / "arm-none-eabi.cmake"),
            "-DCMAKE_BUILD_TYPE=MinSizeRel",
            "-DRATFW_BUILD_TESTS=OFF",
            "-DRATFW_BUILD_HOST=OFF",
            "-DRATFW_BUILD_TOOLS=OFF",
            f"-DPython3_EXECUTABLE={sys.executable}",
        ],
        check=True,
        capture_output=True,
    )
    subprocess.run(
        ["cmake", "--build", str(CM4_BUILD), "--target", "ratdrv"], check=True, capture_output=True
    )
    out: dict[str, Any] = {"objects": {}}
    for obj in sorted((CM4_BUILD / "drivers").rglob("ratdrv_*.c.obj")):
        cols = (
            subprocess.run([tools["size"], str(obj)], check=True, capture_output=True, text=True)
            .stdout.splitlines()[1]
            .split()
        )
        text, data, bss = (int(c) for c in cols[:3])
        name = obj.name.removesuffix(".c.obj")
        out["objects"][name] = {"flash_bytes": text + data, "static_ram_bytes": data + bss}
    # the state sizes: sizes.c compiled with the very command CMake uses for the drivers
    commands = json.loads((CM4_BUILD / "compile_commands.json").read_text())
    (entry,) = [c for c in commands if c["file"].endswith("drivers/src/ratdrv_i2c.c")]
    argv = shlex.split(entry["command"])
    out["flags"] = " ".join(
        dict.fromkeys(a for a in argv[1:] if a.startswith(("-m", "-O", "-std", "-f", "-W")))
    )
    with tempfile.TemporaryDirectory() as tmp:
        src, obj, blob = (Path(tmp) / n for n in ("sizes.c", "sizes.o", "sizes.bin"))
        src.write_text(_SIZES_C)
        cmd, skip = [], False
        for a in argv:
            if skip:
                skip = False
                continue
            if a in ("-o", "-c", "-MF", "-MT"):
                skip = True
                continue
            if a.endswith("ratdrv_i2c.c") or a.startswith("-MD"):
                continue
            cmd.append(a)
        subprocess.run(
            [*cmd, "-c", str(src), "-o", str(obj)],
            check=True,
            capture_output=True,
            cwd=entry["directory"],
        )
        subprocess.run(
            [
                tools["objcopy"],
                "-O",
                "binary",
                "-j",
                ".rodata.ratdrv_arm_sizes",
                str(obj),
                str(blob),
            ],
            check=True,
            capture_output=True,
        )
        raw = blob.read_bytes()
    out["state_bytes"] = {
        n: int.from_bytes(raw[4 * i : 4 * i + 4], "little") for i, n in enumerate(_STATE_NAMES)
    }
    out["flash_bytes_total"] = sum(o["flash_bytes"] for o in out["objects"].values())
    out["static_ram_bytes_total"] = sum(o["static_ram_bytes"] for o in out["objects"].values())
    st = out["state_bytes"]
    # one board: the bus handle, the three drivers on it and the board
    out["caller_ram_bytes_board_with_adc"] = sum(
        st[k] for k in ("i2c", "pca9685", "mpu6050", "ads1x15", "board")
    )
    return out


# ---- the ports with the drivers: Cortex-M4F image, Linux port jitter, deploys ---------------
def cortex_m4_images() -> dict[str, Any] | None:
    """ports/cortex-m's image with the drivers behind its board hooks (ratfw_cm4_drivers.elf)
    beside the one without (ratfw_cm4.elf), the same build (MinSizeRel, both links)."""
    import sys

    size = shutil.which("arm-none-eabi-size")
    if size is None:
        return None
    fw = dl.firmware_lib.FIRMWARE_DIR
    build = dl.firmware_lib.BUILD_ROOT / "bench-board-cm4-images"
    subprocess.run(
        [
            "cmake",
            "-S",
            str(fw),
            "-B",
            str(build),
            "--toolchain",
            str(fw / "cmake" / "arm-none-eabi.cmake"),
            "-DCMAKE_BUILD_TYPE=MinSizeRel",
            "-DRATFW_BUILD_TESTS=OFF",
            "-DRATFW_BUILD_HOST=OFF",
            "-DRATFW_BUILD_TOOLS=OFF",
            "-DRATFW_BUILD_CORTEX_M=ON",
            f"-DPython3_EXECUTABLE={sys.executable}",
        ],
        check=True,
        capture_output=True,
    )
    subprocess.run(
        ["cmake", "--build", str(build), "--target", "ratfw_cm4", "ratfw_cm4_drivers"],
        check=True,
        capture_output=True,
    )
    out: dict[str, Any] = {}
    for name in ("ratfw_cm4", "ratfw_cm4_drivers"):
        elf = build / "ports" / "cortex-m" / f"{name}.elf"
        cols = (
            subprocess.run([size, str(elf)], check=True, capture_output=True, text=True)
            .stdout.splitlines()[1]
            .split()
        )
        text, data, bss = (int(c) for c in cols[:3])
        out[name] = {"flash_bytes": text + data, "static_ram_bytes": data + bss}
    out["drivers_flash_bytes"] = (
        out["ratfw_cm4_drivers"]["flash_bytes"] - out["ratfw_cm4"]["flash_bytes"]
    )
    out["drivers_static_ram_bytes"] = (
        out["ratfw_cm4_drivers"]["static_ram_bytes"] - out["ratfw_cm4"]["static_ram_bytes"]
    )
    return out


def cortex_m4_instructions(command: str = "python -m rat_hil.bench.board") -> dict[str, Any] | None:
    """The drivers' instructions per tick on the Cortex-M4F (rat_hil.bench.drivers_cm4);
    None without qemu-system-arm / arm-none-eabi-gcc."""
    from datetime import UTC, datetime

    from rat_hil.bench import drivers_cm4

    rec = drivers_cm4.measure()
    if rec is None:
        return None
    return {"command": command, "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"), **rec}


def _stats(values: Sequence[float]) -> dict[str, float]:
    import numpy as np

    a = np.asarray(values, float)
    return {
        "n": int(a.size),
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
    }


def linux_jitter(board: str = "linux-native", seconds: float = 30.0) -> dict[str, Any] | None:
    """ratfw-linux's frames against the device models (rat_hil.sim.hitl_linux, disarmed: every
    frame runs the drivers' full I/O over the socket and a twin tick): how late each timerfd
    wake-up is after its slot, and the frame's work, in microseconds."""
    from rat_hil.sim.hitl_linux import LinuxHitl, LinuxHitlUnavailable, check_tools
    from rat_hil.sim.sitl import SitlOptions

    try:
        check_tools(board)
    except LinuxHitlUnavailable:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "jitter.txt"
        h = LinuxHitl(SitlOptions(realtime=True), board=board, jitter_log=str(log))
        try:
            h.open_pty()
            h.run(duration_s=seconds)
        finally:
            h.close()
        rows = [
            tuple(int(v) for v in line.split())
            for line in log.read_text().splitlines()
            if line.strip()
        ]
    rows = [r for r in rows if len(r) == 2][30:]  # the first half second: start-up
    late = _stats([r[0] / 1e3 for r in rows])
    work = _stats([r[1] / 1e3 for r in rows])
    return {
        "board": board,
        "seconds": seconds,
        "frames": len(rows),
        "sched": "SCHED_OTHER",
        "wake_late_us": late,
        "frame_work_us": work,
        "real_figure": board == "linux-native",
    }


def deploys(clusters: int = 100, seed: int = 3) -> list[dict[str, Any]]:
    """A `clusters`-cluster `rat-hil deploy` of the deployable plane policy through `sitl
    --devices` and `hitl --board linux-aarch64`, with what the pulse trace shows."""
    import json
    import sys

    from rat_hil.sim.hitl_linux import LinuxHitlUnavailable, check_tools
    from rat_hil.sim.sitl import SitlProcess
    from rat_hil.sim.sitl_devices import full_off_outside_arm, read_pulse_trace

    policy = Path(__file__).resolve().parents[1] / "policies" / "randomized" / "plane.onnx"
    runs: list[tuple[str, str, tuple[str, ...]]] = [("sitl --devices", "sitl", ("--devices",))]
    try:
        check_tools("linux-aarch64")
        runs.append(("hitl --board linux-aarch64", "hitl", ("--board", "linux-aarch64")))
    except LinuxHitlUnavailable:
        pass
    out = []
    for name, verb, extra in runs:

        class Proc(SitlProcess):
            pass

        Proc.verb = verb
        with tempfile.TemporaryDirectory() as tmp:
            trace = Path(tmp) / "pulses.jsonl"
            with Proc(
                "plane",
                *extra,
                "--pulse-trace",
                str(trace),
                "--seed",
                str(seed),
                start_timeout_s=240,
            ) as proc:
                r = subprocess.run(
                    [
                        sys.executable,
                        "-m",
                        "rat_hil.cli.main",
                        "deploy",
                        str(policy),
                        "--port",
                        proc.path,
                        "--clusters",
                        str(clusters),
                        "--json",
                    ],
                    capture_output=True,
                    text=True,
                    timeout=300,
                )
            rep = json.loads(r.stdout)
            shown = full_off_outside_arm(read_pulse_trace(str(trace)))
        out.append(
            {
                "run": name,
                "command": f"rat-hil {verb} {' '.join(extra)} --seed {seed} "
                f"--pulse-trace PATH; rat-hil deploy rat_hil/policies/randomized/plane.onnx "
                f"--port PTY --clusters {clusters}",
                "exit_code": rep["exit_code"],
                "termination": rep["termination"],
                "clusters": rep["clusters"],
                "forward_distance_m": rep["forward_distance_m"],
                "late_clusters": rep["timing"]["late_clusters"],
                "pulse_trace": shown,
            }
        )
    return out


# ---- report ----------------------------------------------------------------------------------
def _traffic_summary(rows: list[dict[str, Any]]) -> list[str]:
    at400 = [r for r in rows if r["i2c_khz"] == 400]
    at100 = [r for r in rows if r["i2c_khz"] == 100]
    late100 = sorted(r["feet"] for r in at100 if r["late_ticks"])
    fit100 = [100 * r["i2c_bus_share_of_tick_max"] for r in at100 if not r["late_ticks"]]
    bus400 = max(r["i2c_bus_ms_per_tick_max"] for r in at400)
    text = (
        f"At 400 kHz every set-up fits: at most {bus400:.1f}"
        f" ms of bus time ({100 * max(r['i2c_bus_share_of_tick_max'] for r in at400):.0f} % of the"
        f" tick), at most {max(r['i2c_tick_busy_ms_max'] for r in at400):.1f} ms with the"
        " single-shot ADC's conversion waits (other work can run during those)."
    )
    if late100:
        text += (
            f" At 100 kHz {', '.join(late100)} do not fit (every tick late, the FIFO backlog grows)"
        )
    if fit100:
        text += f" and the others take {min(fit100):.0f}-{max(fit100):.0f} % of the tick"
    text += ": the bus runs at 400 kHz (the MPU-6050's maximum; docs/hardware.md)."
    dev = at400[0]["i2c_bytes_per_tick_by_device"]
    text += (
        " The estimate in shared/twin-facts.md was 34 bytes for the servo burst and 96 bytes"
        f" plus the count for eight FIFO frames; counted here: {dev['pca9685']:.0f} for the"
        " PCA9685 (the 34-byte burst and the 4-byte MODE1 check) and"
        f" {dev['mpu6050']:.0f} for the MPU-6050 (8.3 frames of 12 bytes at 500 Hz, the"
        " FIFO read's 3 bytes of addressing, INT_STATUS 4, FIFO_COUNT 5)."
    )
    return textwrap.wrap(text, 92)


def markdown(data: dict[str, Any]) -> str:
    lines = [
        "# The board's drivers: I2C traffic per tick, agreement with Adafruit's drivers, faults",
        "",
        "The C drivers of firmware/drivers (PCA9685, MPU-6050, ADS1015/ADS1115 or GPIO feet,",
        "the board) run through ctypes against the register models of rat_hil/devices on the",
        "simulated I2C bus, armed, 8 servos at 1500 us, MPU-6050 at 500 Hz (DLPF 94 Hz,",
        "SMPLRT_DIV 1), FIFO with accel + gyro (12-byte frames). Bytes are on the wire",
        "(address bytes included); bus time counts 9 SCL periods per byte and 1 per START,",
        'repeated START and STOP; "busy" is the tick\'s whole I2C work from the first',
        f"transfer to the last, the ADC's conversion waits included. One tick is {TICK_MS:.1f} ms.",
        "",
        "## I2C per tick",
        "",
        "| feet | kHz | bytes/tick mean (max) | PCA9685 / MPU-6050 / ADC bytes |"
        " bus ms mean (max) | busy ms max | share of tick (bus, max) | late ticks |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in data["traffic"]:
        d = r["i2c_bytes_per_tick_by_device"]
        lines.append(
            f"| {r['feet']} | {r['i2c_khz']:.0f} | {r['i2c_bytes_per_tick_mean']:.1f} "
            f"({r['i2c_bytes_per_tick_max']}) | {d.get('pca9685', 0):.0f} / "
            f"{d.get('mpu6050', 0):.1f} / {d.get('ads1x15', 0):.0f} | "
            f"{r['i2c_bus_ms_per_tick_mean']:.2f} ({r['i2c_bus_ms_per_tick_max']:.2f}) | "
            f"{r['i2c_tick_busy_ms_max']:.2f} | {100 * r['i2c_bus_share_of_tick_max']:.0f} % | "
            f"{r['late_ticks']} |"
        )
    lines += [
        "",
        '"late ticks": ticks whose start the previous tick\'s I2C work had already passed',
        "(the drivers run back to back here; a real loop would drop or delay frames).",
        "",
        *_traffic_summary(data["traffic"]),
        "",
        "## Agreement with Adafruit's CircuitPython drivers (`reference`)",
        "",
    ]
    ref = data["reference"]
    if ref is None:
        lines.append("Not run: Adafruit's libraries are not installed (the [test] extra).")
    else:
        p, m, a = ref["pca9685"], ref["mpu6050"], ref["ads1x15"]
        lines += [
            f"Libraries: {', '.join(f'{k} {v}' for k, v in ref['library_versions'].items())};"
            f" seeds {ref['seeds']}. Agree: **{ref['agree']}**.",
            "",
            f"- PCA9685: Adafruit's `frequency = 60` writes prescale {p['adafruit_prescale']}, "
            f"the C driver {p['c_prescale']}; Adafruit reads back "
            f"{p['c_frequency_readback_hz']:.3f} Hz from the C driver's chip. "
            f"{p['cases']} random pulses written by the C driver read by Adafruit's "
            f"`duty_cycle` as the same counts, and written by Adafruit as the same pulse: "
            f"{p['mismatches']} mismatches.",
            f"- MPU-6050: Adafruit reads the C driver's configuration as "
            f"{m['adafruit_reads_c_config']}; over {m['cases']} random constant inputs the C "
            f"driver's FIFO mean, Adafruit's read of the data registers and Adafruit's own "
            f"set-up differ by at most {m['max_acc_diff_m_s2']:.2e} m/s^2 and "
            f"{m['max_gyro_diff_rad_s']:.2e} rad/s (one LSB: {m['acc_lsb_m_s2']:.4f} m/s^2, "
            f"{m['gyro_lsb_rad_s']:.5f} rad/s).",
            f"- ADS1115 / ADS1015 (+-2.048 V, 860 / 3300 SPS): {a['cases']} conversions of "
            f"random inputs by Adafruit's `AnalogIn.value` and the C driver: {a['mismatches']} "
            f"mismatches; the config words equal: {a['config_words_equal']}.",
        ]
    lines += [
        "",
        "## Fault cases (`faults`)",
        "",
        "Each injected into a running, armed board (10 ticks in), max_bad_ticks 15.",
        "",
        "| fault | injected | valid samples after | safe after (ticks) | ticks safe, servos"
        " still driven (with the OE line) | ended: safe, reason, last error |"
        " servo outputs at the end (with the OE line) |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in data["faults"]:
        e, w = c["ended"], c["with_oe_line"]
        lines.append(
            f"| {c['fault']} | {c['injected']} | {c['valid_samples_after']} / "
            f"{c['ticks_after_injection']} | {c['safe_after_ticks']} | "
            f"{c['ticks_safe_but_servos_driven']} ({w['ticks_safe_but_servos_driven']})"
            f" | {e['board_safe']}, "
            f"{e['reason']}, {e['last_error']} | {e['servo_outputs']} "
            f"({w['servo_outputs']}) |"
        )
    lines += [
        "",
        "While the bus is dead (a NACK storm, SDA stuck for good) the board reaches its safe",
        'state but cannot tell the PCA9685 so: the chip keeps the last pulses ("ticks safe,',
        'servos still driven") until a transfer gets through, which then switches every',
        "channel full-off. Only a line outside the bus stops them at once: the PCA9685's OE",
        "pin on a GPIO with a pull-up, which the board drives (`ratdrv_board_cfg_t.output_enable`:",
        "off until the first good write after ARM, off in the safe state and when disarmed);",
        "the figures in brackets are the same cases with that line wired (docs/hardware.md).",
    ]
    if data.get("cortex_m4"):
        cm = data["cortex_m4"]
        lines += [
            "",
            "## Cortex-M4F (arm-none-eabi-gcc -Os)",
            "",
            f"Flash {cm['flash_bytes_total']} bytes for all drivers, static RAM "
            f"{cm['static_ram_bytes_total']} bytes (every state is the caller's); one board "
            f"with the ADC needs {cm['caller_ram_bytes_board_with_adc']} bytes of caller RAM "
            f"({', '.join(f'{k} {v}' for k, v in cm['state_bytes'].items())}).",
            "",
            "| object | flash bytes |",
            "|---|---|",
            *(f"| {k} | {v['flash_bytes']} |" for k, v in cm["objects"].items()),
        ]
    lines += _ports_markdown(data)
    return "\n".join(lines)


def _instructions_markdown(ins: dict[str, Any] | None) -> list[str]:
    if not ins:
        return []
    cc, cal = ins["counter_check"], ins["calibration"]

    def s(st: dict[str, float]) -> str:
        return f"{st['mean']:.0f} ({st['p50']:.0f}, {st['min']:.0f}, {st['max']:.0f})"

    lines = [
        "",
        "## Instructions per tick on the Cortex-M4F (`cortex_m4_instructions`)",
        "",
        f"`{ins['command']}` ({ins['date']}): {ins['image']['target']} "
        "(ports/qemu-netduinoplus2/drivers_bench.c, arm-none-eabi-gcc -Os with the firmware's "
        "flags and -Werror) links the real drivers and the board layer (ports/board/ratboard.c) "
        "on an I2C ops table whose leaf is the fake chips of the drivers' unit tests "
        "(firmware/drivers/tests/fake_chips.c), and runs on QEMU's netduinoplus2 with "
        "`-icount shift=0`: TIM2 at 1 GHz counts instructions, as in the HITL "
        "(docs/results/hitl.md). Per tick, armed, 8 servos at 1500 us: ratboard_output (the "
        "PCA9685's MODE1 check and its burst) and ratboard_input (the MPU-6050's INT_STATUS, "
        "FIFO_COUNT, FIFO read of 8-9 frames at 500 Hz and their mean; the feet), "
        f"{ins['setups'][0]['ticks']} ticks per set-up after 5 of warm-up.",
        "",
        "The fake is not counted: TIM2 is also read around every call of a leaf behind the ops "
        "(I2C transfer, delay, GPIO read), and those windows plus the timing wrapper's own "
        "bookkeeping per call (measured against a leaf that returns at once: "
        + ", ".join(f"{k} {v['wrapper_bookkeeping']}" for k, v in cal.items())
        + ' instructions) are subtracted. "drivers" is therefore the tick with a bus leaf '
        "that costs nothing but its return. Checks: a loop of exactly "
        f"{cc['loop_instructions']} instructions measures {cc['measured']}; each set-up runs "
        "a second time with the fake as the bare leaf (no wrapper), and every tick of that "
        "run measures the wrapped tick less exactly the calibrated bookkeeping ("
        + ", ".join(f"{x['bare_run_ticks_off_calibration']}" for x in ins["setups"])
        + " ticks off).",
        "",
        "| feet | drivers: instructions per tick, mean (p50, min, max) | PCA9685 (output) |"
        " IMU + feet (input) | the fake, subtracted | I2C transfers per tick |"
        " us at 168 MHz, 1.1-1.5 CPI | share of the tick (max, 1.5 CPI) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for x in ins["setups"]:
        d = x["drivers_instructions_per_tick"]
        us = d["mean"] / 168.0  # at 1 CPI
        lines.append(
            f"| {x['feet']} | {s(d)} | {x['output_instructions_per_tick']['mean']:.0f} | "
            f"{x['input_instructions_per_tick']['mean']:.0f} | "
            f"{x['fake_instructions_per_tick']['mean']:.0f} | {x['transfers_per_tick']:.0f} | "
            f"{1.1 * us:.0f}-{1.5 * us:.0f} | {100 * x['share_of_tick_at_1_5_cpi']:.2f} % |"
        )
    lines += [
        "",
        "Instructions, not cycles: a 168 MHz Cortex-M4 needs about 1.1-1.5 cycles per "
        "instruction plus flash wait states (QEMU has no cycle model). Left out: the I2C "
        "peripheral's own code, its waits and interrupts (the leaf: what the bus costs is "
        "its time on the wire, the i2c_*_ms fields above) and the ADC's conversion waits; the "
        "fake's conversions finish at once, so each single-shot channel is polled once (a "
        "real ADC can need another poll: the traffic's transfers_per_tick).",
    ]
    return lines


def _ports_markdown(data: dict[str, Any]) -> list[str]:
    lines: list[str] = []
    im = data.get("cortex_m4_images")
    if im:
        a, b = im["ratfw_cm4"], im["ratfw_cm4_drivers"]
        lines += [
            "",
            "## The Cortex-M port with the drivers behind its board hooks",
            "",
            f"ratfw_cm4_drivers.elf (ports/cortex-m/board_drivers.c over ports/board) "
            f"{b['flash_bytes']} bytes of flash and {b['static_ram_bytes']} of static RAM, "
            f"beside ratfw_cm4.elf's {a['flash_bytes']} / {a['static_ram_bytes']} (both host "
            f"links, MinSizeRel): the drivers and the board layer add "
            f"{im['drivers_flash_bytes']} bytes of flash and {im['drivers_static_ram_bytes']} "
            "of RAM (the board's state)."
            + (
                " Instructions per tick on the Cortex-M4F: the next section."
                if data.get("cortex_m4_instructions")
                else " Instructions per tick on the Cortex-M4F: not measured (needs "
                "qemu-system-arm and arm-none-eabi-gcc)."
            ),
        ]
    lines += _instructions_markdown(data.get("cortex_m4_instructions"))
    lines += ["", "## The Linux port's tick jitter (`linux_port`)", ""]
    for j in data.get("linux_port") or []:
        if j is None:
            continue
        w, k = j["wake_late_us"], j["frame_work_us"]
        what = (
            "measured natively (x86-64, this machine, 2 cores shared with other jobs, "
            "SCHED_OTHER: no --rt)"
            if j["real_figure"]
            else "under qemu-aarch64-static: NOT a real figure (user-mode emulation on a "
            "shared x86-64; it says nothing about a Pi)"
        )
        lines.append(
            f"- {j['board']}, {what}: {j['frames']} frames at 60 Hz, timerfd wake-up late by "
            f"p50 {w['p50']:.0f} us, p99 {w['p99']:.0f} us (max {w['max']:.0f}); the frame's "
            f"work (core, drivers over the socket to the models, the twin's tick on the other "
            f"side) p50 {k['p50']:.0f} us, p99 {k['p99']:.0f} us (max {k['max']:.0f})."
        )
    lines += [
        "",
        "## 100-cluster deploys of the deployable plane policy (`deploys`)",
        "",
        "| run | exit | clusters | forward m | late clusters | frames before ARM / after"
        " DISARM | full-off before ARM | full-off after DISARM | pulses while driven us |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for d in data.get("deploys") or []:
        t = d["pulse_trace"]
        lo, hi = t.get("pulse_us_range_while_driven") or (0, 0)
        lines.append(
            f"| {d['run']} | {d['exit_code']} | {d['clusters']} | "
            f"{d['forward_distance_m']:.3f} | {d['late_clusters']} | "
            f"{t.get('frames_before_arm')} / {t.get('frames_after_disarm')} | "
            f"{t.get('full_off_before_arm')} | {t.get('full_off_after_disarm')} | "
            f"{lo:.0f}-{hi:.0f} |"
        )
    lines += [
        "",
        "Commands in each row's `command` (board.json); the pulse trace is the PCA9685"
        " model's output per frame (`--pulse-trace`).",
        "",
    ]
    return lines


def update_section(key: str) -> Path:
    """Re-measure one section of docs/results/board.json and rewrite board.{json,md}; every
    other field, the record's command and date included, stays as the full run wrote it
    (the section carries its own command and date)."""
    import json

    from rat_hil.bench.common import RESULTS_DIR

    path = RESULTS_DIR / "board.json"
    record = json.loads(path.read_text())
    if key == "cortex_m4_instructions":
        record[key] = cortex_m4_instructions(f"python -m rat_hil.bench.board --only {key}")
    path.write_text(json.dumps(record, indent=2) + "\n")
    m = record["machine"]
    v = ", ".join(f"{k} {val}" for k, val in record["versions"].items())
    header = (
        f"Command: `{record['command']}`  \nDate: {record['date']}  \n"
        f"Machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, {m['platform']}  \n"
        f"Versions: {v}\n\n"
    )
    md = RESULTS_DIR / "board.md"
    md.write_text(header + markdown(record))
    return md


def main(argv: list[str] | None = None) -> None:
    from rat_hil.bench.common import write_result

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=240)
    ap.add_argument("--jitter-s", type=float, default=30.0, help="seconds of the jitter run")
    ap.add_argument(
        "--only",
        choices=["cortex_m4_instructions"],
        help="measure this section alone; the other fields of board.json are kept",
    )
    args = ap.parse_args(argv)
    if args.only:
        print(update_section(args.only))
        return
    try:
        ref: dict[str, Any] | None = reference()
    except ImportError:
        ref = None
    data = {
        "traffic": traffic(args.ticks),
        "reference": ref,
        "faults": faults(),
        "cortex_m4": cortex_m4(),
        "cortex_m4_images": cortex_m4_images(),
        "cortex_m4_instructions": cortex_m4_instructions(),
        "linux_port": [
            linux_jitter("linux-native", args.jitter_s),
            linux_jitter("linux-aarch64", min(args.jitter_s, 10.0)),
        ],
        "deploys": deploys(),
    }
    cmd = "python -m rat_hil.bench.board" + (f" --ticks {args.ticks}" if args.ticks != 240 else "")
    print(write_result("board", cmd, data, markdown(data)))


if __name__ == "__main__":
    main()
