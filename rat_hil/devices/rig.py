"""The robot's board as models on one bus: PCA9685 at 0x40, MPU-6050 at 0x68, ADS1x15 at
0x48 (docs/hardware.md), the addresses the C drivers default to."""

from __future__ import annotations

from dataclasses import dataclass

from rat_hil.devices.ads1x15 import ADS1x15
from rat_hil.devices.bus import I2CBus
from rat_hil.devices.mpu6050 import MPU6050
from rat_hil.devices.pca9685 import PCA9685

PCA9685_ADDR, MPU6050_ADDR, ADS1X15_ADDR = 0x40, 0x68, 0x48


@dataclass
class Rig:
    bus: I2CBus
    pca: PCA9685
    mpu: MPU6050
    adc: ADS1x15 | None


def make_rig(speed_hz: float = 400_000.0, adc: str | None = "ADS1115") -> Rig:
    bus = I2CBus(speed_hz=speed_hz)
    pca = PCA9685()
    mpu = MPU6050()
    bus.attach(PCA9685_ADDR, pca)
    bus.attach(MPU6050_ADDR, mpu)
    ads = None
    if adc is not None:
        ads = ADS1x15(part=adc)
        bus.attach(ADS1X15_ADDR, ads)
    return Rig(bus, pca, mpu, ads)
