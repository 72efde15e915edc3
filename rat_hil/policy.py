"""Controllers that map a state s_t to an action: ONNX policies and the open-loop gait."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

from rat_hil.config import N_SERVOS, STATE_SIZE

if TYPE_CHECKING:
    from rat_hil.contract import PolicyContract
    from rat_hil.robot.base import RobotInfo


class Controller(Protocol):
    name: str

    def reset(self) -> None: ...

    def act(self, state: np.ndarray) -> np.ndarray: ...


class PolicyLoadError(Exception):
    """An ONNX policy that cannot be used (missing, corrupt, wrong shape or contract)."""


class OnnxPolicy:
    """A policy exported to ONNX, run with onnxruntime (no torch on the robot computer).

    `contract` is the policy contract from the file's metadata (rat_hil.contract), or None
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
        if len(inputs) != 1 or len(outputs) < 1:
            raise PolicyLoadError(
                f"{self.path}: expected one input and one output, got "
                f"{[i.name for i in inputs]} -> {[o.name for o in outputs]}"
            )
        in_dim, out_dim = inputs[0].shape[-1], outputs[0].shape[-1]
        if in_dim != STATE_SIZE or out_dim != N_SERVOS:
            raise PolicyLoadError(
                f"{self.path}: policy maps {in_dim} inputs to {out_dim} outputs, but the "
                f"robot state has {STATE_SIZE} numbers and there are {N_SERVOS} servos"
            )
        if inputs[0].type != "tensor(float)":
            raise PolicyLoadError(
                f"{self.path}: policy input {inputs[0].name!r} is {inputs[0].type}, "
                "expected tensor(float) (float32 state)"
            )
        self._input = inputs[0].name
        self._output = outputs[0].name
        self.metadata = dict(self.session.get_modelmeta().custom_metadata_map)
        self.name = str(self.path)
        self.contract = self._read_contract()

    def _read_contract(self) -> PolicyContract | None:
        from rat_hil.contract import CONTRACT_KEY, PolicyContract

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

    def check_robot(self, info: RobotInfo, *, force: bool = False) -> None:
        """Refuse (ContractMismatch) to run on a robot that the contract does not fit.

        Deploy calls this after the handshake and before arming.
        """
        from rat_hil.contract import check_policy_contract

        check_policy_contract(self.contract, info, force=force, policy=str(self.path))

    def reset(self) -> None:
        pass

    def act(self, state: np.ndarray) -> np.ndarray:
        x = np.asarray(state, np.float32).reshape(1, STATE_SIZE)
        (y,) = self.session.run([self._output], {self._input: x})
        return np.clip(np.asarray(y, np.float64).reshape(N_SERVOS), -1.0, 1.0)


class GaitController:
    """The open-loop trot (rat_hil.gait) as a controller: ignores the state, follows time."""

    name = "open-loop-trot"

    def __init__(self, cluster_s: float | None = None) -> None:
        from rat_hil.config import TimingConfig
        from rat_hil.gait import TrotGait

        self.gait = TrotGait()
        self.cluster_s = TimingConfig().cluster_s if cluster_s is None else cluster_s
        self._t = 0.0

    def reset(self) -> None:
        self._t = 0.0

    def act(self, state: np.ndarray) -> np.ndarray:
        self._t += self.cluster_s
        return np.asarray(self.gait(self._t), np.float64)
