"""MPU-6050 accelerometer and gyro, register level (InvenSense RM-MPU-6000A rev 4.2, PS rev 3.4).

What it models: the register file with its power-up values (PWR_MGMT_1 0x40: asleep;
WHO_AM_I 0x68, settable as ``who_am_i`` for the wrong-part fault); register auto-increment
on burst reads and writes, except FIFO_R_W, which pops the FIFO on every byte; DEVICE_RESET
(every register back to its power-up value, the bit reads 0 when done) and a power-on reset
(``power_on_reset``); SLEEP (no samples); the sample rate, gyro output rate (8 kHz with
DLPF_CFG 0 or 7, 1 kHz otherwise) / (1 + SMPLRT_DIV); the full-scale ranges (AFS_SEL: 16384
>> AFS_SEL LSB/g, FS_SEL: 131 / 65.5 / 32.8 / 16.4 LSB per deg/s) with int16 saturation;
the data registers 0x3B-0x48 (big-endian; temperature raw = (T - 36.53) * 340); the FIFO:
1024 bytes, filled at the sample rate with the enabled sensors in register order (accel,
temperature, gyro x/y/z) when USER_CTRL FIFO_EN is set, FIFO_COUNTH/L, FIFO_RESET (clears
it, self-clearing), and overflow as the register map says: the oldest bytes are lost (so
frame boundaries slip when 1024 is not a multiple of the frame) and INT_STATUS FIFO_OFLOW_INT
is set; INT_STATUS cleared by reading it (DATA_RDY_INT set on each sample); an empty FIFO
read returns the last byte read.

The samples come from ``source(t_s) -> (acc m/s^2, gyro rad/s)`` (the twin's IMU at the
sample instant, sensor axes) or the constant ``acc`` / ``gyro``.

Left out: the digital low-pass filter's response (DLPF_CFG only sets the rate: samples are
the source's values at the sample instants, so the twin's own filtering and noise apply),
noise, offsets and scale errors (the twin's IMU model adds them), self-test, cycle and
low-power modes, the auxiliary I2C master and slaves 0-4 (and their FIFO bytes), the
interrupt pin and its configuration, the DMP, SIGNAL_PATH_RESET (accepted, no effect),
the accelerometer's 1 kHz limit with the DLPF off (each sample reads the source anew), the
clock source's accuracy (CLKSEL only stored).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence

SMPLRT_DIV, CONFIG, GYRO_CONFIG, ACCEL_CONFIG, FIFO_EN = 0x19, 0x1A, 0x1B, 0x1C, 0x23
INT_STATUS, ACCEL_XOUT_H, USER_CTRL, PWR_MGMT_1 = 0x3A, 0x3B, 0x6A, 0x6B
FIFO_COUNTH, FIFO_COUNTL, FIFO_R_W, WHO_AM_I = 0x72, 0x73, 0x74, 0x75
DEVICE_RESET, SLEEP_BIT = 0x80, 0x40
USER_FIFO_EN, USER_FIFO_RESET = 0x40, 0x04
INT_FIFO_OFLOW, INT_DATA_RDY = 0x10, 0x01
FIFO_TEMP, FIFO_XG, FIFO_YG, FIFO_ZG, FIFO_ACCEL = 0x80, 0x40, 0x20, 0x10, 0x08
FIFO_BYTES = 1024
WHO_AM_I_VALUE = 0x68
STANDARD_GRAVITY = 9.80665
GYRO_LSB_PER_DPS = (131.0, 65.5, 32.8, 16.4)
#: more samples than the FIFO can hold in one advance: only the last ones can matter
_MAX_CATCH_UP = FIFO_BYTES // 2 + 2

Vec = Sequence[float]


def _i16(x: float) -> int:
    return max(-32768, min(32767, round(x)))


class MPU6050:
    def __init__(
        self,
        source: Callable[[float], tuple[Vec, Vec]] | None = None,
        temperature_c: float = 25.0,
    ) -> None:
        self.source = source
        self.acc: Vec = (0.0, 0.0, STANDARD_GRAVITY)
        self.gyro: Vec = (0.0, 0.0, 0.0)
        self.temperature_c = temperature_c
        self.who_am_i = WHO_AM_I_VALUE
        self.t_s = 0.0
        self.samples = 0
        self.overflows = 0
        self.power_on_reset()

    def power_on_reset(self) -> None:
        self.reg = bytearray(128)
        self.reg[PWR_MGMT_1] = SLEEP_BIT
        self.fifo: deque[int] = deque()
        self.ptr = 0
        self.last_fifo_byte = 0
        self.next_sample_t: float | None = None

    # ---- configuration as the registers give it -------------------------------------------
    @property
    def asleep(self) -> bool:
        return bool(self.reg[PWR_MGMT_1] & SLEEP_BIT)

    @property
    def rate_hz(self) -> float:
        dlpf = self.reg[CONFIG] & 7
        base = 8000.0 if dlpf in (0, 7) else 1000.0
        return base / (1 + self.reg[SMPLRT_DIV])

    @property
    def acc_lsb_per_g(self) -> float:
        return 16384.0 / (1 << ((self.reg[ACCEL_CONFIG] >> 3) & 3))

    @property
    def gyro_lsb_per_dps(self) -> float:
        return GYRO_LSB_PER_DPS[(self.reg[GYRO_CONFIG] >> 3) & 3]

    def raw(self, acc: Vec, gyro: Vec) -> tuple[list[int], int, list[int]]:
        """Register values of a sample: accel, temperature, gyro."""
        a = [_i16(v / STANDARD_GRAVITY * self.acc_lsb_per_g) for v in acc]
        g = [_i16(math.degrees(v) * self.gyro_lsb_per_dps) for v in gyro]
        return a, _i16((self.temperature_c - 36.53) * 340.0), g

    # ---- time --------------------------------------------------------------------------------
    def advance(self, t_s: float) -> None:
        if self.asleep:
            self.next_sample_t = None
        elif self.next_sample_t is None:
            self.next_sample_t = t_s + 1.0 / self.rate_hz
        else:
            period = 1.0 / self.rate_hz
            n = math.floor((t_s - self.next_sample_t) / period + 1e-9) + 1
            if n > _MAX_CATCH_UP:  # a long wait: skip to the samples that can still count
                self.next_sample_t += (n - _MAX_CATCH_UP) * period
                self.samples += n - _MAX_CATCH_UP
                self._overflow_if_filling(n - _MAX_CATCH_UP)
            while self.next_sample_t <= t_s + 1e-12:
                self._sample(self.next_sample_t)
                self.next_sample_t += period
        self.t_s = t_s

    def _overflow_if_filling(self, n: int) -> None:
        filling = self.reg[USER_CTRL] & USER_FIFO_EN and self._frame_len() and n > 0
        if filling and len(self.fifo) + n * self._frame_len() > FIFO_BYTES:
            self.reg[INT_STATUS] |= INT_FIFO_OFLOW
            self.overflows += 1

    def _frame_len(self) -> int:
        en = self.reg[FIFO_EN]
        return (
            (6 if en & FIFO_ACCEL else 0)
            + (2 if en & FIFO_TEMP else 0)
            + 2 * sum(bool(en & b) for b in (FIFO_XG, FIFO_YG, FIFO_ZG))
        )

    def _sample(self, t: float) -> None:
        acc, gyro = self.source(t) if self.source is not None else (self.acc, self.gyro)
        a, temp, g = self.raw(acc, gyro)
        self.samples += 1
        words = [*a, temp, *g]
        for i, w in enumerate(words):
            self.reg[ACCEL_XOUT_H + 2 * i] = (w >> 8) & 0xFF
            self.reg[ACCEL_XOUT_H + 2 * i + 1] = w & 0xFF
        self.reg[INT_STATUS] |= INT_DATA_RDY
        if not self.reg[USER_CTRL] & USER_FIFO_EN:
            return
        en = self.reg[FIFO_EN]
        frame: list[int] = []
        if en & FIFO_ACCEL:
            frame += a
        if en & FIFO_TEMP:
            frame.append(temp)
        for bit, w in zip((FIFO_XG, FIFO_YG, FIFO_ZG), g, strict=True):
            if en & bit:
                frame.append(w)
        for w in frame:
            for byte in ((w >> 8) & 0xFF, w & 0xFF):
                if len(self.fifo) >= FIFO_BYTES:
                    self.fifo.popleft()  # the oldest data is lost
                    if not self.reg[INT_STATUS] & INT_FIFO_OFLOW:
                        self.overflows += 1
                    self.reg[INT_STATUS] |= INT_FIFO_OFLOW
                self.fifo.append(byte)

    # ---- bus side -----------------------------------------------------------------------------
    def write(self, data: bytes) -> None:
        r = data[0] & 0x7F
        for v in data[1:]:
            self._store(r, v)
            if r != FIFO_R_W:
                r = (r + 1) & 0x7F
        self.ptr = r if len(data) > 1 else data[0] & 0x7F

    def _store(self, r: int, v: int) -> None:
        if r in (WHO_AM_I, INT_STATUS, FIFO_COUNTH, FIFO_COUNTL, FIFO_R_W) or (
            ACCEL_XOUT_H <= r <= 0x60
        ):
            return  # read-only (FIFO_R_W writes go nowhere the model keeps)
        if r == PWR_MGMT_1 and v & DEVICE_RESET:
            self.power_on_reset()
            return
        if r == USER_CTRL and v & USER_FIFO_RESET:
            self.fifo.clear()
            v &= ~USER_FIFO_RESET
        was_asleep = self.asleep
        self.reg[r] = v
        if r == PWR_MGMT_1 and was_asleep and not self.asleep:
            self.next_sample_t = self.t_s + 1.0 / self.rate_hz

    def read(self, n: int) -> bytes:
        out = bytearray()
        r = self.ptr
        for _ in range(n):
            out.append(self._load(r))
            if r != FIFO_R_W:
                r = (r + 1) & 0x7F
        self.ptr = r
        return bytes(out)

    def _load(self, r: int) -> int:
        if r == WHO_AM_I:
            return self.who_am_i
        if r == INT_STATUS:
            v = self.reg[INT_STATUS]
            self.reg[INT_STATUS] = 0  # cleared by the read
            return v
        if r == FIFO_COUNTH:
            return (len(self.fifo) >> 8) & 0xFF
        if r == FIFO_COUNTL:
            return len(self.fifo) & 0xFF
        if r == FIFO_R_W:
            if self.fifo:
                self.last_fifo_byte = self.fifo.popleft()
            return self.last_fifo_byte
        return self.reg[r]
