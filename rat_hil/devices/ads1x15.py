"""ADS1015 / ADS1115 four-channel delta-sigma ADC, register level (TI SBAS473, SBAS444).

What it models: the address-pointer register and the four registers (conversion 0x00,
config 0x01 with power-up value 0x8583, Lo_thresh 0x8000, Hi_thresh 0x7FFF), 16-bit
big-endian writes and reads of the pointed register; single-shot mode (MODE = 1): writing
OS = 1 while idle starts one conversion that ends 1/DR later, OS reads 0 while it runs and 1
when idle, the device then powers down; continuous mode (MODE = 0): conversions back to back
every 1/DR on the selected MUX, restarted by a config write; the MUX (single-ended AINk
against GND, and the four differential pairs); the PGA's full-scale ranges (+-6.144 ..
+-0.256 V) with saturation at the codes' ends; the data rates of each part (ADS1015 128 ..
3300 SPS, 12-bit result left-justified in the 16-bit register; ADS1115 8 .. 860 SPS, 16
bits). The input is sampled at the end of each conversion.

The inputs are ``volts`` (four floats, e.g. the twin's foot-sensor readings as voltages) or
``source(t_s) -> four volts``.

Left out: the comparator and the ALERT/RDY pin (COMP_* and the thresholds are stored only),
noise and offset, the data rate's +-10 % tolerance (``rate_scale`` sets it), the input's
absolute limits (GND - 0.3 V .. VDD + 0.3 V) and input impedance, the general-call reset
and the high-speed mode handshake.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

CONVERSION, CONFIG, LO_THRESH, HI_THRESH = 0, 1, 2, 3
CONFIG_DEFAULT = 0x8583
OS, MODE_SINGLE = 0x8000, 0x0100
FSR_V = (6.144, 4.096, 2.048, 1.024, 0.512, 0.256, 0.256, 0.256)
SPS = {
    "ADS1015": (128, 250, 490, 920, 1600, 2400, 3300, 3300),
    "ADS1115": (8, 16, 32, 64, 128, 250, 475, 860),
}
#: MUX -> (positive input, negative input or None for GND)
MUX: dict[int, tuple[int, int | None]] = {
    0: (0, 1),
    1: (0, 3),
    2: (1, 3),
    3: (2, 3),
    4: (0, None),
    5: (1, None),
    6: (2, None),
    7: (3, None),
}


class ADS1x15:
    def __init__(
        self,
        part: str = "ADS1115",
        volts: Sequence[float] = (0.0, 0.0, 0.0, 0.0),
        source: Callable[[float], Sequence[float]] | None = None,
        rate_scale: float = 1.0,
    ) -> None:
        if part not in SPS:
            raise ValueError(f"part is ADS1015 or ADS1115, not {part!r}")
        self.part = part
        self.volts = list(volts)
        self.source = source
        self.rate_scale = rate_scale
        self.t_s = 0.0
        self.conversions = 0
        self.reg = [0, CONFIG_DEFAULT, 0x8000, 0x7FFF]
        self.ptr = CONVERSION
        self.busy_until: float | None = None  # end of the conversion running (None: idle)

    @property
    def bits(self) -> int:
        return 12 if self.part == "ADS1015" else 16

    @property
    def continuous(self) -> bool:
        return not self.reg[CONFIG] & MODE_SINGLE

    def conversion_s(self) -> float:
        dr = (self.reg[CONFIG] >> 5) & 7
        return 1.0 / (SPS[self.part][dr] * self.rate_scale)

    def code(self, v: float) -> int:
        """The conversion register for an input of v volts at the current PGA."""
        fsr = FSR_V[(self.reg[CONFIG] >> 9) & 7]
        full = 1 << (self.bits - 1)
        c = max(-full, min(full - 1, round(v / fsr * full)))
        return (c << (16 - self.bits)) & 0xFFFF

    def _input(self, t: float) -> float:
        vin = list(self.source(t)) if self.source is not None else self.volts
        pos, neg = MUX[(self.reg[CONFIG] >> 12) & 7]
        return vin[pos] - (vin[neg] if neg is not None else 0.0)

    def advance(self, t_s: float) -> None:
        while self.busy_until is not None and self.busy_until <= t_s + 1e-12:
            end = self.busy_until
            self.reg[CONVERSION] = self.code(self._input(end))
            self.conversions += 1
            if self.continuous:
                steps = max(1, int((t_s - end) / self.conversion_s()))
                if steps > 1:  # skip conversions nobody could read
                    end += (steps - 1) * self.conversion_s()
                    self.reg[CONVERSION] = self.code(self._input(end))
                    self.conversions += steps - 1
                self.busy_until = end + self.conversion_s()
            else:
                self.busy_until = None  # single shot done: powered down
        self.t_s = t_s

    def write(self, data: bytes) -> None:
        self.ptr = data[0] & 3
        if len(data) < 3:
            return  # a pointer write
        v = data[1] << 8 | data[2]
        if self.ptr == CONVERSION:
            return  # read-only
        if self.ptr != CONFIG:
            self.reg[self.ptr] = v
            return
        self.reg[CONFIG] = v & ~OS & 0xFFFF
        if not v & MODE_SINGLE:
            self.busy_until = self.t_s + self.conversion_s()  # (re)start continuous
        elif v & OS and self.busy_until is None:
            self.busy_until = self.t_s + self.conversion_s()  # one single shot
        # (a config write during a single shot does not stop it)

    def read(self, n: int) -> bytes:
        v = self.reg[self.ptr]
        if self.ptr == CONFIG:  # OS reads 0 while converting (always, in continuous mode)
            v = (v & ~OS) | (0 if self.busy_until is not None else OS)
        word = bytes([(v >> 8) & 0xFF, v & 0xFF])
        return (word * ((n + 1) // 2))[:n]
