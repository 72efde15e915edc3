"""Controllers that map a state s_t to an action: ONNX policies and the open-loop gait."""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from rat_hil.core.config import N_SERVOS, STATE_SIZE

# PolicyLoadError is defined with the contract (the lower module) and re-exported here
from rat_hil.core.contract import (
    CONTRACT_KEY,
    PolicyContract,
    PolicyLoadError,
    check_policy_contract,
)
from rat_hil.core.history import HistoryRing

if TYPE_CHECKING:
    from rat_hil.robot.base import RobotInfo


class Controller(Protocol):
    name: str

    def reset(self) -> None: ...

    def act(self, state: np.ndarray) -> np.ndarray: ...


class OnnxPolicy:
    """A policy exported to ONNX, run with onnxruntime (no torch on the robot computer).

    `contract` is the policy contract from the file's metadata (rat_hil.core.contract), or None
    for a file without one: such a file still runs in simulation (with a warning), but
    `check_robot` refuses it unless forced.
    """

    def __init__(self, path: str | Path) -> None:
        import onnxruntime as ort

        self.path = Path(path)
        if not self.path.is_file():
            raise PolicyLoadError(f"policy file not found: {self.path}")
        try:
            options = ort.SessionOptions()
            options.intra_op_num_threads = 1
            self.session = ort.InferenceSession(
                str(self.path), options, providers=["CPUExecutionProvider"]
            )
        except Exception as exc:  # onnxruntime raises several unrelated types
            raise PolicyLoadError(f"{self.path}: not a loadable ONNX model ({exc})") from exc
        inputs, outputs = self.session.get_inputs(), self.session.get_outputs()
        self.metadata = dict(self.session.get_modelmeta().custom_metadata_map)
        self.name = str(self.path)
        self.contract = self._read_contract()
        k = self.contract.history_len if self.contract is not None else 0
        check_signature(self.path, inputs, outputs, k)
        self._input = inputs[0].name
        self._output = outputs[0].name
        #: the ring of the last K states this policy acted on (rat_hil.core.history), None without
        #: a history input: OnnxPolicy feeds its own history, reset() starts an episode
        self.history = HistoryRing(k) if k else None
        self._history_input = inputs[1].name if k else ""

    def _read_contract(self) -> PolicyContract | None:
        try:
            contract = PolicyContract.from_metadata(self.metadata)
        except PolicyLoadError as exc:
            raise PolicyLoadError(f"{self.path}: {exc}") from exc
        if contract is None:
            warnings.warn(
                f"{self.path} has no policy contract ({CONTRACT_KEY}); it runs in simulation "
                "but deploy refuses it unless forced. Re-export it with `rat-hil export`.",
                stacklevel=3,
            )
            return None
        # The contract must describe this very graph; a file whose metadata lies is corrupt.
        if contract.state_size != STATE_SIZE or contract.n_servos != N_SERVOS:
            raise PolicyLoadError(
                f"{self.path}: contract says {contract.state_size} inputs -> "
                f"{contract.n_servos} outputs, the graph has {STATE_SIZE} -> {N_SERVOS}"
            )
        return contract

    def check_robot(
        self, info: RobotInfo, *, force: bool = False, history: Mapping[str, Any] | int | None = 0
    ) -> None:
        """Refuse (ContractMismatch) to run on a robot that the contract does not fit.

        Deploy calls this after the handshake and before arming. `history`: what the
        caller's loop feeds the policy's history input (0: nothing; the contract's `history`
        or supported_history() when the caller runs episodes through act() with reset() at
        each start, as run, evaluate, deploy and supervise do: this object's ring feeds it).
        """
        check_policy_contract(
            self.contract, info, force=force, policy=str(self.path), history=history
        )

    def reset(self) -> None:
        """A new episode: the history (if the policy has one) restarts at the next state."""
        if self.history is not None:
            self.history.reset()

    def act_raw(self, state: np.ndarray) -> np.ndarray:
        """The graph's output as it is: not clipped, possibly out of range or not finite.

        Deploy's safety chain (rat_hil.deploy.safety) takes this, so that a non-finite entry is
        caught before any clipping could turn +inf into +1, and out-of-range entries are
        counted as clamped.
        """
        x = np.asarray(state, np.float32).reshape(1, STATE_SIZE)
        if self.history is None:
            return self._run(x, None)
        h = self.history.view(x)
        y = self._run(x, h)
        self.history.push(x)
        return y

    def _run(self, x: np.ndarray, history: np.ndarray | None) -> np.ndarray:
        feed = {self._input: x}
        if history is not None:
            feed[self._history_input] = np.asarray(history, np.float32).reshape(1, -1)
        (y,) = self.session.run([self._output], feed)
        y = np.asarray(y, np.float64)
        if y.size != N_SERVOS:
            raise PolicyLoadError(
                f"{self.path}: the graph returned {y.size} values of shape {y.shape}, "
                f"not {N_SERVOS} (its declared output shape is wrong)"
            )
        return y.reshape(N_SERVOS)

    def act(self, state: np.ndarray) -> np.ndarray:
        """The action clipped to [-1, 1]; a non-finite entry stays NaN (never becomes +-1)."""
        y = self.act_raw(state)
        return np.where(np.isfinite(y), np.clip(y, -1.0, 1.0), np.nan)

    def check_inference(self) -> np.ndarray:
        """One inference on the neutral state (before arming): the graph runs and returns
        exactly 8 finite values. Raises PolicyLoadError otherwise."""
        try:
            s = neutral_state()  # the ring is not touched: a standing robot's own history
            k = self.history.length if self.history is not None else 0
            y = self._run(s.reshape(1, -1), np.tile(s, k) if k else None)
        except PolicyLoadError:
            raise
        except Exception as exc:  # onnxruntime raises several unrelated types
            raise PolicyLoadError(
                f"{self.path}: test inference on the neutral state failed ({exc})"
            ) from exc
        if not np.all(np.isfinite(y)):
            raise PolicyLoadError(
                f"{self.path}: test inference on the neutral state returned non-finite "
                f"actions {y.tolist()}"
            )
        return y


def neutral_state() -> np.ndarray:
    """s_t of a robot standing still in the neutral pose (eq. 6 layout,
    rat_hil.core.state.make_state): action 0, reward 0, velocity and gyro 0, quaternion
    (1, 0, 0, 0), all feet on the ground."""
    s = np.zeros(STATE_SIZE, np.float32)
    s[N_SERVOS + 1 + 6] = 1.0  # quaternion w
    s[-4:] = 1.0  # contacts
    return s


def _dim_text(d: object) -> str:
    return repr(d) if isinstance(d, str) else str(d)


def check_signature(path: Path, inputs: list, outputs: list, history_len: int = 0) -> None:
    """The ONNX signature a policy must have: one float input [batch, 23] and a first output
    [batch, 8], rank 2, batch symbolic or 1 (the host runs one state at a time); a policy
    whose contract has a history of K states has a second input [batch, K * 23]."""
    n_in = 2 if history_len else 1
    if len(inputs) != n_in or len(outputs) < 1:
        said = f"a history of {history_len} states" if history_len else "no history"
        raise PolicyLoadError(
            f"{path}: expected {n_in} input(s) (its contract says {said}) and one output, "
            f"got {[i.name for i in inputs]} -> {[o.name for o in outputs]}"
        )
    if history_len:
        shape = list(inputs[1].shape) if inputs[1].shape is not None else []
        if len(shape) != 2 or shape[1] != history_len * STATE_SIZE:
            raise PolicyLoadError(
                f"{path}: history input {inputs[1].name!r} has shape {shape}, its contract "
                f"says [batch, {history_len * STATE_SIZE}] ({history_len} states of "
                f"{STATE_SIZE})"
            )
    want = {"input": STATE_SIZE, "output": N_SERVOS}
    for kind, arg in (("input", inputs[0]), ("output", outputs[0])):
        shape = list(arg.shape) if arg.shape is not None else []
        text = "[" + ", ".join(_dim_text(d) for d in shape) + "]"
        if len(shape) != 2:
            raise PolicyLoadError(
                f"{path}: policy {kind} {arg.name!r} has shape {text} (rank {len(shape)}); "
                f"expected rank 2: [batch, {want[kind]}]"
            )
        batch, width = shape
        if not (batch is None or isinstance(batch, str) or batch == 1):
            raise PolicyLoadError(
                f"{path}: policy {kind} {arg.name!r} has a fixed batch of {batch} ({text}); "
                "expected a symbolic batch or 1"
            )
        if width != want[kind]:
            raise PolicyLoadError(
                f"{path}: policy maps {_dim_text(inputs[0].shape[-1]) if inputs[0].shape else '?'}"
                f" inputs to {_dim_text(outputs[0].shape[-1]) if outputs[0].shape else '?'} "
                f"outputs, but the robot state has {STATE_SIZE} numbers and there are "
                f"{N_SERVOS} servos ({kind} {arg.name!r} is {text})"
            )
    if inputs[0].type != "tensor(float)":
        raise PolicyLoadError(
            f"{path}: policy input {inputs[0].name!r} is {inputs[0].type}, "
            "expected tensor(float) (float32 state)"
        )


class GaitController:
    """The open-loop trot (rat_hil.policy.gait) as a controller: ignores the state, follows time."""

    name = "open-loop-trot"

    def __init__(self, cluster_s: float | None = None) -> None:
        from rat_hil.core.config import TimingConfig
        from rat_hil.policy.gait import TrotGait

        self.gait = TrotGait()
        self.cluster_s = TimingConfig().cluster_s if cluster_s is None else cluster_s
        self._t = 0.0

    def reset(self) -> None:
        self._t = 0.0

    def act(self, state: np.ndarray) -> np.ndarray:
        self._t += self.cluster_s
        return np.asarray(self.gait(self._t), np.float64)

    act_raw = act


def load_policy_for_robot(
    path: str | Path,
    info: RobotInfo,
    *,
    force: bool = False,
    history: Mapping[str, Any] | int | None = 0,
) -> OnnxPolicy:
    """Load an ONNX policy and check its contract against `info`: what deploy does after the
    handshake and before arming. Raises PolicyLoadError (ContractMismatch for a mismatch).
    It lives here, not in rat_hil.core.contract, so that the contract never imports the policy.
    `history`: what the caller feeds a history input (0: nothing, a policy with history is
    refused, naming what it needs; rat_hil.core.history.supported_history(): the policy's own
    ring, as deploy and supervise feed it)."""
    with warnings.catch_warnings():
        # A missing contract is an error here (unless forced), not a warning.
        warnings.simplefilter("ignore")
        policy = OnnxPolicy(path)
    policy.check_robot(info, force=force, history=history)
    return policy
