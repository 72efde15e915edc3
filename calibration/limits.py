"""The normalised action range the firmware's calibration lets each servo move in.

The firmware clamps q = a * pi/2 to [min_rad, max_rad] and the pulse to [min_us, max_us]
(docs/protocol.md section 8). The host's safety filter (rat_hil.deploy.safety) clamps to the same
range first, so what it counts, rate-limits and logs is what the servos will do.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

HALF_PI = math.pi / 2


def action_limits(
    table: Sequence[Sequence[float]],
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(low, high) per servo, normalised, of a firmware calibration table (rows as
    LinkRobot.calibration: centre_us, us_per_rad, min_rad, max_rad, min_us, max_us, direction).
    """
    from rat_hil.native.binding import servo_cal, us_to_angle

    low, high = [], []
    for row in table:
        cal = servo_cal(*row)
        # the angles at the pulse limits (the firmware's own inverse mapping)
        q_us = sorted(us_to_angle(float(us), cal) for us in (cal.min_us, cal.max_us))
        lo = max(float(cal.min_rad), q_us[0]) / HALF_PI
        hi = min(float(cal.max_rad), q_us[1]) / HALF_PI
        low.append(max(-1.0, lo))
        high.append(min(1.0, hi))
    return tuple(low), tuple(high)
