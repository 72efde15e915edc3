"""The control session's shared state (rat_hil.deploy.session.DeploySession is these parts put
together: deploy_parts.checks, .loop, .shutdown over this)."""

from __future__ import annotations

import math
import signal
import sys
import time
from collections.abc import Callable
from functools import partial
from typing import Any

from rat_hil.core.exits import EXIT_ERROR, EXIT_INTERRUPTED, EXIT_TERMINATED, DeployError
from rat_hil.deploy.control import DeployReport, _ObservedRobot
from rat_hil.deploy.options import DeployOptions
from rat_hil.deploy.pilot import HostPilot, Pilot
from rat_hil.deploy.safety import (
    NEUTRAL_POSE,
    FallDetector,
    SafetyConfig,
    SafetyFilter,
)
from rat_hil.robot.base import LinkHealth, Robot
from rat_hil.robot.capabilities import (
    WireTiming,
)


def rep_reason(rep: DeployReport) -> str:
    return rep.termination or "end"


class SessionState:
    """The session's state, and what every phase uses: events and the deferred telemetry, the
    first termination, deadline accounting, seconds in clusters."""

    def __init__(
        self,
        options: DeployOptions,
        say: Callable[[str], None] | None = None,
        robot: Robot | None = None,
        pilot: Pilot | None = None,
    ) -> None:
        self.opt = options
        self.pilot: Pilot = pilot if pilot is not None else HostPilot()
        self._given = robot
        self.health: LinkHealth | None = None
        self.say = say or (lambda text: print(text, file=sys.stderr, flush=True))
        self.report = DeployReport(port=options.port, dry_run=options.dry_run)
        self.controller: Any = None
        self.transport: WireTiming | None = None  # the robot's wire clock, if it has one
        self.link: Robot | None = None  # the robot (the port's unless one was given)
        self.robot: _ObservedRobot | None = None
        self.env: Any = None
        self.writer: Any = None
        self.recorder: Any = None
        self.safety: SafetyConfig | None = None
        self.filter: SafetyFilter | None = None
        self.fall: FallDetector | None = None
        self._signal: int = 0  # first SIGINT/SIGTERM received
        self._immediate = False
        self._cleanup = False
        self.policy_contract: Any = None  # the policy file's contract (step 1), if it has one
        self._obs: Any = None
        self._old_handlers: dict[int, Any] = {}
        self.last_applied = NEUTRAL_POSE.copy()
        self.cluster_index = 0  # clusters stepped since arming (control + ramp): the log's index
        self._latency: list[float] = []
        self.inference_s: list[float] = []
        self._roundtrip: list[float] = []
        self._misses = 0
        #: where the host's time between a cluster state and the next action goes
        self.phases: dict[str, list[float]] = {
            "decode_state_reward": [],
            "checks_and_queue_log": [],
            "safety_filter": [],
        }
        self._events: dict[str, int] = {}
        self._status0: Any = None
        self._t0 = time.monotonic()

    # the private names a pilot used before rat_hil.deploy.pilot.PilotSession named them (identify's
    # ExcitationPilot still does): the same fields
    @property
    def _last_applied(self) -> Any:
        return self.last_applied

    @_last_applied.setter
    def _last_applied(self, action: Any) -> None:
        self.last_applied = action

    @property
    def _k(self) -> int:
        return self.cluster_index

    def _event(self, kind: str, message: str = "", *, sync: bool = False, **data: Any) -> None:
        self.event(kind, message, sync=sync, **data)

    def _interrupt_code(self) -> int:
        return EXIT_TERMINATED if self._signal == signal.SIGTERM else EXIT_INTERRUPTED

    def _on_firmware_text(self, text: str) -> None:
        self.event("firmware_text", text)

    def event(self, kind: str, message: str = "", *, sync: bool = False, **data: Any) -> None:
        """Count an event and log it; sync=True writes it now, flushed and fsync-ed (after
        the deferred log work, to keep the order), else with the next cluster's log work."""
        self._count(kind)
        if self.writer is None:
            return
        t = self.cluster_index * self.env.timing.cluster_s
        if sync:
            self._drain()
            self.writer.event(kind, message, t=t, **data)
        else:
            msg = {"kind": kind, "message": message, "data": data}
            self._log(partial(self.writer.write, "/event", msg, t))

    def _log(self, work: Callable[[], Any]) -> None:
        """Telemetry work, done while waiting for the next cluster state (TimedTransport)."""
        if self.writer is not None:
            self._defer(work)

    def _defer(self, work: Callable[[], Any]) -> None:
        """Work that is not on the way from a cluster state to the next action (telemetry,
        progress lines): done while waiting for the next cluster state."""
        if self.transport is None:
            work()
        else:
            self.transport.pending.append(work)

    def _drain(self) -> None:
        """Do the deferred telemetry work now (before phase events, at the end)."""
        if self.transport is not None:
            self.transport.run_pending()

    def _check_log(self) -> None:
        err = self.transport.pending_error if self.transport is not None else None
        if err is not None:
            self.transport.pending_error = None  # type: ignore[union-attr]
            raise DeployError(
                EXIT_ERROR, f"telemetry log failed: {type(err).__name__}: {err}", "error"
            )

    def _count(self, kind: str) -> None:
        self._events[kind] = self._events.get(kind, 0) + 1

    def _clusters_of(self, seconds: float, clusters: int | None) -> int:
        assert self.safety is not None
        if clusters is not None:
            return max(1, clusters)
        return self.safety.seconds_to_clusters(seconds) if seconds > 0 else 1

    def _account(self, info: dict[str, Any]) -> None:
        """Deadline accounting of the cluster just stepped."""
        assert self.robot is not None and self.safety is not None
        lat = self.robot.latency_s
        self._latency.append(lat)
        self._roundtrip.append(self.robot.roundtrip_s)
        if "forward_distance_m" in info:
            self.report.forward_distance_m = float(info["forward_distance_m"])
        if math.isfinite(lat) and lat > self.safety.deadline_s:
            self._misses += 1
            self.event(
                "deadline_miss",
                f"state -> action {lat * 1e3:.2f} ms",
                cluster=self.cluster_index,
                latency_s=lat,
            )

    def _finish(self, code: int, termination: str, message: str) -> None:
        """Record the first termination (later ones, e.g. from the exit ramp, do not win)."""
        rep = self.report
        if rep.termination:
            return
        rep.exit_code, rep.termination, rep.message = code, termination, message
