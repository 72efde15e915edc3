"""Agreement with Adafruit's CircuitPython drivers (`reference`): the PCA9685, MPU6050 and
ADS1x15 drivers (the [test] extra) through a busio.I2C adapter set and read the same
registers as the C drivers on the same models."""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from typing import Any

from rat_hil.bench.board.rig import NEUTRAL_US, TickRunner, boot
from rat_hil.core.config import DEFAULT_TICK_HZ
from rat_hil.devices import driver_lib as dl
from rat_hil.devices.mpu6050 import STANDARD_GRAVITY
from rat_hil.devices.rig import MPU6050_ADDR, PCA9685_ADDR, make_rig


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
