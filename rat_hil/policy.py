"""Controllers that map a state s_t to an action: ONNX policies and the open-loop gait."""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np

from rat_hil.config import N_SERVOS, STATE_SIZE


class Controller(Protocol):
    name: str

    def reset(self) -> None: ...

    def act(self, state: np.ndarray) -> np.ndarray: ...


class PolicyLoadError(Exception):
    """An ONNX policy that cannot be used (missing, corrupt, wrong shape or contract)."""


class OnnxPolicy:
    """A policy exported to ONNX, run with onnxruntime (no torch on the robot computer)."""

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
        self._input = inputs[0].name
        self._output = outputs[0].name
        self.metadata = dict(self.session.get_modelmeta().custom_metadata_map)
        self.name = str(self.path)

    def reset(self) -> None:
        pass

    def act(self, state: np.ndarray) -> np.ndarray:
        x = np.asarray(state, np.float32).reshape(1, STATE_SIZE)
        (y,) = self.session.run([self._output], {self._input: x})
        return np.clip(np.asarray(y, np.float64).reshape(N_SERVOS), -1.0, 1.0)


class GaitController:
    """The open-loop trot (rat_hil.gait) as a controller: ignores the state, follows time."""

    name = "open-loop-trot"

    def __init__(self, cluster_s: float) -> None:
        from rat_hil.gait import TrotGait

        self.gait = TrotGait()
        self.cluster_s = cluster_s
        self._t = 0.0

    def reset(self) -> None:
        self._t = 0.0

    def act(self, state: np.ndarray) -> np.ndarray:
        self._t += self.cluster_s
        return np.asarray(self.gait(self._t), np.float64)
