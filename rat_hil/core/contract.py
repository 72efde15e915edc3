"""The policy contract: what a policy assumes about the robot, stored in its ONNX file.

A policy is only meaningful on a robot that builds the same state s_t (eq. 6) with the same
cluster length, observation mode and tick rate, and that maps actions to servo angles with the
same scale. The contract records those assumptions at export time, next to where the policy
came from (training command, code revision, seed, evaluation result). Loading a policy for a
robot checks the contract against the robot's RobotInfo and refuses a mismatch before
anything is armed (docs/policy-contract.md).

Storage: one JSON document under the ONNX metadata_props key ``rat_hil.contract`` (the
source of truth), plus flat, human-readable keys (n_step, tick_hz, ...) for tools such as
Netron or `python -c "import onnx; ..."`. Files written by the first minimal exporter (which
stored the string ``rat-hil-policy/0`` under that key and the values as flat keys) are read as
schema 0. Runtime code: numpy-free and torch-free on purpose.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rat_hil.core.config import N_SERVOS, RewardConfig
from rat_hil.core.state import OBS_LAYOUT

if TYPE_CHECKING:
    from rat_hil.robot.base import RobotInfo


class PolicyLoadError(Exception):
    """An ONNX policy that cannot be used (missing, corrupt, wrong shape or contract)."""


#: metadata_props key of the JSON contract.
CONTRACT_KEY = "rat_hil.contract"
#: Current schema; bump when a field changes meaning.
SCHEMA = "rat-hil-policy/1"
#: The schema of a policy with a history input (the `history` field, issue 29): a runtime
#: that knows only SCHEMA refuses it as newer instead of running it without its history.
SCHEMA_HISTORY = "rat-hil-policy/2"
#: What the first exporter wrote under CONTRACT_KEY (flat keys only).
SCHEMA_V0 = "rat-hil-policy/0"

#: Action a in [-1, 1] -> servo angle q = a * pi/2 (paper eq. 1).
ACTION_SCALE_RAD = math.pi / 2

#: Units of the raw state entries, per group of OBS_LAYOUT names (the policy's inputs are raw;
#: any normalisation is inside the graph).
OBS_UNITS = {
    "action": "normalised servo angle in [-1, 1] (q = a * action_scale_rad)",
    "reward": "reward of the previous cluster (eq. 7), dimensionless",
    "vel": "m/s, trunk frame, cluster mean",
    "gyro": "rad/s, trunk frame, cluster mean",
    "quat": "unit quaternion (w, x, y, z), cluster mean, not renormalised",
    "contact": "0/1, OR over the cluster's ticks",
}

#: Absolute tolerance when comparing tick rates (floats from JSON and from firmware).
TICK_HZ_TOL = 1e-6

#: Sources of observed quantities. "twin:*" exist only on the twin (SimRobot) and in the SITL
#: (which feeds the twin's velocimeter and pose into the firmware's sensor sample); a robot
#: has an IMU, foot sensors and, with RAT_CAP_ESTIMATOR, the on-board estimator.
SRC_VELOCIMETER = "twin:velocimeter"
SRC_TRUE_POSE = "twin:pose"
SRC_TWIN_GYRO = "twin:gyro"  # the exact gyro (no noise, no bias): the paper's observation
SRC_FOOT = "foot_sensor"
PRIVILEGED_SOURCES = frozenset({SRC_VELOCIMETER, SRC_TRUE_POSE, SRC_TWIN_GYRO})


def estimator_source(what: str = "") -> str:
    from rat_hil.core.config import ESTIMATOR_ID

    return f"estimator:{ESTIMATOR_ID}" + (f":{what}" if what else "")


def default_obs_sources(obs_mode: str) -> dict[str, str]:
    """Where each observed group comes from in an observation mode (and for contracts that
    predate obs_sources: they were all trained on the twin's privileged sensors)."""
    if obs_mode == "estimated":
        est = estimator_source()
        return {
            "vel": est,
            "gyro": est,
            "quat": estimator_source("heading_relative"),
            "contact": SRC_FOOT,
            "reward": est,
        }
    return {
        "vel": SRC_VELOCIMETER,
        "gyro": SRC_TWIN_GYRO,
        "quat": SRC_TRUE_POSE,
        "contact": SRC_FOOT,
        "reward": SRC_VELOCIMETER,
    }


def robot_sources(info: RobotInfo) -> frozenset[str]:
    """The sources a robot can provide (RobotInfo.backend and capabilities)."""
    out = {SRC_FOOT}
    if info.backend == "sim" or "sitl" in info.capabilities:
        out |= PRIVILEGED_SOURCES
    if info.backend == "sim" or "estimator" in info.capabilities:
        out |= {estimator_source(), estimator_source("heading_relative")}
    return frozenset(out)


class ContractMismatch(PolicyLoadError):
    """The policy was made for a robot that differs from this one; it must not be armed."""

    def __init__(self, problems: Sequence[str], policy: str = "") -> None:
        self.problems = list(problems)
        head = f"policy {policy} does not fit this robot" if policy else "policy contract mismatch"
        super().__init__(head + ":\n  - " + "\n  - ".join(self.problems))


def default_obs_layout() -> tuple[str, ...]:
    return OBS_LAYOUT


@dataclass(frozen=True)
class PolicyContract:
    """Everything a robot must agree with before it runs a policy, and the policy's origin."""

    obs_layout: tuple[str, ...]
    n_step: int
    obs_mode: str
    tick_hz: float
    n_servos: int = N_SERVOS
    action_scale_rad: float = ACTION_SCALE_RAD
    action_clip: tuple[float, float] = (-1.0, 1.0)
    #: "baked_in": the graph takes the raw state and normalises it itself (obs_mean/obs_std
    #: are then informational); "none": the graph takes the raw state and never normalises.
    obs_normalisation: str = "baked_in"
    obs_mean: tuple[float, ...] | None = None
    obs_std: tuple[float, ...] | None = None
    obs_clip: float | None = None
    reward: dict[str, Any] = field(default_factory=dict)
    #: the scene (mujoco_twin.SCENES) the policy was trained on; "" when unknown (old files).
    #: Not checked against the robot (a policy may be tried on another scene); run/evaluate
    #: default to it and deploy warns when the SITL reports another one.
    terrain: str = ""
    training_command: str = ""
    code_revision: str = ""
    seed: int | None = None
    evaluation: dict[str, Any] | None = None
    input_name: str = "state"
    output_name: str = "action"
    opset: int | None = None
    #: group of OBS_UNITS -> where it comes from (default_obs_sources); None: older contracts,
    #: read as default_obs_sources(obs_mode)
    obs_sources: dict[str, str] | None = None
    schema: str = SCHEMA
    extra: dict[str, str] = field(default_factory=dict)
    #: the history input (rat_hil.core.history.history_spec: length K, order, fill rule, the 23
    #: names of each entry, the ONNX input's name); None: the policy takes s_t alone
    history: dict[str, Any] | None = None

    @property
    def history_len(self) -> int:
        return int(self.history["length"]) if self.history else 0

    def env_kwargs(self) -> dict[str, Any]:
        """RatEnv keyword arguments that reproduce the timing the policy was trained with."""
        return {"n_step": self.n_step, "obs_mode": self.obs_mode, "tick_hz": self.tick_hz}

    def sources(self) -> dict[str, str]:
        """obs_sources, or what an older contract's obs_mode implies."""
        return dict(self.obs_sources) if self.obs_sources else default_obs_sources(self.obs_mode)

    @property
    def state_size(self) -> int:
        return len(self.obs_layout)

    def physics_warning(self, running: Mapping[str, str] | None = None) -> str | None:
        """Why the recorded evaluation may not hold here: it ran on another MuJoCo release
        (a minor release changes the physics), or its release was not recorded. None: same."""
        if not self.evaluation:
            return None
        if running is None:
            from rat_hil.core.provenance import physics_versions

            running = physics_versions()
        recorded = str(self.evaluation.get("mujoco_version", "") or "")
        if recorded == running["mujoco"]:
            return None
        rate = self.evaluation.get("success_rate")
        what = f" ({100 * float(rate):.0f} % success)" if isinstance(rate, int | float) else ""
        was = f"MuJoCo {recorded}" if recorded else "an unrecorded MuJoCo release"
        return (
            f"its recorded evaluation{what} ran on {was}, this is MuJoCo {running['mujoco']}: "
            "results may differ. Re-evaluate with `rat-hil evaluate POLICY --record` "
            "(docs/releases.md)."
        )

    # ---- serialisation ------------------------------------------------------------------
    def to_json(self) -> str:
        d = asdict(self)
        d["obs_units"] = OBS_UNITS
        return json.dumps(d, sort_keys=True)

    def to_metadata(self) -> dict[str, str]:
        """metadata_props entries: the JSON contract plus flat keys for humans and old tools."""
        flat: dict[str, str] = {
            CONTRACT_KEY: self.to_json(),
            "state_layout": json.dumps(list(self.obs_layout)),
            "state_size": str(self.state_size),
            "action_size": str(self.n_servos),
            "action_scale_rad": repr(self.action_scale_rad),
            "n_step": str(self.n_step),
            "obs_mode": self.obs_mode,
            "tick_hz": repr(self.tick_hz),
            "obs_normalisation": self.obs_normalisation,
            "obs_sources": json.dumps(self.sources(), sort_keys=True),
            "reward_constants": json.dumps(self.reward, sort_keys=True),
            "training_command": self.training_command,
            "code_revision": self.code_revision,
        }
        if self.terrain:
            flat["terrain"] = self.terrain
        if self.seed is not None:
            flat["seed"] = str(self.seed)
        if self.evaluation is not None:
            flat["evaluation"] = json.dumps(self.evaluation, sort_keys=True)
        # extra never overrides a contract key.
        return {**self.extra, **flat}

    @classmethod
    def from_metadata(cls, meta: Mapping[str, str]) -> PolicyContract | None:
        """The contract in an ONNX file's metadata; None if it has none.

        Raises PolicyLoadError if a contract is present but unreadable.
        """
        raw = meta.get(CONTRACT_KEY)
        if raw is None:
            return None
        if raw.strip() == SCHEMA_V0:
            return cls._from_flat(meta)
        try:
            d = json.loads(raw)
            if not isinstance(d, dict):
                raise ValueError("not a JSON object")
            schema = str(d.get("schema", ""))
            if schema.split("/")[0] != SCHEMA.split("/")[0]:
                raise ValueError(f"unknown schema {schema!r}")
            if int(schema.split("/")[1]) > int(SCHEMA_HISTORY.split("/")[1]):
                raise ValueError(f"schema {schema} is newer than this rat-hil ({SCHEMA_HISTORY})")
            d.pop("obs_units", None)
            known = set(cls.__dataclass_fields__)
            unknown = {k: v for k, v in d.items() if k not in known}
            d = {k: v for k, v in d.items() if k in known}
            d["obs_layout"] = tuple(d["obs_layout"])
            d["action_clip"] = tuple(d.get("action_clip", (-1.0, 1.0)))
            for key in ("obs_mean", "obs_std"):
                if d.get(key) is not None:
                    d[key] = tuple(float(v) for v in d[key])
            d["n_step"], d["tick_hz"] = int(d["n_step"]), float(d["tick_hz"])
            # files exported before the field existed: the trainer's train_config says it
            d["terrain"] = str(d.get("terrain") or terrain_from_metadata(meta))
            if d.get("obs_sources") is not None:
                d["obs_sources"] = {str(k): str(v) for k, v in dict(d["obs_sources"]).items()}
            d["extra"] = {**d.get("extra", {}), **{k: json.dumps(v) for k, v in unknown.items()}}
            return cls(**d)
        except (ValueError, KeyError, TypeError, IndexError) as exc:
            raise PolicyLoadError(f"unreadable policy contract ({CONTRACT_KEY}): {exc}") from exc

    @classmethod
    def _from_flat(cls, meta: Mapping[str, str]) -> PolicyContract:
        """Schema 0: the minimal exporter's flat keys (no reward constants, no obs stats)."""
        try:
            evaluation = json.loads(meta["evaluation"]) if "evaluation" in meta else None
            seed = int(meta["seed"]) if meta.get("seed", "").lstrip("-").isdigit() else None
            extra = {
                k: v
                for k, v in meta.items()
                if k in ("train_config", "train_clusters", "train_wall_s")
            }
            return cls(
                obs_layout=tuple(json.loads(meta["state_layout"])),
                terrain=terrain_from_metadata(meta),
                n_step=int(meta["n_step"]),
                obs_mode=meta["obs_mode"],
                tick_hz=float(meta["tick_hz"]),
                n_servos=int(meta.get("action_size", N_SERVOS)),
                action_scale_rad=float(meta.get("action_scale_rad", ACTION_SCALE_RAD)),
                training_command=meta.get("training_command", ""),
                code_revision=meta.get("code_revision", ""),
                seed=seed,
                evaluation=evaluation,
                schema=SCHEMA_V0,
                extra=extra,
            )
        except (ValueError, KeyError, TypeError) as exc:
            raise PolicyLoadError(f"unreadable policy contract ({SCHEMA_V0} keys): {exc}") from exc

    # ---- the check ----------------------------------------------------------------------
    def mismatches(
        self,
        info: RobotInfo,
        obs_layout: Sequence[str] | None = None,
        history: Mapping[str, Any] | int | None = 0,
    ) -> list[str]:
        """Human-readable differences between this contract and a robot (empty: it fits).

        `obs_layout` is the state layout the runtime builds (default:
        rat_hil.core.state.OBS_LAYOUT); the robot's RobotInfo has no layout of its own because
        the host builds s_t from the cluster state. `history`: the history the runtime feeds the
        policy (a rat_hil.core.history.history_spec, or its length; 0 or None: none), or the
        rings it can feed (rat_hil.core.history.supported_history: deploy, supervise).
        """
        layout = tuple(obs_layout) if obs_layout is not None else default_obs_layout()
        out: list[str] = []
        if self.n_step != info.n_step:
            out.append(
                f"n_step: policy was trained with {self.n_step} ticks per cluster, the robot "
                f"runs {info.n_step}. Configure the robot/firmware for N_step={self.n_step} "
                f"or use a policy trained with --n-step {info.n_step}."
            )
        if abs(self.tick_hz - info.tick_hz) > TICK_HZ_TOL:
            out.append(
                f"tick_hz: policy expects a {self.tick_hz:g} Hz servo tick, the robot runs "
                f"{info.tick_hz:g} Hz. Set the robot's tick rate to {self.tick_hz:g} Hz or "
                f"re-train at {info.tick_hz:g} Hz."
            )
        if self.obs_mode != info.obs_mode:
            out.append(
                f"obs_mode: policy observes cluster {self.obs_mode!r} states, the robot "
                f"reports {info.obs_mode!r}. Switch the robot's cluster mode or use a policy "
                f"trained with --obs-mode {info.obs_mode}."
            )
        if self.n_servos != info.n_servos:
            out.append(
                f"n_servos: policy drives {self.n_servos} servos, the robot has "
                f"{info.n_servos}. This policy is for a different robot."
            )
        if tuple(self.obs_layout) != layout:
            diff = _layout_diff(tuple(self.obs_layout), layout)
            out.append(
                f"obs_layout: policy expects {len(self.obs_layout)} state entries, this "
                f"runtime builds {len(layout)} ({diff}). Re-export the policy with this "
                "rat-hil version or run it with the version that trained it."
            )
        if not math.isclose(self.action_scale_rad, ACTION_SCALE_RAD, rel_tol=1e-9):
            out.append(
                f"action_scale_rad: policy maps a=1 to {self.action_scale_rad:.6f} rad, this "
                f"runtime maps it to {ACTION_SCALE_RAD:.6f} rad (pi/2). Re-export the policy."
            )
        if tuple(self.action_clip) != (-1.0, 1.0):
            out.append(f"action_clip: policy outputs {self.action_clip}, expected (-1, 1).")
        out += self._history_mismatch(history)
        have = robot_sources(info)
        missing = {k: v for k, v in sorted(self.sources().items()) if v not in have}
        if missing:
            what = ", ".join(f"{k} from {v!r}" for k, v in missing.items())
            privileged = any(v in PRIVILEGED_SOURCES for v in missing.values())
            fix = (
                "A robot has no velocimeter and no absolute heading: use a policy trained "
                "with --obs-mode estimated (velocity and attitude from the on-board "
                "estimator), or run this one on the twin (--backend sim) or the SITL."
                if privileged
                else "Flash a firmware with the estimator (RAT_CAP_ESTIMATOR) or use a "
                "policy trained on sources this robot has."
            )
            out.append(
                f"obs_sources: the policy observes {what}, which this {info.backend} robot "
                f"({info.version}) cannot provide. {fix}"
            )
        return out

    def _history_mismatch(self, feed: Mapping[str, Any] | int | None) -> list[str]:
        """The history the policy takes against the one the runtime feeds: one history
        (a history_spec or its length) or what a runtime supports (supported_history)."""
        from rat_hil.core.history import history_spec

        fed = history_spec(feed) if isinstance(feed, int) else (dict(feed) if feed else None)
        if fed is not None and "max_length" in fed:
            return self._history_unsupported(fed)
        want = self.history
        if fed == want or (not fed and not want):
            return []
        k_want = int(want["length"]) if want else 0
        k_fed = int(fed["length"]) if fed else 0
        if k_want and not k_fed:
            fix = (
                f"Feed its input {want.get('input', 'history')!r} with a ring of the last "
                f"{k_want} states (rat_hil.core.history.HistoryRing: OnnxPolicy keeps one in "
                "run, evaluate, deploy and supervise; the firmware's autonomous mode keeps "
                "its own), or use a policy trained without --history."
            )
        elif k_fed and not k_want:
            fix = "Feed it s_t alone, or use a policy trained with that --history."
        else:
            fix = (
                f"Feed it exactly {_says_history(want)}, or use a policy trained with "
                f"--history {k_fed}."
            )
        return [
            f"history: the policy takes {_says_history(want)}, this runtime feeds "
            f"{_says_history(fed)}. {fix}"
        ]

    def _history_unsupported(self, runtime: Mapping[str, Any]) -> list[str]:
        """The policy's history against what a runtime's ring can feed (supported_history)."""
        want = self.history
        if not want:  # the ring stays unused
            return []
        k, k_max = int(want.get("length", 0)), int(runtime["max_length"])
        why: list[str] = []
        if k > k_max:
            why.append(
                f"{k} states are more than the {k_max} the firmware's on-board ring holds "
                f"(rat_hil.core.history.HISTORY_MAX): use a policy trained with --history "
                f"{k_max} or fewer"
            )
        elif k < 1:
            why.append(f"a history of {k} states is not one")
        foreign = [
            f"{key} {want.get(key)!r} is not the ring's {runtime[key]!r}"
            for key in ("order", "fill")
            if want.get(key) != runtime[key]
        ]
        entry = tuple(want.get("entry", runtime["entry"]))
        if entry != tuple(runtime["entry"]):
            diff = _layout_diff(entry, tuple(runtime["entry"]))
            foreign.append(f"each entry is not laid out as the state ({diff})")
        if not why and not foreign:
            return []
        fix = (
            " rat-hil's training, export and runtimes all build the ring one way "
            "(rat_hil.core.history.HistoryRing): train the policy with `rat-hil train "
            "--history K`, or run it where its own ring is fed."
            if foreign
            else ""
        )
        why += foreign
        return [
            f"history: the policy takes {_says_history(want)}, this runtime feeds "
            f"{_says_history(runtime)}: " + "; ".join(why) + "." + fix
        ]

    def check_against(
        self,
        info: RobotInfo,
        *,
        obs_layout: Sequence[str] | None = None,
        policy: str = "",
        history: Mapping[str, Any] | int | None = 0,
    ) -> None:
        """Raise ContractMismatch (naming each field, both values and the fix) on a mismatch."""
        problems = self.mismatches(info, obs_layout, history)
        if problems:
            raise ContractMismatch(problems, policy)


def terrain_from_metadata(meta: Mapping[str, str]) -> str:
    """The training scene recorded in an ONNX file's metadata: the contract's `terrain` (JSON,
    else the flat key), else the `terrain` of the trainer's `train_config` JSON (files exported
    before the contract had the field); "" when none says."""
    raw = meta.get(CONTRACT_KEY, "")
    if raw.strip().startswith("{"):
        try:
            terrain = json.loads(raw).get("terrain", "")
        except (ValueError, AttributeError):
            terrain = ""
        if terrain:
            return str(terrain)
    if meta.get("terrain"):
        return str(meta["terrain"])
    try:
        config = json.loads(meta.get("train_config", "{}"))
    except ValueError:
        return ""
    return str(config.get("terrain", "")) if isinstance(config, dict) else ""


def _says_history(h: Mapping[str, Any] | None) -> str:
    """A history (history_spec) or a runtime's ring (supported_history) in words."""
    if not h:
        return "no history"
    fill = str(h.get("fill", "")).replace("_", " ")
    n = f"1 to {h['max_length']}" if "max_length" in h else str(h["length"])
    return f"the last {n} cluster states ({h.get('order')}, filled with the {fill} at reset)"


def _layout_diff(a: tuple[str, ...], b: tuple[str, ...]) -> str:
    for i, (x, y) in enumerate(zip(a, b, strict=False)):
        if x != y:
            return f"first difference at index {i}: policy {x!r}, runtime {y!r}"
    n = min(len(a), len(b))
    if len(a) > len(b):
        return f"policy has extra entries {list(a[n:])}"
    return f"policy lacks entries {list(b[n:])}"


def check_policy_contract(
    contract: PolicyContract | None,
    info: RobotInfo,
    *,
    force: bool = False,
    policy: str = "",
    obs_layout: Sequence[str] | None = None,
    history: Mapping[str, Any] | int | None = 0,
) -> None:
    """The check deploy runs before arming. A policy without a contract is refused unless
    `force` (then a warning); a contract mismatch is refused unless `force` as well.
    `history`: what the runtime feeds the policy's history input (0: nothing)."""
    if contract is None:
        reason = (
            f"no contract ({CONTRACT_KEY} metadata): n_step, tick rate and state layout "
            "cannot be checked against the robot. Re-export it with `rat-hil export`, or pass "
            "--force if you know it fits."
        )
        if not force:
            raise ContractMismatch([reason], policy)
        warnings.warn(f"policy {policy}: {reason}", stacklevel=2)
        return
    problems = contract.mismatches(info, obs_layout, history)
    if problems and force:
        warnings.warn("forced past a contract mismatch: " + "; ".join(problems), stacklevel=2)
        return
    if problems:
        raise ContractMismatch(problems, policy)


def reward_constants() -> dict[str, Any]:
    """The reward constants of this code version, as stored in a contract."""
    d = RewardConfig().as_dict()
    d["u_dir"] = list(d["u_dir"])
    return d


def write_contract(path: str | Path, contract: PolicyContract) -> None:
    """Replace the contract in an ONNX file's metadata, in place; the graph and weights stay
    byte for byte. The file is written next to itself and renamed, so a crash loses nothing."""
    import os

    import onnx

    path = Path(path)
    try:
        model = onnx.load(str(path), load_external_data=False)
    except Exception as exc:  # onnx raises DecodeError and others for a corrupt file
        raise PolicyLoadError(f"{path}: not a readable ONNX model ({exc})") from exc
    keep = {p.key: p.value for p in model.metadata_props}
    old = PolicyContract.from_metadata(keep)
    if old is not None:  # drop the old flat keys; extra (unknown) keys are kept
        for key in old.to_metadata():
            keep.pop(key, None)
    keep.update(contract.to_metadata())
    del model.metadata_props[:]
    for key in sorted(keep):
        model.metadata_props.add(key=key, value=keep[key])
    tmp = path.with_name(f".{path.name}.tmp")
    onnx.save(model, str(tmp))
    os.replace(tmp, path)
