"""What an estimator gives per tick, and the foot-contact input it takes, shared by the C
estimator's binding (c_estimator.py) and the Python reference (reference.py). Imports only
numpy: the plain install's robot path (the C estimator) needs it without the [estimation]
extra (filterpy).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class EstimatorOutput:
    vel: np.ndarray  # (3,) m/s, trunk frame
    gyro: np.ndarray  # (3,) rad/s, bias-corrected
    quat: np.ndarray  # (4,) w, x, y, z; yaw relative to the heading at reset
    acc_bias: np.ndarray  # (3,) m/s^2, the filter's accelerometer bias
    gyro_bias: np.ndarray  # (3,) rad/s


def contact_array(contacts: int | Sequence[bool] | np.ndarray) -> np.ndarray:
    if isinstance(contacts, (int, np.integer)):
        return np.array([bool(int(contacts) >> k & 1) for k in range(4)])
    return np.asarray(contacts, bool)
