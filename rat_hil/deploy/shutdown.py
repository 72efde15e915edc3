"""The session's exit (step 7 of rat_hil.deploy.session): the exit ramp, the firmware's counters,
disarm and close, the report and the end of the log."""

from __future__ import annotations

import gc
import math
from functools import partial

from rat_hil.core.exits import EXIT_INTERRUPTED, EXIT_LINK_LOST, EXIT_OK
from rat_hil.deploy.control import _ImmediateDisarm, _stats_ms
from rat_hil.deploy.safety import (
    REST_POSE,
    ramp,
)
from rat_hil.deploy.state import SessionState, rep_reason
from rat_hil.robot.capabilities import (
    LinkError,
)


class Shutdown(SessionState):
    """On every exit: ramp to rest (if the link and the pilot allow), disarm, report."""

    def _shutdown(self) -> None:
        rep = self.report
        link_ok = rep.exit_code not in (EXIT_LINK_LOST,)
        try:
            if rep.armed and link_ok and not self._immediate and self.pilot.end(self):
                self._exit_ramp()
        except _ImmediateDisarm:
            self.event("immediate_disarm", "second Ctrl-C during the exit ramp", sync=False)
            if rep.termination in ("clusters", "interrupted"):
                rep.termination = "immediate_disarm"
                rep.exit_code = EXIT_INTERRUPTED
        except LinkError as exc:
            self.event("link_lost", f"during the exit ramp: {exc}")
            if rep.exit_code == EXIT_OK:
                rep.exit_code, rep.termination, rep.message = EXIT_LINK_LOST, "link_lost", str(exc)
        except Exception as exc:  # noqa: BLE001 - never skip the disarm below
            self.event("error", f"exit ramp: {type(exc).__name__}: {exc}")
        self._cleanup = True
        gc.unfreeze()
        self._drain()
        self._firmware_status(link_ok and not self._immediate)
        self._disarm_and_close()
        self._summarise()
        self._close_log()

    def _exit_ramp(self) -> None:
        assert self.safety is not None
        start = self.last_applied
        n = self._clusters_of(self.opt.ramp_s, self.opt.ramp_clusters)
        self.event(
            "exit_ramp",
            f"{rep_reason(self.report)}: ramp to the rest pose",
            sync=True,
            start=start,
            rest=REST_POSE,
        )
        obs = self._obs
        for action in ramp(start, REST_POSE, n, self.safety.max_delta_per_cluster):
            if self.recorder is not None:
                self._log(partial(self.recorder.on_act, obs, action, 0.0, "exit-ramp"))
            obs, reward, _, _, info = self.env.step(action)
            self.cluster_index += 1
            self.report.ramp_clusters += 1
            self.last_applied = action
            self._account(info)
            if self.recorder is not None:
                self._log(partial(self.recorder.on_cluster, 0, obs, reward, info))

    def _firmware_status(self, ask: bool) -> None:
        if not ask or self.health is None or self._status0 is None:
            return
        try:
            s1 = self.health.request_status()
        except LinkError:
            return
        s0 = self._status0
        keys = (
            "rx_frames",
            "rx_errors",
            "seq_skipped",
            "seq_repeated",
            "late_clusters",
            "rejected_actions",
            "tx_dropped",
            "watchdog_trips",
            "repeated_actions",
            # what the firmware refused from anyone but this session's host
            "rx_unsigned",
            "rx_bad_signature",
            "rx_replayed",
            "rx_foreign",
            "no_session",
            "unsigned_stops",
            "rate_limited",
            "rx_future",
        )
        self.report.firmware = {k: int(getattr(s1, k)) - int(getattr(s0, k)) for k in keys}

    def _disarm_and_close(self) -> None:
        link = self.link
        if link is None:  # (the port did not open: nothing to close)
            return
        try:
            link.close()  # DISARM with a bounded ack wait (best effort), then close the port
            if self.report.armed:
                self.event("disarmed", "DISARM sent, port closed", sync=True)
        except Exception as exc:  # noqa: BLE001
            self.event("error", f"disarm: {type(exc).__name__}: {exc}")

    def _summarise(self) -> None:
        rep = self.report
        self.pilot.summarise(self)
        if self.filter is not None:
            rep.safety = dict(self.filter.counts)
        if self.fall is not None and rep.armed:
            rep.max_tilt_deg = round(self.fall.max_tilt_deg, 2)
        rep.events = dict(self._events)
        cfg = self.safety
        tick_s = (1.0 / cfg.tick_hz) if cfg else math.nan
        cluster_s = cfg.cluster_s if cfg else math.nan
        lat = [v for v in self._latency if math.isfinite(v)]
        rep.timing = {
            "state_to_action": _stats_ms(self._latency),
            "inference": _stats_ms(self.inference_s),
            "phases": {k: _stats_ms(v) for k, v in self.phases.items()},
            # the telemetry written while waiting for the next cluster state (not in latency)
            "telemetry_in_wait": _stats_ms(self.transport.pending_s if self.transport else []),
            "roundtrip": _stats_ms(self._roundtrip),
            "deadline_ms": round(cfg.deadline_s * 1e3, 3) if cfg else None,
            "deadline_misses": self._misses,
            "tick_budget_ms": round(tick_s * 1e3, 3),
            "cluster_budget_ms": round(cluster_s * 1e3, 3),
            "over_tick_budget": sum(v > tick_s for v in lat),
            "over_cluster_budget": sum(v > cluster_s for v in lat),
            "late_clusters": self.health.late_clusters if self.health is not None else 0,
            "stale_clusters": self.health.stale_clusters if self.health is not None else 0,
            "lockstep": self.opt.lockstep,
        }

    def _close_log(self) -> None:
        w = self.writer
        if w is None:
            return
        try:
            self._drain()
            t = self.cluster_index * self.env.timing.cluster_s
            rep = self.report
            if self.recorder is not None and rep.armed:
                self.recorder.episode_end(
                    {
                        "termination": rep.termination,
                        "clusters": rep.clusters,
                        "ramp_clusters": rep.ramp_clusters,
                        "exit_code": rep.exit_code,
                        "forward_distance_m": rep.forward_distance_m,
                    }
                )
            w.event(
                "deploy_end",
                f"{self.report.termination}: {self.report.message}",
                t=t,
                summary=self.report.as_dict(),
            )
            w.close()
        except Exception:  # noqa: BLE001 - the log must never hide the real outcome
            pass
