"""A policy's history: the last K cluster states s_{t-1} ... s_{t-K} (eq. 6 each: the action
held in that cluster, its reward, velocity, gyro, quaternion, contacts), newest first.

One ring, one rule, wherever a history is built (the training env's observation, OnnxPolicy
on the host, the firmware's ring on board): at an episode's first state s_0 every slot holds
s_0; after the policy has acted on s_t, s_t is pushed and the oldest slot drops. The policy
contract records the length K, the order and the fill rule (rat_hil.core.contract, `history`);
its ONNX graph takes the ring as a second input "history" of K x 23 floats. numpy only (the
robot computer runs it).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rat_hil.core.config import STATE_SIZE
from rat_hil.core.state import OBS_LAYOUT

#: the second ONNX input of a policy with history
HISTORY_INPUT = "history"
#: slot 0 is s_{t-1}, slot K-1 is s_{t-K}
HISTORY_ORDER = "newest_first"
#: what the slots hold before K states have passed: the episode's first state
HISTORY_FILL = "first_state"
#: the longest ring a runtime feeds: the on-board policy keeps its ring in the firmware's RAM
#: (K x 23 floats in ratfw_auto_t, 1.5 kB at 16), so the C generator refuses a longer one and
#: deploy refuses it too, so that a policy deployable from the host also runs on board
HISTORY_MAX = 16


def history_spec(length: int) -> dict[str, Any] | None:
    """The contract's `history` field for a ring of `length` states (None: no history)."""
    if length < 0:
        raise ValueError(f"history length must be >= 0, got {length}")
    if length == 0:
        return None
    return {
        "length": int(length),
        "order": HISTORY_ORDER,
        "fill": HISTORY_FILL,
        "entry": list(OBS_LAYOUT),
        "input": HISTORY_INPUT,
    }


def supported_history(max_length: int = HISTORY_MAX) -> dict[str, Any]:
    """What a runtime with a HistoryRing feeds (the contract check's `history`, as opposed to a
    history_spec: what one policy takes): any length from 1 to `max_length`, in this order
    and fill rule, each entry laid out as the state. A policy without history fits it too."""
    return {
        "max_length": int(max_length),
        "order": HISTORY_ORDER,
        "fill": HISTORY_FILL,
        "entry": list(OBS_LAYOUT),
    }


def history_layout(length: int) -> tuple[str, ...]:
    """Names of the history input's floats: h1.<name> (s_{t-1}) ... hK.<name>."""
    return tuple(f"h{k}.{name}" for k in range(1, length + 1) for name in OBS_LAYOUT)


class HistoryRing:
    """The last `length` states, newest first (HISTORY_ORDER, HISTORY_FILL)."""

    def __init__(self, length: int, width: int = STATE_SIZE) -> None:
        if length < 1:
            raise ValueError(f"a history ring needs length >= 1, got {length}")
        self.length, self.width = length, width
        self._buf = np.zeros((length, width), np.float32)
        self._empty = True

    def reset(self) -> None:
        """A new episode: the next state seen fills every slot."""
        self._empty = True

    @property
    def empty(self) -> bool:
        return self._empty

    def start(self, first: np.ndarray) -> None:
        """Fill every slot with the episode's first state."""
        self._buf[:] = np.asarray(first, np.float32).reshape(self.width)
        self._empty = False

    def view(self, state: np.ndarray | None = None) -> np.ndarray:
        """The history input for the policy's current state, (length * width,) float32 (a
        copy); an empty ring is started with `state` first."""
        if self._empty:
            if state is None:
                raise RuntimeError("an empty history ring needs the episode's first state")
            self.start(state)
        return self._buf.reshape(-1).copy()

    def push(self, state: np.ndarray) -> None:
        """After the policy acted on `state`: it becomes slot 0, the oldest drops."""
        if self._empty:
            self.start(state)
            return
        self._buf[1:] = self._buf[:-1]
        self._buf[0] = np.asarray(state, np.float32).reshape(self.width)
