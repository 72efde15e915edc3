"""A simulated I2C bus: combined transfers to register-level device models, a simulated
clock, byte counting and fault injection.

A transfer is what Linux's I2C_RDWR ioctl and the C drivers' ``xfer`` op do: an optional
write segment, an optional read segment after a repeated START, one STOP. Its bus time is
counted in SCL periods: 9 per byte (8 data bits and the acknowledge; one address byte per
segment), 1 per START or repeated START and 1 for the STOP, at ``speed_hz``. Waits
(``delay_us``) advance the same clock, and every device sees the clock before each transfer
(``advance``), so a FIFO fills and a conversion finishes in simulated time.

Faults: ``inject_nack`` (the next N transfers, to one address or any, are not
acknowledged: a NACK storm), ``inject_stuck`` (a slave holds SDA low: every transfer fails
until ``recover`` clocks it free, or for good with ``recoverable=False``),
``inject_timeout``. Device faults (a reset, a wrong WHO_AM_I) are the models' own.

Left out: arbitration with a second master, clock stretching (no device model stretches),
the bit-level waveform (rise times, the 0.6/1.3 us high/low times: the per-byte figure is
9 SCL periods), 10-bit addresses.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

#: SCL periods per byte: 8 data bits + the acknowledge bit
BITS_PER_BYTE = 9
#: SCL periods charged for each START / repeated START and for the STOP
BITS_PER_CONDITION = 1
#: what a master spends before it gives up on a stuck bus (an MCU's timeout; Linux's
#: i2c adapters wait longer), charged to the clock for each failed transfer
STUCK_TIMEOUT_S = 1e-3
#: the general-call address (the PCA9685's software reset)
GENERAL_CALL = 0x00


class I2CError(OSError):
    """A failed transfer (an OSError, as busio raises on real hardware)."""


class Nack(I2CError):
    """The address or a data byte was not acknowledged."""


class BusStuck(I2CError):
    """SDA (or SCL) is held low: no transfer can start."""


class BusTimeout(I2CError):
    """The transfer did not complete in time."""


class Device(Protocol):
    """A device model on the bus."""

    def write(self, data: bytes) -> None:
        """A write segment (typically the register pointer, then data)."""

    def read(self, n: int) -> bytes:
        """A read segment of n bytes."""

    def advance(self, t_s: float) -> None:
        """The bus clock is now t_s (before each transfer)."""


@dataclass
class Transfer:
    """One transfer as the bus saw it."""

    t_s: float
    addr: int
    wr: bytes
    n_rd: int
    rd: bytes = b""
    error: str | None = None

    @property
    def segments(self) -> int:
        return _segments(len(self.wr), self.n_rd)

    @property
    def wire_bytes(self) -> int:
        """Address bytes (one per segment) + data bytes."""
        return self.segments + len(self.wr) + self.n_rd


def _segments(n_wr: int, n_rd: int) -> int:
    # a write with no data (a probe, SMBus "quick write") still sends its address byte
    return (1 if n_wr or not n_rd else 0) + (1 if n_rd else 0)


def transfer_bits(n_wr: int, n_rd: int) -> int:
    """SCL periods of a transfer with n_wr bytes written and n_rd read: one address byte and
    one START (or repeated START) per segment, one STOP."""
    segments = _segments(n_wr, n_rd)
    return BITS_PER_BYTE * (segments + n_wr + n_rd) + BITS_PER_CONDITION * (segments + 1)


@dataclass
class _Storm:
    left: int | None  # transfers still to fail (None: any number)
    addr: int | None
    kind: type[I2CError]
    until_s: float | None = None  # bus time at which it ends (None: by count only)


@dataclass
class I2CBus:
    """The bus. ``devices`` maps 7-bit addresses to models; ``log`` keeps every transfer
    (``log_limit`` caps it; counters always count)."""

    speed_hz: float = 400_000.0
    devices: dict[int, Device] = field(default_factory=dict)
    t_s: float = 0.0
    log: list[Transfer] = field(default_factory=list)
    log_limit: int = 100_000
    n_xfers: int = 0
    n_bytes: int = 0
    n_failed: int = 0
    n_recoveries: int = 0
    stuck: bool = False
    stuck_recoverable: bool = True
    _storms: list[_Storm] = field(default_factory=list)
    #: called with each Transfer after it completed (tests, the bench's per-tick tally)
    on_transfer: Callable[[Transfer], None] | None = None

    def attach(self, addr: int, device: Device) -> Device:
        if not 0 < addr < 0x78:
            raise ValueError(f"not a 7-bit device address: {addr:#x}")
        self.devices[addr] = device
        device.advance(self.t_s)
        return device

    # ---- faults ------------------------------------------------------------------------------
    def inject_nack(
        self, count: int | None = None, addr: int | None = None, duration_s: float | None = None
    ) -> None:
        """The next `count` transfers (to `addr`, or any), or all of them for `duration_s`
        of bus time, are not acknowledged."""
        self._storms.append(_Storm(count, addr, Nack, self._until(duration_s)))

    def inject_timeout(
        self, count: int | None = None, addr: int | None = None, duration_s: float | None = None
    ) -> None:
        self._storms.append(_Storm(count, addr, BusTimeout, self._until(duration_s)))

    def _until(self, duration_s: float | None) -> float | None:
        return None if duration_s is None else self.t_s + duration_s

    def inject_stuck(self, recoverable: bool = True) -> None:
        """A slave holds SDA low; `recover` frees it only if recoverable."""
        self.stuck = True
        self.stuck_recoverable = recoverable

    def clear_faults(self) -> None:
        self._storms.clear()
        self.stuck = False

    def recover(self) -> bool:
        """Nine SCL pulses and a STOP: frees a slave that held SDA mid-byte."""
        self.n_recoveries += 1
        self.advance((BITS_PER_BYTE + BITS_PER_CONDITION) / self.speed_hz)
        if self.stuck and self.stuck_recoverable:
            self.stuck = False
        return not self.stuck

    # ---- time --------------------------------------------------------------------------------
    def advance(self, dt_s: float) -> None:
        self.t_s += dt_s
        for dev in self.devices.values():
            dev.advance(self.t_s)

    def delay_us(self, us: float) -> None:
        self.advance(us * 1e-6)

    # ---- transfers ---------------------------------------------------------------------------
    def _fault_for(self, addr: int) -> type[I2CError] | None:
        self._storms = [
            s
            for s in self._storms
            if (s.left is None or s.left > 0) and (s.until_s is None or self.t_s < s.until_s)
        ]
        for storm in self._storms:
            if storm.addr is None or storm.addr == addr:
                if storm.left is not None:
                    storm.left -= 1
                return storm.kind
        return None

    def transfer(self, addr: int, wr: bytes = b"", n_rd: int = 0) -> bytes:
        """Write `wr`, then read `n_rd` bytes (repeated START), one STOP; with neither, only the
        address is sent (a probe: acknowledged or not). Raises I2CError."""
        wr = bytes(wr)
        rec = Transfer(self.t_s, addr, wr, n_rd)
        self.n_xfers += 1
        try:
            if self.stuck:
                self.advance(STUCK_TIMEOUT_S)
                raise BusStuck("SDA held low")
            kind = self._fault_for(addr)
            device = self.devices.get(addr)
            if kind is Nack or (device is None and addr != GENERAL_CALL):
                # the address byte is not acknowledged: the master stops at once
                self.n_bytes += 1
                self.advance((BITS_PER_BYTE + 2 * BITS_PER_CONDITION) / self.speed_hz)
                raise Nack(f"no acknowledge from {addr:#04x}")
            if kind is BusTimeout:
                self.advance(STUCK_TIMEOUT_S)
                raise BusTimeout(f"transfer to {addr:#04x} timed out")
            self.n_bytes += rec.wire_bytes
            self.advance(transfer_bits(len(wr), n_rd) / self.speed_hz)
            if addr == GENERAL_CALL:
                for dev in self.devices.values():
                    handler = getattr(dev, "general_call", None)
                    if handler is not None and wr:
                        handler(wr)
                return b""
            assert device is not None
            if wr:
                device.write(wr)
            rec.rd = device.read(n_rd) if n_rd else b""
            return rec.rd
        except I2CError as e:
            self.n_failed += 1
            rec.error = type(e).__name__
            raise
        finally:
            if len(self.log) < self.log_limit:
                self.log.append(rec)
            if self.on_transfer is not None:
                self.on_transfer(rec)

    def write(self, addr: int, data: bytes) -> None:
        self.transfer(addr, data, 0)

    def read(self, addr: int, n: int) -> bytes:
        return self.transfer(addr, b"", n)

    def write_then_read(self, addr: int, data: bytes, n: int) -> bytes:
        return self.transfer(addr, data, n)

    def scan(self) -> list[int]:
        return sorted(self.devices)
