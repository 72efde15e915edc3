"""SITL ground truth carried over the link (SITL only; a real robot never sends it).

The dialect has no message for simulator ground truth yet, so the SITL sends it as
RAT_STATUSTEXT frames from its own component id (SITL_COMPONENT_ID, severity DEBUG) with a
one-letter tag and a base64 payload of little-endian doubles (text is char[50]):

    "S" + b64(<dddd: start x, y, z, end_mark_x)   at every arm (= start of a SITL episode)
    "T" + b64(<Iddd: cluster_id, x, y, z)          before each RAT_CLUSTER_STATE

The host turns them into ClusterState.truth (position, forward_distance, end_mark_x) with the
same meaning as SimRobot's. docs/timing.md ("SITL ground truth") documents this; a dedicated
dialect message (RAT_SITL_TRUTH) is requested from the firmware owners and would replace it.
"""

from __future__ import annotations

import base64
import struct
from dataclasses import dataclass

import numpy as np

#: MAVLink component id of the SITL's twin (the firmware is component 1 of system 1).
SITL_COMPONENT_ID = 200
SEVERITY_DEBUG = 7
_START = struct.Struct("<dddd")
_TICK = struct.Struct("<Iddd")


def encode_start(position: np.ndarray, end_mark_x: float) -> str:
    x, y, z = (float(v) for v in position)
    return "S" + base64.b64encode(_START.pack(x, y, z, float(end_mark_x))).decode("ascii")


def encode_cluster(cluster_id: int, position: np.ndarray) -> str:
    x, y, z = (float(v) for v in position)
    payload = _TICK.pack(int(cluster_id) & 0xFFFFFFFF, x, y, z)
    return "T" + base64.b64encode(payload).decode("ascii")


@dataclass
class TruthTracker:
    """Host side: collects SITL truth texts and answers the truth of a cluster."""

    start: np.ndarray | None = None
    end_mark_x: float = float("nan")
    _by_cluster: dict[int, np.ndarray] | None = None

    def feed(self, text: str) -> bool:
        """Consume one SITL statustext; False if it is not a truth text."""
        if not text or text[0] not in "ST":
            return False
        try:
            raw = base64.b64decode(text[1:], validate=True)
            if text[0] == "S":
                x, y, z, end = _START.unpack(raw)
                self.start = np.array([x, y, z])
                self.end_mark_x = end
                self._by_cluster = {}
            else:
                cid, x, y, z = _TICK.unpack(raw)
                if self._by_cluster is None:
                    self._by_cluster = {}
                self._by_cluster[cid] = np.array([x, y, z])
                if len(self._by_cluster) > 64:  # bounded: only recent clusters are asked for
                    del self._by_cluster[min(self._by_cluster)]
        except (ValueError, struct.error):
            return False
        return True

    def truth(self, cluster_id: int) -> dict[str, np.ndarray]:
        """SimRobot-compatible truth of a cluster, or {} if the SITL sent none for it."""
        if self._by_cluster is None or self.start is None:
            return {}
        position = self._by_cluster.pop(cluster_id, None)
        if position is None:
            return {}
        return {
            "position": position,
            "forward_distance": np.array(position[0] - self.start[0]),
            "end_mark_x": np.array(self.end_mark_x),
        }
