"""PCA9685 16-channel 12-bit PWM controller, register level (NXP PCA9685 datasheet rev. 4).

What it models: the register file (MODE1, MODE2, LEDn_ON/OFF_L/H at 0x06 + 4n, ALL_LED at
0xFA-0xFD, PRE_SCALE 0xFE) with its power-up values (MODE1 0x11: asleep, all-call; MODE2
0x04: totem pole; every LEDn_OFF_H 0x10: full-off; PRE_SCALE 0x1E); auto-increment (MODE1
AI: the register pointer advances after each byte, 0x45 wraps to 0x00 and 0xFF to 0x00;
without AI every byte goes to the same register); PRE_SCALE writes ignored unless SLEEP = 1,
as the chip does; ALL_LED_* writes loading every channel and reading back zero; the
full-on / full-off bits (full-off wins); SLEEP (the oscillator stops: no pulses) and the
500 us oscillator start-up after waking; RESTART (set when the chip is put to sleep while
channels were running; they stay off until RESTART is written 1 or a PWM register is
written); the general-call software reset (0x00, 0x06) and a power-on reset
(``power_on_reset``, the fault case "the board reset mid-run").
``pulse_us(ch)`` is the high time a servo sees: (OFF - ON) mod 4096 counts of
(PRE_SCALE + 1) / f_osc each; ``osc_hz`` can be set off the nominal 25 MHz (the internal
oscillator is untrimmed). ``oe_high`` is the output-enable pin (active low): high, no pulses
(OUTNE = 00: the outputs are low); breakouts tie it low, so it starts low.

Left out: EXTCLK (an external clock), the sub-addresses and all-call address (SUBADR1-3,
ALLCALLADR: the model answers at its own address only), output changes on ACK vs STOP
(OCH: a write takes effect at once), INVRT and OUTNE (the level when outputs are disabled)
beyond storing them, OUTNE's other levels for OE high, LED phase timing (only the high time is
reported), reserved registers 0x46-0xF9 (writes ignored, reads 0).
"""

from __future__ import annotations

MODE1, MODE2, LED0_ON_L, ALL_LED_ON_L, PRE_SCALE = 0x00, 0x01, 0x06, 0xFA, 0xFE
RESTART, EXTCLK, AI, SLEEP, ALLCALL = 0x80, 0x40, 0x20, 0x10, 0x01
FULL = 0x10  # bit 4 of LEDn_ON_H (full-on) and LEDn_OFF_H (full-off)
N_CHANNELS = 16
OSC_HZ = 25e6
#: oscillator start-up after SLEEP is cleared (datasheet 7.3.1.1)
OSC_STARTUP_S = 500e-6
SWRST = 0x06
_LAST_LED = LED0_ON_L + 4 * N_CHANNELS - 1  # 0x45


class PCA9685:
    def __init__(self, osc_hz: float = OSC_HZ) -> None:
        self.osc_hz = osc_hz
        self.oe_high = False
        self.t_s = 0.0
        self.resets = 0
        self.power_on_reset()

    # ---- state ------------------------------------------------------------------------------
    def power_on_reset(self) -> None:
        """Power-up values: asleep, every channel full-off."""
        self.reg = bytearray(256)
        self.reg[MODE1] = SLEEP | ALLCALL
        self.reg[MODE2] = 0x04
        self.reg[PRE_SCALE] = 0x1E
        for ch in range(N_CHANNELS):
            self.reg[LED0_ON_L + 4 * ch + 3] = FULL
        self.ptr = 0
        self.awake_since: float | None = None
        self.restart_pending = False
        self.resets += 1

    def general_call(self, data: bytes) -> None:
        if data[:1] == bytes([SWRST]):
            self.power_on_reset()

    def advance(self, t_s: float) -> None:
        self.t_s = t_s

    # ---- bus side -----------------------------------------------------------------------------
    def _next(self, r: int) -> int:
        if not self.reg[MODE1] & AI:
            return r
        if r == _LAST_LED or r == 0xFF:
            return 0
        return (r + 1) & 0xFF

    def _store(self, r: int, v: int) -> None:
        if _LAST_LED < r < ALL_LED_ON_L:
            return  # reserved
        if r == PRE_SCALE:
            if self.reg[MODE1] & SLEEP:  # "writes to PRE_SCALE are blocked when SLEEP is 0"
                self.reg[PRE_SCALE] = max(v, 3)  # the hardware forces a minimum of 3
            return
        if ALL_LED_ON_L <= r <= ALL_LED_ON_L + 3:
            for ch in range(N_CHANNELS):
                self.reg[LED0_ON_L + 4 * ch + (r - ALL_LED_ON_L)] = v
            return  # ALL_LED registers read back zero
        if r == MODE1:
            self._write_mode1(v)
            return
        if LED0_ON_L <= r <= _LAST_LED:
            self.restart_pending = False  # a PWM register write restarts (OCH = 0, at STOP)
        self.reg[r] = v

    def _write_mode1(self, v: int) -> None:
        old = self.reg[MODE1]
        was_asleep = bool(old & SLEEP)
        if v & SLEEP and not was_asleep:
            self.awake_since = None
            if any(self.pulse_counts(ch) for ch in range(N_CHANNELS)):
                self.restart_pending = True
        elif not v & SLEEP and was_asleep:
            self.awake_since = self.t_s
        if v & RESTART:
            self.restart_pending = False  # writing 1 clears it (and restarts the channels)
        self.reg[MODE1] = v & ~RESTART & 0xFF

    def write(self, data: bytes) -> None:
        self.ptr = data[0]
        r = self.ptr
        for v in data[1:]:
            self._store(r, v)
            r = self._next(r)
        if len(data) > 1:
            self.ptr = r

    def read(self, n: int) -> bytes:
        out = bytearray()
        r = self.ptr
        for _ in range(n):
            out.append(self.read_reg(r))
            r = self._next(r)
        self.ptr = r
        return bytes(out)

    def read_reg(self, r: int) -> int:
        if r == MODE1:
            return self.reg[MODE1] | (RESTART if self.restart_pending else 0)
        if r >= ALL_LED_ON_L and r != PRE_SCALE and r < 0xFF:
            return 0
        if _LAST_LED < r < ALL_LED_ON_L:
            return 0
        return self.reg[r]

    # ---- what the servos see ---------------------------------------------------------------
    @property
    def prescale(self) -> int:
        return self.reg[PRE_SCALE]

    @property
    def count_us(self) -> float:
        return (self.prescale + 1) / self.osc_hz * 1e6

    @property
    def pwm_hz(self) -> float:
        return self.osc_hz / (4096 * (self.prescale + 1))

    @property
    def running(self) -> bool:
        """The oscillator runs (awake for at least its start-up time)."""
        return (
            not self.reg[MODE1] & SLEEP
            and self.awake_since is not None
            and self.t_s - self.awake_since >= OSC_STARTUP_S - 1e-12
        )

    def channel_regs(self, ch: int) -> tuple[int, int]:
        """(ON, OFF) as 13-bit values with the full bit (bit 12), as Adafruit reads them."""
        b = self.reg[LED0_ON_L + 4 * ch : LED0_ON_L + 4 * ch + 4]
        return b[0] | (b[1] & 0x1F) << 8, b[2] | (b[3] & 0x1F) << 8

    def pulse_counts(self, ch: int) -> int:
        """High counts per period from the registers (4096 = always on)."""
        on, off = self.channel_regs(ch)
        if off & 0x1000:
            return 0  # full-off wins
        if on & 0x1000:
            return 4096
        return ((off & 0xFFF) - (on & 0xFFF)) % 4096

    def pulse_us(self, ch: int) -> float:
        """The pulse a servo on channel ch gets now (0: no pulse)."""
        if not self.running or self.restart_pending or self.oe_high:
            return 0.0
        return self.pulse_counts(ch) * self.count_us

    def pulses_us(self) -> list[float]:
        return [self.pulse_us(ch) for ch in range(N_CHANNELS)]
