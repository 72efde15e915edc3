"""The session's soft start and control loop (steps 5-6 of rat_hil.deploy.session), and the
telemetry log they write."""

from __future__ import annotations

import dataclasses
import gc
import math
import signal
import sys
import time
from functools import partial

from rat_hil.core.exits import EXIT_OK, EXIT_SAFETY, DeployError
from rat_hil.deploy.control import _ObservedRobot, _stats_ms
from rat_hil.deploy.safety import (
    NEUTRAL_POSE,
)
from rat_hil.deploy.state import SessionState
from rat_hil.robot.capabilities import (
    SoftStarting,
)


class ControlLoop(SessionState):
    """Open the log, arm and hold neutral, then a cluster at a time until a stop."""

    # -- log ----------------------------------------------------------------------------------
    def _open_log(self) -> None:
        from rat_hil.robot.episode import ClusterEpisode

        assert self.link is not None
        # no episode limit: deploy decides when to stop (clusters, safety, a signal), not the env
        self.robot = _ObservedRobot(self.link, self.transport)
        self.env = ClusterEpisode(robot=self.robot, episode_ticks=None)
        if self.opt.log is None:
            return
        import platform

        from rat_hil.core.version import __version__
        from rat_hil.deploy.telemetry import RunRecorder, TelemetryWriter

        contract = getattr(self.controller, "contract", None)
        meta = {
            "argv": sys.argv,
            "host": platform.node(),
            "rat_hil_version": __version__,
            "verb": "deploy",
            "backend": "link",
            "port": self.opt.port,
            "policy": self.report.policy,
            "robot": self.report.robot,
            "timing": dataclasses.asdict(self.env.timing),
            "contract": contract.to_json() if contract is not None else "",
            "safety": dataclasses.asdict(self.safety) if self.safety else {},
            "options": {k: str(v) for k, v in dataclasses.asdict(self.opt).items()},
        }
        self.writer = TelemetryWriter(self.opt.log, metadata=meta, fsync_events=True)
        self.recorder = RunRecorder(self.writer, self.env, realtime=not self.opt.lockstep)
        self.report.log = str(self.opt.log)
        self.writer.event(
            "deploy_start",
            f"{self.report.policy} on {self.opt.port}",
            t=0.0,
            robot=self.report.robot,
        )

    # -- 5. soft start ------------------------------------------------------------------------
    def _soft_start(self) -> None:
        assert self.safety is not None
        settle = self._clusters_of(self.opt.settle_s, self.opt.settle_clusters)
        if isinstance(self.link, SoftStarting):
            self.link.soft_start_clusters = settle  # a firmware: held within reset()
        else:
            self.robot.soft_start_clusters = settle  # type: ignore[union-attr]
        self.report.soft_start_clusters = settle
        self.event("arming", f"arm, hold neutral for {settle} clusters", sync=True)
        if self.recorder is not None:
            # before arming: its event is fsync-ed, which must not delay the first action
            self.recorder.episode_start()
        gc.collect()
        gc.freeze()  # what exists now is never collected: shorter GC pauses in the loop
        self.report.armed = True  # from here on the exit path must disarm
        obs, _ = self.env.reset(seed=self.opt.seed)
        self._obs = obs
        self.last_applied = NEUTRAL_POSE.copy()
        self.event("armed", "soft start done: neutral pose")
        self.pilot.begin(self)
        self.say(f"deploy: armed; neutral for {settle} clusters, then the policy")

    # -- 6. control loop ----------------------------------------------------------------------
    def _control_loop(self) -> None:
        assert self.safety is not None and self.filter is not None and self.fall is not None
        opt = self.opt
        name = self.pilot.name
        next_progress = time.monotonic() + opt.progress_s if opt.progress_s > 0 else math.inf
        obs = self._obs
        while True:
            if opt.clusters is not None and self.report.clusters >= opt.clusters:
                self._finish(EXIT_OK, "clusters", f"ran {self.report.clusters} clusters")
                return
            if self._signal:
                name_sig = "SIGTERM" if self._signal == signal.SIGTERM else "SIGINT"
                self._finish(
                    self._interrupt_code(),
                    "interrupted",
                    f"{name_sig}: ramped to rest and disarmed",
                )
                return
            action, inference_s = self.pilot.act(self, obs)
            self.inference_s.append(inference_s)
            if self.recorder is not None:
                self._log(partial(self.recorder.on_act, obs, action, inference_s, name))
            obs, reward, _, _, info = self.env.step(action)
            t_env = time.perf_counter()
            # state bytes in -> obs and reward built (LinkRobot decode, make_state, reward)
            self.phases["decode_state_reward"].append(t_env - self.robot.state_at)  # type: ignore[union-attr]
            self._obs = obs
            self.cluster_index += 1
            self.report.clusters += 1
            self.report.reward += float(reward)
            self.last_applied = action
            self._account(info)
            if self.recorder is not None:
                self._log(partial(self.recorder.on_cluster, 0, obs, reward, info))
            self._check_log()
            self.pilot.after_step(self)
            why = self.fall(self.robot.last_cluster)  # type: ignore[union-attr]
            self.phases["checks_and_queue_log"].append(time.perf_counter() - t_env)
            if why:
                raise DeployError(EXIT_SAFETY, f"safety stop: {why}", "fall")
            if time.monotonic() >= next_progress:
                next_progress += opt.progress_s
                self._defer(self._progress)  # not between this state and the next action

    def _progress(self) -> None:
        lat = _stats_ms(self._latency[-200:])
        x = self.report.forward_distance_m
        total = f"/{self.opt.clusters}" if self.opt.clusters is not None else ""
        self.say(
            f"deploy: cluster {self.report.clusters}{total}"
            + (f"  x {x:+.3f} m" if x is not None else "")
            + f"  state->action p99 {lat['p99_ms']} ms  misses {self._misses}"
            + (f"  late {self.health.late_clusters}" if self.health is not None else "")
        )
