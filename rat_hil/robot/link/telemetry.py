"""LinkRobot's telemetry and truth part: a RAT_CLUSTER_STATE as a ClusterState (flags
mapped, the SITL's truth joined), and the per-tick telemetry decoded into TickRecords with
the firmware's own servo calibration."""

from __future__ import annotations

import time

import numpy as np

from rat_hil.core.cluster import (
    FLAG_FAULT,
    FLAG_LATE_ACTION,
    FLAG_NAN_ACTION,
    FLAG_WATCHDOG,
    ClusterState,
)
from rat_hil.core.config import N_FEET
from rat_hil.link import messages as lm
from rat_hil.native.binding import us_to_angle
from rat_hil.protocol import FLAG_ACTION_REJECTED as _FW_REJECTED
from rat_hil.protocol import FLAG_FAULT as _FW_FAULT
from rat_hil.protocol import (
    FLAG_LATE,
)
from rat_hil.protocol import FLAG_WATCHDOG as _FW_WATCHDOG
from rat_hil.robot.base import TickRecord
from rat_hil.robot.link.connection import (
    _F32,
    LinkConnection,
)

#: how long to wait for the RAT_SITL_TRUTH that follows a cluster state (same write, normally)
TRUTH_WAIT_S = 0.25
#: firmware flag bit -> rat_hil.core.cluster flag (the bits that a ClusterState carries)
FLAG_MAP = {
    FLAG_LATE: FLAG_LATE_ACTION,
    _FW_WATCHDOG: FLAG_WATCHDOG,
    _FW_FAULT: FLAG_FAULT,
    _FW_REJECTED: FLAG_NAN_ACTION,
}


def map_flags(fw_flags: int) -> int:
    out = 0
    for bit, flag in FLAG_MAP.items():
        if fw_flags & bit:
            out |= flag
    return out


class LinkTelemetry(LinkConnection):
    """Cluster states and per-tick telemetry in, truth joined where the SITL sends it."""

    def _cluster_state(self, msg: lm.ClusterReport) -> ClusterState:
        truth = self._truth_of(msg) if self._truth else {}
        bits = int(msg.contacts)
        return ClusterState(
            cluster_id=int(msg.cluster_id),
            vel=np.asarray(msg.vel, _F32),
            gyro=np.asarray(msg.gyro, _F32),
            quat=np.asarray(msg.quat, _F32),
            contact=np.array([bool(bits >> k & 1) for k in range(N_FEET)]),
            n_air=int(msg.n_air),
            n_ticks=int(msg.n_ticks),
            flags=map_flags(int(msg.flags)),
            truth=truth,
        )

    def _truth_of(self, state: lm.ClusterReport) -> dict[str, np.ndarray]:
        """The RAT_SITL_TRUTH that follows this cluster state (bounded wait; {} if none)."""
        deadline = time.monotonic() + min(TRUTH_WAIT_S, self.timeout_s)
        next_keepalive = time.monotonic() + self.stall_s
        while True:
            found = self.truth.take(int(state.cluster_id), int(state.tick))
            if found is not None:
                return found
            now = time.monotonic()
            left = deadline - now
            if left <= 0:
                self.truth_missing += 1
                return {}
            if now >= next_keepalive:  # a lost truth frame must not starve the watchdog
                self.keepalive()
                next_keepalive = now + self.stall_s
            self._poll(min(left, 0.02))

    def _telemetry(self, m: lm.TickTelemetry) -> None:
        if int(m.state) not in (1, 2) or not self._cal:
            return  # an idle tick while DISARMED/FAULT belongs to no episode (nor one before
            # the calibration is read: the connection is still being set up)
        # the servo angles the pulses stand for, with the firmware's calibration (0: output off)
        targets = np.array(
            [
                us_to_angle(float(us), cal) if us > 0 else 0.0
                for us, cal in zip(m.servo_us, self._cal, strict=True)
            ]
        )
        bits = int(m.contacts)
        self._ticks.append(
            TickRecord(
                cluster_id=int(m.cluster_id),
                t=int(m.tick) / self._fw_info.tick_hz,
                acc=np.asarray(m.acc, _F32),
                gyro=np.asarray(m.gyro, _F32),
                vel=np.asarray(m.vel, _F32),
                quat=np.asarray(m.quat, _F32),
                foot_force=np.asarray(m.foot_force, _F32),
                contact=np.array([bool(bits >> k & 1) for k in range(N_FEET)]),
                servo_targets=targets,
            )
        )
