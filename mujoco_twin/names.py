"""Names and constants of the twin that need no MuJoCo import (CLI choices, layouts)."""

from __future__ import annotations

import math

SCENES: tuple[str, ...] = ("plane", "planks", "uphill", "logs", "stairs")
FOOT_NAMES: tuple[str, ...] = ("fl", "fr", "rl", "rr")
#: Action index = 2 * leg + servo (servo 0 = hip/shoulder swing, servo 1 = knee reel).
ACTUATOR_NAMES: tuple[str, ...] = tuple(f"{f}_{s}" for f in FOOT_NAMES for s in ("hip", "reel"))
SERVO_LIMIT_RAD = math.pi / 2
#: Hobby servo no-load speed: 0.1 s per 60 deg.
DEFAULT_SERVO_SPEED = math.radians(60.0) / 0.1
#: Touch force (N) above which a foot counts as in contact (the boolean foot sensor).
DEFAULT_CONTACT_THRESHOLD = 0.05
