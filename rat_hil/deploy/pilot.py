"""Where the control session's actions come from: a pilot per run (docs/deploy.md, "The session").

The session (rat_hil.deploy.session.DeploySession) owns the phases every run shares: the checks, the
soft start, the control loop with its tilt/fall stops, deadline accounting and telemetry,
the exit ramp, the report, the exit codes and the signals. Each cluster it asks its pilot
for the action the robot holds next; what differs between runs is only that answer:

- HostPilot: the host's policy (ONNX, or the open-loop trot) on the state s_t, through the
  safety filter (`rat-hil deploy`);
- OnboardPilot: the firmware's on-board policy (autonomous mode): the host sends no actions,
  it reports the one the firmware computed, checks it in the shadow (onnxruntime on the
  firmware's own state) and feeds the watchdog (`python -m rat_hil.deploy.supervise`).

A pilot is called with the session, typed as what it may use of it (PilotSession: this module
must not import rat_hil.deploy.session); the robot's parts it needs are the robot interface's
(rat_hil.robot.capabilities.Autonomous).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from rat_hil.core.config import N_SERVOS
from rat_hil.core.exits import EXIT_CONTRACT, EXIT_SAFETY, EXIT_USAGE, DeployError
from rat_hil.deploy.safety import engage_weight
from rat_hil.protocol import AUTO_FALLEN, AUTO_NAN_ACTION, AUTO_TRAPPED, policy_id
from rat_hil.robot.base import Robot, RobotInfo
from rat_hil.robot.capabilities import Autonomous, FirmwareRefused

#: the policy runs on the neutral state before arming (warm caches: the first action is on time)
WARM_UP_INFERENCES = 20


class PilotSession(Protocol):
    """What a pilot may use of the control session (rat_hil.deploy.session.DeploySession)."""

    opt: Any  # DeployOptions (its policy, gait, lockstep, engage_s, clusters, port)
    report: Any  # DeployReport (policy, warnings, onboard)
    say: Callable[[str], None]
    link: Robot | None  # the robot
    robot: Any  # the robot as the env steps it (last_cluster; stepper: who steps it)
    controller: Any  # the policy the session logs, if any (set in check)
    policy_contract: Any  # the policy file's contract (load_file), if it has one
    safety: Any  # SafetyConfig (after step 4)
    filter: Any  # SafetyFilter
    last_applied: np.ndarray  # the action the robot holds now (the exit ramp starts there)
    cluster_index: int  # clusters stepped since arming (the log's cluster index)
    inference_s: list[float]
    phases: dict[str, list[float]]

    def event(self, kind: str, message: str = "", *, sync: bool = False, **data: Any) -> None: ...


class Pilot(Protocol):
    """What the session asks of the source of its actions, in the order it asks."""

    name: str

    def load_file(self, s: PilotSession) -> None:
        """Step 1, before the port opens: read and check the policy file, if any."""

    def check(self, s: PilotSession, info: RobotInfo) -> None:
        """Step 4, before arming: refuse what does not fit the robot; sets s.controller."""

    def dry_run(self, s: PilotSession) -> None: ...

    def warm_up(self, s: PilotSession) -> None:
        """Before arming: what must not cost time in the first cluster."""

    def begin(self, s: PilotSession) -> None:
        """Armed and at the neutral pose: take over (the first act() follows)."""

    def act(self, s: PilotSession, obs: np.ndarray) -> tuple[np.ndarray, float]:
        """The action the robot holds in the next cluster and the inference time (s)."""

    def after_step(self, s: PilotSession) -> None:
        """The cluster of the last act() is in (s.robot.last_cluster); may raise a stop."""

    def end(self, s: PilotSession) -> bool:
        """Before the exit ramp: hand the actions back to the host; False if the robot cannot
        be ramped (the firmware disarmed itself)."""

    def summarise(self, s: PilotSession) -> None:
        """Add the pilot's own results to s.report."""


class HostPilot:
    """The host's policy (or the open-loop trot) through the safety filter."""

    def __init__(self) -> None:
        self.name = "policy"

    def load_file(self, s: PilotSession) -> None:
        from rat_hil.policy.runtime import OnnxPolicy, PolicyLoadError

        if s.opt.gait:
            if s.opt.policy is not None:
                raise DeployError(EXIT_USAGE, "give a policy file or --gait, not both", "usage")
            s.report.policy = "open-loop-trot"
            return
        if s.opt.policy is None:
            raise DeployError(EXIT_USAGE, "give a policy file (policy.onnx) or --gait", "usage")
        s.report.policy = str(s.opt.policy)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # a missing contract is judged in step 4
                # signature, dtype, a readable contract and a test inference, no port yet
                policy = OnnxPolicy(s.opt.policy)
                policy.check_inference()
            s.policy_contract = policy.contract
        except PolicyLoadError as exc:
            raise DeployError(EXIT_USAGE, f"refused before arming: {exc}", "bad policy") from exc

    def check(self, s: PilotSession, info: RobotInfo) -> None:
        from rat_hil.core.contract import ContractMismatch
        from rat_hil.core.history import supported_history
        from rat_hil.policy.runtime import GaitController, PolicyLoadError, load_policy_for_robot

        if s.opt.gait:
            s.controller = GaitController(info.n_step / info.tick_hz)
        else:
            try:
                with warnings.catch_warnings(record=True) as caught:
                    warnings.simplefilter("always")
                    # OnnxPolicy's ring feeds a history: begin() starts it, act() fills it
                    s.controller = load_policy_for_robot(
                        s.opt.policy, info, force=s.opt.force, history=supported_history()
                    )
                for w in caught:
                    s.report.warnings.append(str(w.message))
                    s.say(f"warning: {w.message}")
            except ContractMismatch as exc:
                raise DeployError(
                    EXIT_CONTRACT, f"refused before arming: {exc}", "contract mismatch"
                ) from exc
            except PolicyLoadError as exc:
                raise DeployError(
                    EXIT_USAGE, f"refused before arming: {exc}", "bad policy"
                ) from exc
            self._warn_scene(s, info)
        self.name = getattr(s.controller, "name", type(s.controller).__name__)

    @staticmethod
    def _warn_scene(s: PilotSession, info: RobotInfo) -> None:
        """A policy may run on another scene than its training one (a warning, not a refusal:
        trying a policy elsewhere is legitimate); only a SITL reports its scene."""
        contract = getattr(s.controller, "contract", None)
        trained = contract.terrain if contract is not None else ""
        if not (trained and info.scene) or trained == info.scene:
            return
        text = (
            f"the policy was trained on {trained}, the SITL runs {info.scene}: expect "
            f"other results than its evaluation (`rat-hil sitl --terrain {trained}` matches it)"
        )
        s.report.warnings.append(text)
        s.say(f"warning: {text}")

    def dry_run(self, s: PilotSession) -> None:
        from rat_hil.policy.runtime import neutral_state

        # a few inferences on states the robot could report: the graph runs and its timing
        rng = np.random.default_rng(0)
        zero = neutral_state()
        for i in range(50):
            x = zero if i == 0 else zero + rng.normal(0, 0.3, zero.shape).astype(np.float32)
            t0 = time.perf_counter()
            a = np.asarray(s.controller.act_raw(x), np.float64)
            s.inference_s.append(time.perf_counter() - t0)
            if a.shape != (N_SERVOS,):
                raise DeployError(EXIT_USAGE, f"policy returned shape {a.shape}", "bad policy")
        s.say("deploy: dry run: handshake, version, contract and inference OK; not armed")

    def warm_up(self, s: PilotSession) -> None:
        """Run the policy on the neutral state before arming: a first inference allocates
        (onnxruntime's arena, numpy paths) and took longer than the one tick a free-running
        firmware leaves for the first action, which then came late (docs/timing.md)."""
        from rat_hil.policy.runtime import neutral_state

        zero = neutral_state()
        for _ in range(WARM_UP_INFERENCES):
            a = np.asarray(s.controller.act(zero), np.float64)
        if a.shape != (N_SERVOS,):
            raise DeployError(EXIT_USAGE, f"policy returned shape {a.shape}", "bad policy")
        s.controller.reset()

    def begin(self, s: PilotSession) -> None:
        opt = s.opt
        self._engage_n = s.safety.seconds_to_clusters(opt.engage_s) if opt.engage_s > 0 else 0
        # the episode starts at the state after the soft start, as a training episode at its
        # reset state: a history ring is filled with it at the first act(), one push a cluster
        s.controller.reset()

    def act(self, s: PilotSession, obs: np.ndarray) -> tuple[np.ndarray, float]:
        t0 = time.perf_counter()
        raw = np.asarray(s.controller.act_raw(obs), np.float64).reshape(-1)
        t_act = time.perf_counter()
        k = s.report.clusters + 1
        result = s.filter(raw, s.last_applied, engage_weight(k, self._engage_n))
        if result.nan_stop:
            raise DeployError(
                EXIT_SAFETY,
                f"safety stop: the policy returned non-finite or far out-of-range actions "
                f"(|a| > {s.safety.wild_limit:g}) for {s.filter.nan_streak} clusters in a row",
                "nan",
            )
        if result.events:
            s.event(
                "safety",
                ",".join(sorted(result.events)),
                cluster=s.cluster_index + 1,
                raw=raw,
                applied=result.action,
            )
        s.phases["safety_filter"].append(time.perf_counter() - t_act)
        return result.action, t_act - t0

    def after_step(self, s: PilotSession) -> None:
        pass

    def end(self, s: PilotSession) -> bool:
        return True

    def summarise(self, s: PilotSession) -> None:
        pass


class _Shadow:
    """onnxruntime and the host's state building, next to the firmware's."""

    def __init__(self, policy_path: Path, info: RobotInfo) -> None:
        from rat_hil.core.config import RewardConfig, TimingConfig
        from rat_hil.core.history import supported_history
        from rat_hil.core.reward import Reward
        from rat_hil.policy.runtime import load_policy_for_robot

        # refuses a mismatch; its ring is fed the firmware's own states, one per step
        self.policy = load_policy_for_robot(policy_path, info, history=supported_history())
        contract = self.policy.contract
        reward = dict(contract.reward) if contract is not None and contract.reward else {}
        if "u_dir" in reward:
            reward["u_dir"] = tuple(reward["u_dir"])
        timing = TimingConfig(info.tick_hz, info.n_step, info.obs_mode)
        self.reward = Reward(RewardConfig(**reward), timing)
        self.executed = np.zeros(N_SERVOS)  # a_t of the cluster being reported
        self.before = np.zeros(N_SERVOS)
        self.first = True
        self.action_diff = 0.0
        self.state_diff = 0.0
        #: on-board steps whose action was not compared: a lost report leaves a hole in the
        #: host's copy of the firmware's history ring until K more states have passed
        self.unchecked = 0
        self._steps = 0  # the firmware's step count of the last report
        self._blind = 0  # steps left before the host's ring is the firmware's again

    def begin(self) -> None:
        """Autonomous mode starts an episode on board: the host's ring restarts with it."""
        self.policy.reset()
        self._steps = self._blind = 0
        self.first = True

    def check(self, step: Any) -> None:
        from rat_hil.core.state import make_state

        ring = self.policy.history
        if ring is not None and int(step.steps) != self._steps + 1:
            self._blind = ring.length
        self._steps = int(step.steps)
        ort = np.asarray(self.policy.act(step.state), np.float64)
        if self._blind:
            self._blind -= 1
            self.unchecked += 1
        else:
            self.action_diff = max(self.action_diff, float(np.abs(ort - step.action).max()))
        # the firmware's reward entry of its reset cluster is 0 (no action before it)
        r = 0.0 if self.first else self.reward(step.cluster, self.executed, self.before).total
        host = make_state(self.executed, r, step.cluster)
        self.state_diff = max(self.state_diff, float(np.abs(host - step.state).max()))
        self.before, self.executed = self.executed, np.asarray(step.action, np.float64)
        self.first = False


class OnboardPilot:
    """The firmware's on-board policy (autonomous mode, RAT_CMD_AUTO_ENTER) under supervision.

    policy: the ONNX file the firmware's policy was generated from, or None. With it the run
    refuses a firmware whose policy id differs (the first 16 hex digits of the file's SHA-256)
    or whose configuration does not fit the contract, and checks every step in the shadow:
    onnxruntime on the firmware's own state s_t against the on-board action, and the state
    the host builds from the cluster state against the firmware's.
    steps: if a list, every OnboardStep is appended to it (tests, analysis).
    """

    name = "onboard"

    def __init__(self, policy: str | Path | None = None, steps: list[Any] | None = None) -> None:
        self.policy = Path(policy) if policy is not None else None
        self.steps = steps
        self.shadow: _Shadow | None = None
        self.policy_id = ""  # the firmware's (RAT_INFO)
        self.policy_file_id = ""
        self.last: np.ndarray = np.zeros(N_SERVOS)  # the on-board action held next
        self.step: Any = None  # the newest OnboardStep
        self.disarmed = ""  # "fallen"/"trapped": the firmware disarmed itself
        self.counts = {"fallen": 0, "trapped": 0, "nan_action": 0}
        self.forward_distance_m: float | None = None  # at the last on-board cluster (SITL)
        self._robot: Autonomous | None = None

    def load_file(self, s: PilotSession) -> None:
        if s.opt.gait:
            raise DeployError(EXIT_USAGE, "the on-board policy runs, not the trot", "usage")
        s.report.policy = "onboard" + (f" ({self.policy})" if self.policy is not None else "")
        if self.policy is not None:
            if not self.policy.is_file():
                raise DeployError(
                    EXIT_USAGE,
                    f"refused before arming: no policy file {str(self.policy)!r}",
                    "bad policy",
                )
            self.policy_file_id = policy_id(self.policy)
            s.policy_contract = self._read_contract()

    def _read_contract(self) -> Any:
        """The file's contract: the firmware is configured for its observation mode in step
        3, as for a host policy (an estimated-state policy needs the estimator's states)."""
        from rat_hil.policy.runtime import OnnxPolicy, PolicyLoadError

        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # a missing contract is judged in step 4
                return OnnxPolicy(self.policy).contract  # type: ignore[arg-type]
        except PolicyLoadError as exc:
            raise DeployError(EXIT_USAGE, f"refused before arming: {exc}", "bad policy") from exc

    def check(self, s: PilotSession, info: RobotInfo) -> None:
        from rat_hil.policy.runtime import PolicyLoadError

        robot = s.link
        self.policy_id = str(robot.policy_id) if isinstance(robot, Autonomous) else ""
        if "policy" not in info.capabilities or not isinstance(robot, Autonomous):
            raise DeployError(
                EXIT_CONTRACT,
                "refused before arming: the firmware has no on-board policy (RAT_CAP_POLICY)",
                "refused",
            )
        if s.opt.lockstep:
            raise DeployError(
                EXIT_USAGE,
                "the on-board policy needs free running (the "
                "firmware's clock paces it), not lockstep",
                "usage",
            )
        if self.policy is None:
            return
        if self.policy_file_id != self.policy_id:
            raise DeployError(
                EXIT_CONTRACT,
                f"refused before arming: the firmware's on-board policy is "
                f"{self.policy_id or '(none)'}, {self.policy} is {self.policy_file_id}: not "
                "the same policy",
                "refused",
            )
        try:
            self.shadow = _Shadow(self.policy, info)
        except PolicyLoadError as exc:  # (ContractMismatch is one)
            raise DeployError(
                EXIT_CONTRACT, f"refused before arming: {exc}", "contract mismatch"
            ) from exc
        s.controller = self.shadow.policy

    def dry_run(self, s: PilotSession) -> None:
        s.say("supervise: dry run: handshake, version and on-board policy id OK; not armed")

    def warm_up(self, s: PilotSession) -> None:
        if self.shadow is not None:  # off the watchdog's path: the first check is not slow
            from rat_hil.policy.runtime import neutral_state

            self.shadow.policy.act(neutral_state())

    def begin(self, s: PilotSession) -> None:
        assert isinstance(s.link, Autonomous)  # (check() refused any other)
        self._robot = s.link
        try:
            s.link.enter_autonomous()  # the next cluster is the policy's neutral reset cluster
        except FirmwareRefused as exc:  # its policy does not fit the configuration: as step 4
            raise DeployError(
                EXIT_CONTRACT, f"the firmware refused autonomous mode: {exc}", "refused"
            ) from exc
        self.last = np.zeros(N_SERVOS)
        if self.shadow is not None:
            self.shadow.begin()
        s.robot.stepper = self._supervise

    def _supervise(self, action: np.ndarray) -> Any:
        """The session's robot step in autonomous mode: the host sends no action (`action`
        is the on-board one the firmware holds); a heartbeat feeds the watchdog."""
        del action
        self.step = s = self._robot.supervise()
        if self.steps is not None:
            self.steps.append(s)
        return s.cluster

    def act(self, s: PilotSession, obs: np.ndarray) -> tuple[np.ndarray, float]:
        return self.last, 0.0

    def after_step(self, s: PilotSession) -> None:
        step = self.step
        if self.shadow is not None:
            self.shadow.check(step)
        truth = step.cluster.truth
        if "forward_distance" in truth:
            self.forward_distance_m = float(truth["forward_distance"])
        self.counts["nan_action"] += bool(step.flags & AUTO_NAN_ACTION)
        if step.flags & (AUTO_FALLEN | AUTO_TRAPPED):
            kind = "fallen" if step.flags & AUTO_FALLEN else "trapped"
            self.counts[kind] += 1
            self.disarmed = kind
            raise DeployError(
                EXIT_SAFETY,
                f"safety stop: the on-board policy reported {kind}: the firmware disarmed",
                kind,
            )
        a = np.asarray(step.action, np.float64)
        # the action the firmware holds next (a non-finite one it replaced: NAN_ACTION)
        self.last = np.where(np.isfinite(a), np.clip(a, -1.0, 1.0), self.last)

    def end(self, s: PilotSession) -> bool:
        s.robot.stepper = None
        if self.disarmed:
            return False
        if isinstance(s.link, Autonomous) and s.link.autonomous:
            s.link.leave_autonomous()  # the firmware holds the last on-board action until...
            s.last_applied = self.last  # ...the exit ramp's first action, from that one
        return True

    def summarise(self, s: PilotSession) -> None:
        s.report.onboard = {
            "policy_id": self.policy_id,
            "policy_file_id": self.policy_file_id,
            "auto_flags": dict(self.counts),
            "forward_distance_m": self.forward_distance_m,
            "onboard_vs_onnxruntime": self.shadow.action_diff if self.shadow else None,
            "state_vs_host": self.shadow.state_diff if self.shadow else None,
            "unchecked_steps": self.shadow.unchecked if self.shadow else None,
        }
