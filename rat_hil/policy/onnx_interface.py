"""The fixed ONNX policy interface (names, shapes, opset) and attaching its contract; no torch.

Training's exporter (rat_hil.training.to_onnx) and the export tools (rat_hil.training.export)
both use it; it lives in rat_hil because the dependency runs export -> rat_hil only.
"""

from __future__ import annotations

import onnx

from rat_hil.core.config import N_SERVOS, STATE_SIZE
from rat_hil.core.contract import PolicyContract

#: The ONNX opset of every exported policy (ops used: Sub, Div, Clip, Gemm, Tanh).
OPSET = 17
INPUT_NAME = "state"
OUTPUT_NAME = "action"
#: Flat keys of the first exporter that the contract supersedes (not copied into `extra`).
_SUPERSEDED = {
    "rat_hil.contract",
    "state_layout",
    "state_size",
    "action_size",
    "action_scale_rad",
    "n_step",
    "obs_mode",
    "tick_hz",
    "training_command",
    "code_revision",
    "seed",
    "evaluation",
    "obs_normalisation",
    "reward_constants",
    "terrain",
}


class ExportError(Exception):
    """The model cannot be exported as a rat-hil policy."""


def _dim(d: onnx.TensorShapeProto.Dimension) -> int | str:
    return d.dim_value if d.HasField("dim_value") else d.dim_param or "?"


def check_interface(model: onnx.ModelProto, history_len: int = 0) -> None:
    """The fixed policy interface: one float32 input "state" (batch, 23) -> "action" (batch, 8);
    with a history of K states (rat_hil.core.history) a second input "history" (batch, K * 23)."""
    from rat_hil.core.history import HISTORY_INPUT

    g = model.graph
    init_names = {i.name for i in g.initializer}
    inputs = [i for i in g.input if i.name not in init_names]
    n_in = 2 if history_len else 1
    if len(inputs) != n_in or len(g.output) != 1:
        raise ExportError(
            f"expected {n_in} input(s) and one output, got {[i.name for i in inputs]} -> "
            f"{[o.name for o in g.output]}"
        )
    ends = [(inputs[0], INPUT_NAME, STATE_SIZE), (g.output[0], OUTPUT_NAME, N_SERVOS)]
    if history_len:
        ends.append((inputs[1], HISTORY_INPUT, history_len * STATE_SIZE))
    for vi, name, width in ends:
        t = vi.type.tensor_type
        dims = [_dim(d) for d in t.shape.dim]
        if vi.name != name:
            raise ExportError(f"tensor {vi.name!r} must be named {name!r}")
        if t.elem_type != onnx.TensorProto.FLOAT:
            kind = onnx.TensorProto.DataType.Name(t.elem_type)
            raise ExportError(f"{name!r} must be float32, is {kind}")
        if len(dims) != 2 or dims[1] != width:
            raise ExportError(f"{name!r} must have shape (batch, {width}), has {dims}")
    opset = next((o.version for o in model.opset_import if o.domain in ("", "ai.onnx")), None)
    if opset != OPSET:
        raise ExportError(f"graph uses opset {opset}, the policy contract states opset {OPSET}")


def attach_contract(model: onnx.ModelProto, contract: PolicyContract) -> onnx.ModelProto:
    """Replace the model's metadata by the contract (keeping unrelated keys), then check."""
    old = {p.key: p.value for p in model.metadata_props}
    keep = {k: v for k, v in old.items() if k not in _SUPERSEDED}
    meta = {**keep, **contract.to_metadata()}
    del model.metadata_props[:]
    for key in sorted(meta):
        entry = model.metadata_props.add()
        entry.key, entry.value = key, meta[key]
    model.producer_name = "rat-hil export"
    check_interface(model, contract.history_len)
    onnx.checker.check_model(model)
    return model
