"""SITL ground truth carried over the link (SITL only; a real robot never sends it).

Right after each RAT_CLUSTER_STATE the SITL sends RAT_SITL_TRUTH from its own component id
(SITL_COMPONENT_ID of system 1): the twin's trunk position (float64, world frame), the
forward distance since the episode start and the scene's end mark, with the cluster_id and
tick of the cluster state it belongs to. RAT_INFO announces it (RAT_CAP_SITL_TRUTH). The
SITL's scene goes out once per handshake (SCENE_TEXT_PREFIX).

The host turns it into ClusterState.truth (position, forward_distance, end_mark_x) with the
same meaning and the same float64 arithmetic as SimRobot's, so the env's termination and
evaluation work over the link. docs/timing.md ("SITL episodes and ground truth").
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any

import numpy as np

#: MAVLink component id of the SITL's twin (the firmware is component 1 of system 1).
SITL_COMPONENT_ID = 200
#: The SITL's scene: right after each RAT_INFO (the answer to a host's RAT_HELLO) the SITL
#: sends a RAT_STATUSTEXT "sitl scene <name>" from SITL_COMPONENT_ID, so the host knows it
#: (RobotInfo.scene) before anything is armed. A statustext, not a new message: no dialect
#: change, and an older host just ignores it.
SCENE_TEXT_PREFIX = "sitl scene "
#: msgid 44002 (RAT_INFO) as its 3 bytes in a MAVLink 2 header: a cheap pre-filter
RAT_INFO_MSGID_BYTES = (44002).to_bytes(3, "little")
#: truth records kept for cluster states not yet asked for (bounded)
_KEEP = 64


def truth_fields(position: np.ndarray, start: np.ndarray, end_mark_x: float) -> dict[str, Any]:
    """RAT_SITL_TRUTH fields of a trunk position (SITL side)."""
    p = [float(v) for v in position]
    return {
        "position": p,
        "forward_distance": float(np.float64(p[0]) - np.float64(start[0])),
        "end_mark_x": float(end_mark_x),
    }


def scene_text(scene: str) -> str:
    """The RAT_STATUSTEXT text that announces the SITL's scene."""
    return SCENE_TEXT_PREFIX + scene


def scene_of_text(text: str, component: int) -> str | None:
    """The scene a RAT_STATUSTEXT announces, or None if it is not the SITL's announcement."""
    if component != SITL_COMPONENT_ID or not text.startswith(SCENE_TEXT_PREFIX):
        return None
    return text[len(SCENE_TEXT_PREFIX) :].strip()


class TruthTracker:
    """Host side: keeps recent RAT_SITL_TRUTH messages and answers the truth of a cluster."""

    def __init__(self) -> None:
        self._by_key: OrderedDict[tuple[int, int], dict[str, np.ndarray]] = OrderedDict()
        self.received = 0

    def feed(self, msg: Any) -> None:
        """Store one RAT_SITL_TRUTH message."""
        self.received += 1
        key = (int(msg.cluster_id), int(msg.tick))
        self._by_key[key] = {
            "position": np.array(msg.position, np.float64),
            "forward_distance": np.array(float(msg.forward_distance)),
            "end_mark_x": np.array(float(msg.end_mark_x)),
        }
        while len(self._by_key) > _KEEP:
            self._by_key.popitem(last=False)

    def take(self, cluster_id: int, tick: int) -> dict[str, np.ndarray] | None:
        """SimRobot-compatible truth of the cluster state (cluster_id, tick), or None."""
        return self._by_key.pop((int(cluster_id), int(tick)), None)

    def clear(self) -> None:
        self._by_key.clear()
