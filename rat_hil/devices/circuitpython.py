"""busio.I2C's interface onto a simulated bus, so that CircuitPython drivers (Adafruit's
PCA9685, MPU6050 and ADS1x15 libraries) run against the device models without hardware.

adafruit_bus_device.I2CDevice uses exactly these methods of the ``busio.I2C`` it is given:
``try_lock``/``unlock``, ``writeto(addr, buf, start=, end=)`` (its probe writes b""),
``readfrom_into(addr, buf, start=, end=)`` and ``writeto_then_readfrom(addr, out, in,
out_start=, out_end=, in_start=, in_end=)``; ``scan`` is busio's too. A failed transfer
raises OSError, as busio does on a NACK. ``sleeping`` patches the drivers' ``time.sleep``
so that their waits advance the bus's simulated clock instead of the wall clock.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from types import ModuleType
from typing import Any

from rat_hil.devices.bus import I2CBus


class BusioI2C:
    def __init__(self, bus: I2CBus) -> None:
        self.bus = bus
        self._locked = False

    def try_lock(self) -> bool:
        if self._locked:
            return False
        self._locked = True
        return True

    def unlock(self) -> None:
        self._locked = False

    def scan(self) -> list[int]:
        return self.bus.scan()

    def writeto(self, address: int, buffer: Any, *, start: int = 0, end: int | None = None) -> None:
        # an empty buffer is I2CDevice's probe: the address alone
        self.bus.transfer(address, bytes(buffer[start:end]), 0)

    def readfrom_into(
        self, address: int, buffer: Any, *, start: int = 0, end: int | None = None
    ) -> None:
        end = len(buffer) if end is None else end
        buffer[start:end] = self.bus.transfer(address, b"", end - start)

    def writeto_then_readfrom(
        self,
        address: int,
        buffer_out: Any,
        buffer_in: Any,
        *,
        out_start: int = 0,
        out_end: int | None = None,
        in_start: int = 0,
        in_end: int | None = None,
    ) -> None:
        out_end = len(buffer_out) if out_end is None else out_end
        in_end = len(buffer_in) if in_end is None else in_end
        data = bytes(buffer_out[out_start:out_end])
        buffer_in[in_start:in_end] = self.bus.transfer(address, data, in_end - in_start)

    def deinit(self) -> None:
        pass


@contextlib.contextmanager
def sleeping(bus: I2CBus, *modules: ModuleType) -> Iterator[None]:
    """While inside, `time.sleep` as the given driver modules see it advances bus.t_s."""

    def sim_sleep(s: float) -> None:
        bus.advance(max(0.0, float(s)))

    fake_time = ModuleType("time")
    fake_time.__dict__.update(time.__dict__)
    fake_time.sleep = sim_sleep  # type: ignore[attr-defined]
    saved: list[tuple[ModuleType, str, Any]] = []
    for m in modules:
        for name in ("time", "sleep"):
            if name in m.__dict__:
                saved.append((m, name, m.__dict__[name]))
                setattr(m, name, fake_time if name == "time" else sim_sleep)
    try:
        yield
    finally:
        for m, name, value in saved:
            setattr(m, name, value)
