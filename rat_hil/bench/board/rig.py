"""The bench board: the register models on the simulated bus with the C drivers booted on it
(rat_hil.devices.driver_lib), and ticks run on the bus's clock with each tick's transfers
tallied. Every section of the board benchmark starts here."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from rat_hil.core.config import DEFAULT_TICK_HZ
from rat_hil.devices import driver_lib as dl
from rat_hil.devices.bus import Transfer, transfer_bits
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
