"""Start a learner from a policy that observes less: its columns copied by meaning.

`rat-hil train --init-from POLICY.onnx` copies the actor and normaliser of a policy with the
same observation. When the learner observes more than the source policy (a history ring, a
teacher's privileged numbers), each of the learner's input columns is matched by what it
means, and the rest start with zero weights: the learner's first action is the source's.

- s_t: the source's s_t column of the same name (rat_hil.core.state.OBS_LAYOUT);
- except for a teacher started from a policy on the twin's truth (obs mode "mean": the
  velocimeter, gyro and pose): its vel, gyro and quat columns feed the teacher's true_vel,
  true_gyro and true_quat (rat_hil.sim.privileged), which are the same numbers, and the
  teacher's own estimated ones start at zero weight;
- the history ring and every other privileged number: zero weight (nothing to copy).

Zero-weight columns get mean 0 and std 1 in the normaliser, which then follows their states.
"""

from __future__ import annotations

import numpy as np

from rat_hil.core.config import STATE_SIZE
from rat_hil.core.state import OBS_LAYOUT

#: s_t columns that hold the twin's truth in obs mode "mean" and the estimate otherwise
TRUTH_COLUMNS = tuple(n for n in OBS_LAYOUT if n.startswith(("vel_", "gyro_", "quat_")))


def column_sources(
    source_obs_mode: str, obs_mode: str, history: int, privileged: bool
) -> list[int | None]:
    """For each of the learner's input columns (s_t, the ring of `history` states, the
    privileged numbers if a teacher), the source s_t column it copies, or None."""
    out: list[int | None] = []
    truth_to_privileged = privileged and source_obs_mode == "mean" and obs_mode != "mean"
    for i, name in enumerate(OBS_LAYOUT):
        out.append(None if truth_to_privileged and name in TRUTH_COLUMNS else i)
    out += [None] * (STATE_SIZE * history)
    if privileged:
        from rat_hil.sim.privileged import PRIVILEGED_LAYOUT

        for name in PRIVILEGED_LAYOUT:
            base = name.removeprefix("true_")
            src = OBS_LAYOUT.index(base) if truth_to_privileged and base in TRUTH_COLUMNS else None
            out.append(src)
    return out


def widen_first_layer(
    weight: np.ndarray, mean: np.ndarray, std: np.ndarray, sources: list[int | None]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The source's first-layer weight (hidden, n_source) and normaliser (n_source,) as the
    learner's (hidden, len(sources)) and (len(sources),), column by column."""
    if weight.shape[1] != len(mean) or len(mean) != len(std):
        raise ValueError(f"first layer {weight.shape} does not match the normaliser {mean.shape}")
    bad = [s for s in sources if s is not None and not 0 <= s < weight.shape[1]]
    if bad:
        raise ValueError(f"source columns {bad} outside the source's {weight.shape[1]} inputs")
    w = np.zeros((weight.shape[0], len(sources)), np.float32)
    m = np.zeros(len(sources), np.float32)
    s = np.ones(len(sources), np.float32)
    for j, src in enumerate(sources):
        if src is not None:
            w[:, j], m[j], s[j] = weight[:, src], mean[src], std[src]
    return w, m, s
