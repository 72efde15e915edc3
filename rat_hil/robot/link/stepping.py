"""LinkRobot's stepping part: reset (disarm, new session, arm, soft start), step (one action,
its cluster state; a lost frame recovered within a stall), waiting for a human (idle),
disarm, and autonomous mode (the firmware's on-board policy, supervised)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from rat_hil.core.cluster import (
    ClusterState,
)
from rat_hil.core.config import N_SERVOS
from rat_hil.link import messages as lm
from rat_hil.link.errors import (
    FirmwareRefused,
)
from rat_hil.protocol import (
    AUTO_FALLEN,
    AUTO_TRAPPED,
    CAP_POLICY,
    CAP_RESEND_STATE,
    CAP_SESSION,
    CMD_ARM,
    CMD_AUTO_ENTER,
    CMD_AUTO_LEAVE,
    CMD_DISARM,
    CMD_RESEND_STATE,
    CMD_SITL_RESET,
)
from rat_hil.robot.base import check_action
from rat_hil.robot.capabilities import OnboardStep
from rat_hil.robot.link.connection import (
    _F32,
)
from rat_hil.robot.link.telemetry import LinkTelemetry


class LinkStepping(LinkTelemetry):
    """The Robot interface's reset/step over the link, and autonomous mode."""

    # -- the Robot interface ----------------------------------------------------------------
    def reset(self, seed: int | None = None) -> ClusterState:
        """Disarm if running, arm (servos to neutral; SITL: new episode), soft start.

        seed: the SITL starts the episode from the start pose drawn with this seed (its
        --reset-noise, as SimRobot's reset_noise; RAT_CMD_SITL_RESET, the low 32 bits); None
        leaves it to the SITL (--seed). A robot cannot be seeded: ignored there.
        """
        self._require_open()
        self._ticks.clear()
        if self._armed or self.fw_state in (1, 2):
            self._command(CMD_DISARM, "DISARM")
            self._armed = False
        self.autonomous = False  # a disarm ends autonomous mode
        if not self._session_fresh and self._fw_caps & CAP_SESSION:
            self._open_session()  # the disarm (or the watchdog) ended the last session
        self._session_fresh = False
        self._inbox.clear()
        self.truth.clear()
        if seed is not None and self.is_sitl:
            self._command(CMD_SITL_RESET, "SITL_RESET", param=int(seed))
        self._command(CMD_ARM, "ARM")
        self._ticks.clear()  # telemetry of idle ticks before the arm is not this episode's
        self._armed = True
        self._cluster_id = 0
        self._max_cluster_id = -1
        state = None
        neutral = np.zeros(N_SERVOS)
        for _ in range(self.soft_start_clusters):
            state = self._exchange(neutral)
        assert state is not None
        return state

    def step(self, action: np.ndarray) -> ClusterState:
        self._require_open()
        if not self._armed:
            raise RuntimeError("LinkRobot.step() before reset(): the firmware is not armed")
        if self.autonomous:
            raise RuntimeError(
                "LinkRobot.step() in autonomous mode: use supervise(), or leave_autonomous() first"
            )
        return self._exchange(check_action(action))

    # -- autonomous mode (on-board policy) ---------------------------------------------------
    def enter_autonomous(self) -> None:
        """Hand the actions to the firmware's on-board policy (RAT_CMD_AUTO_ENTER).

        Needs reset() first and free running (lockstep=False); the firmware refuses unless its
        policy's N_step, observation mode and tick rate equal the configuration (the
        FirmwareRefused message carries its reason). The next cluster is the policy's neutral
        reset cluster, then the policy's actions.
        """
        self._require_open()
        if not self._armed:
            raise RuntimeError("enter_autonomous() before reset(): the firmware is not armed")
        if not int(self._fw_info.capabilities) & CAP_POLICY:
            raise FirmwareRefused(
                f"firmware on {self.port!r} has no on-board policy "
                "(RAT_CAP_POLICY): build it with one (rat-hil sitl "
                "--policy-c DIR, CMake -DRATFW_WITH_POLICY=ON)"
            )
        self._command(CMD_AUTO_ENTER, "AUTO_ENTER")
        self.autonomous = True

    def supervise(self) -> OnboardStep:
        """The next cluster of autonomous mode, with the firmware's state and action.

        Feeds the watchdog (a heartbeat per call); bounded by timeout_s; raises LinkError if
        the firmware left ARMED/RUNNING (e.g. its policy reported a fall) before a cluster.
        """
        self._require_open()
        if not self.autonomous:
            raise RuntimeError("supervise() outside autonomous mode: enter_autonomous() first")
        self.keepalive()
        msg = self._wait(
            lambda m: isinstance(m, lm.ClusterReport),
            "RAT_CLUSTER_STATE",
            armed=True,
            stall_s=self.timeout_s,
        )
        cid, tick = int(msg.cluster_id), int(msg.tick)
        auto = self._wait(
            lambda m: isinstance(m, lm.OnboardAction) and (m.cluster_id, m.tick) == (cid, tick),
            f"RAT_AUTO_ACTION for cluster {cid}",
            stall_s=self.timeout_s,
        )
        self.last_firmware_flags = int(msg.flags)
        flags = int(auto.flags)
        if flags & (AUTO_FALLEN | AUTO_TRAPPED):
            self._armed = False  # the firmware disarmed itself
            self.autonomous = False
        return OnboardStep(
            cluster=self._cluster_state(msg),
            state=np.asarray(auto.state, _F32),
            action=np.asarray(auto.action, _F32),
            flags=flags,
            steps=int(auto.steps),
        )

    def leave_autonomous(self) -> None:
        """Give the actions back to the host (RAT_CMD_AUTO_LEAVE); step() works again.

        Until the host's next action the firmware holds the last on-board action (flagged
        LATE): call step() right away (e.g. a ramp to rest from OnboardStep.action).
        """
        self._require_open()
        self._command(CMD_AUTO_LEAVE, "AUTO_LEAVE")
        self.autonomous = False
        # the firmware may already run cluster (newest seen + 1): never reuse an id
        self._cluster_id = (self._max_cluster_id + 2) & 0xFFFFFFFF

    def disarm(self) -> None:
        """DISARM now (servos off); ends the session: reset() or set_calibration() opens a
        new one."""
        self._require_open()
        self._command(CMD_DISARM, "DISARM")
        self._armed = False
        self.autonomous = False
        self._session_fresh = False

    def idle(self, seconds: float) -> None:
        """Wait this long without an action (a human at the keyboard): heartbeats feed the
        watchdog, and what the firmware sends is received (telemetry, texts, state)."""
        self._require_open()
        deadline = time.monotonic() + seconds
        while True:
            self.keepalive()
            left = deadline - time.monotonic()
            if left <= 0:
                return
            self._poll(min(left, self.stall_s))

    def _exchange(self, action: np.ndarray) -> ClusterState:
        cid = self._cluster_id

        def mine(m: Any) -> bool:
            if not isinstance(m, lm.ClusterReport):
                return False
            if m.cluster_id != cid:
                self.stale_clusters += 1  # free running: the previous action was held
                if int(m.flags) & 1:  # RAT_FLAG_LATE
                    self.late_clusters += 1
                return False
            return True

        act = lm.Action(cluster_id=cid, action=tuple(float(v) for v in action.astype(_F32)))
        frame = self.codec.encode(act)
        self._require_link()
        self.transport.write(frame)

        def recover() -> None:
            """A stall: our action or its cluster state was lost. Send the action again (the
            firmware drops it as repeated if it has it: same cluster id) and ask for the last
            cluster state again (RAT_CMD_RESEND_STATE), so a lost frame costs one stall, not
            the link timeout. Encoded anew, signed or not: the old frame's freshness is older
            than the heartbeat just sent (a replay), and its sequence number would count as
            255 skipped frames. Free running, a stall before the cluster can have closed only
            keeps the watchdog fed: the state of cluster k comes a whole cluster after its
            action (issue 26: every action was sent twice)."""
            self._flush()
            if time.monotonic() - t0 < expect:
                return
            self.resent_actions += 1
            self.transport.write(self.codec.encode(act))
            if self._fw_caps & CAP_RESEND_STATE:
                self._send(lm.Command(command=CMD_RESEND_STATE, param=0))

        t0 = time.monotonic()
        # a cluster state normally comes after one round trip; stalling past that by 30 ms
        # means a swallowed frame, and the flush must come well inside the watchdog period
        stall = self.stall_s if self._rtt is None else max(self.stall_s, self._rtt + 0.03)
        # ... and always well inside the watchdog period, which silence would trip
        wd = int(self._config.watchdog_ticks)
        if wd:
            stall = min(stall, 0.4 * wd / float(self._fw_info.tick_hz))
        # free running, the action waits for the next boundary (up to a tick) and its cluster
        # then runs n_step ticks: only later is its state overdue
        tick_s = 1.0 / float(self._fw_info.tick_hz)
        expect = 0.0 if self.lockstep else (int(self._config.n_step) + 1) * tick_s + stall
        resent = self.resent_actions
        msg = self._wait(
            mine,
            f"RAT_CLUSTER_STATE for cluster {cid}",
            armed=True,
            stall_s=stall,
            on_stall=recover,
        )
        rtt = time.monotonic() - t0
        if self.resent_actions == resent:  # a recovered step says nothing about the link
            self._rtt = (
                rtt if self._rtt is None else 0.8 * self._rtt + 0.2 * min(rtt, 2 * self._rtt)
            )
        self._cluster_id = (cid + 1) & 0xFFFFFFFF
        self.last_firmware_flags = int(msg.flags)
        return self._cluster_state(msg)
