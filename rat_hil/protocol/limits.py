"""Limits the firmware enforces, as the host needs them (CLI ranges, checks).

The values are owned by the dialect (firmware/protocol/rat_hil.xml, enum RAT_PROTOCOL); the
firmware checks its own constants against the same XML at compile time.
"""

from __future__ import annotations

from rat_hil.protocol.generated import rat_hil as _dialect

#: Watchdog range in ticks (2..30: 33 ms .. 0.5 s at 60 Hz); 0 (off) only in a debug build.
WATCHDOG_TICKS_MIN: int = int(_dialect.RAT_WATCHDOG_TICKS_MIN)
WATCHDOG_TICKS_MAX: int = int(_dialect.RAT_WATCHDOG_TICKS_MAX)
#: What a session starts with and what the host sets when not told otherwise (250 ms).
WATCHDOG_TICKS_DEFAULT: int = int(_dialect.RAT_WATCHDOG_TICKS_DEFAULT)
#: The firmware's change limit of host actions per tick and servo, normalised (0.2: the
#: dialect says it in thousandths); the host's safety chain defaults to it.
MAX_DELTA_PER_TICK_MILLI: int = int(_dialect.RAT_MAX_DELTA_PER_TICK_MILLI)
MAX_DELTA_PER_TICK: float = MAX_DELTA_PER_TICK_MILLI / 1000.0
#: A MAVLink 2 signing key's length in bytes (the MAVLink 2 signing scheme; the C core's
#: RATFW_KEY_LEN, checked against it by tests/test_constants.py).
KEY_LEN: int = 32
