"""An ONNX MLP graph read as a chain of layers, for the C generator (rat_hil.policy.to_c).

The graph must be a chain of nodes with one data input each: Gemm, MatMul (+ Add),
Add/Sub/Mul/Div by a constant, Tanh, Relu, Sigmoid, Clip, Identity. Anything else is refused
with the node's name and op, rather than translated approximately.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import onnx
from onnx import numpy_helper

#: ops that to_c translates; anything else is refused.
SUPPORTED_OPS = (
    "Gemm",
    "MatMul",
    "Add",
    "Sub",
    "Mul",
    "Div",
    "Tanh",
    "Relu",
    "Sigmoid",
    "Clip",
    "Identity",
)


class UnsupportedGraph(Exception):
    """The ONNX graph is not an MLP that to_c can translate exactly."""


@dataclass
class Layer:
    """One step of the chain: kind in affine, binary, tanh, relu, sigmoid, clip."""

    kind: str
    node: str
    n_in: int
    n_out: int
    weight: np.ndarray | None = None  # affine: (n_out, n_in), row-major: contiguous dots
    bias: np.ndarray | None = None  # affine: (n_out,) or None
    alpha: float = 1.0
    beta: float = 1.0
    op: str = ""  # binary: + - * /
    const: np.ndarray | None = None  # binary: (n,) or (1,)
    const_left: bool = False  # binary: c op x instead of x op c
    lo: float | None = None  # clip
    hi: float | None = None


@dataclass
class Mlp:
    n_in: int
    n_out: int
    layers: list[Layer] = field(default_factory=list)
    #: a policy with history (rat_hil.core.history): the last n_history of the n_in inputs come
    #: from a second input, concatenated after the state by the graph's first node
    n_history: int = 0

    @property
    def width(self) -> int:
        return max([self.n_in] + [la.n_out for la in self.layers])

    def n_params(self) -> int:
        n = 0
        for la in self.layers:
            for a in (la.weight, la.bias, la.const):
                n += 0 if a is None else int(a.size)
        return n

    def macs(self) -> int:
        return sum(la.n_in * la.n_out for la in self.layers if la.kind == "affine")

    def forward(self, x: np.ndarray) -> np.ndarray:
        """float32 NumPy reference of what the C code computes (for debugging)."""
        h = np.asarray(x, np.float32)
        for la in self.layers:
            if la.kind == "affine":
                assert la.weight is not None
                h = h @ la.weight.T
                if la.alpha != 1.0:
                    h = h * np.float32(la.alpha)
                if la.bias is not None:
                    h = h + np.float32(la.beta) * la.bias
            elif la.kind == "binary":
                c = la.const
                f = {"+": np.add, "-": np.subtract, "*": np.multiply, "/": np.divide}[la.op]
                h = f(c, h) if la.const_left else f(h, c)
            elif la.kind == "tanh":
                h = np.tanh(h)
            elif la.kind == "relu":
                h = np.maximum(h, 0)
            elif la.kind == "sigmoid":
                h = 1 / (1 + np.exp(-h))
            elif la.kind == "clip":
                h = np.clip(
                    h,
                    la.lo if la.lo is not None else -np.inf,
                    la.hi if la.hi is not None else np.inf,
                )
            h = h.astype(np.float32)
        return h


def _attrs(node: onnx.NodeProto) -> dict[str, object]:
    return {a.name: onnx.helper.get_attribute_value(a) for a in node.attribute}


def parse_mlp(model: onnx.ModelProto) -> Mlp:
    """Read the graph as a chain of layers; raise UnsupportedGraph for anything else."""
    g = model.graph
    consts: dict[str, np.ndarray] = {
        t.name: numpy_helper.to_array(t).astype(np.float32) for t in g.initializer
    }
    inputs = [i for i in g.input if i.name not in consts]
    if len(inputs) not in (1, 2) or len(g.output) != 1:
        raise UnsupportedGraph(
            "the graph must have one input (or state and history) and one output"
        )
    widths = []
    for vi in inputs:
        dims = [d.dim_value for d in vi.type.tensor_type.shape.dim]
        if len(dims) != 2 or dims[1] < 1:
            raise UnsupportedGraph(f"input {vi.name!r} must be (batch, n), is {dims}")
        widths.append(dims[1])
    mlp = Mlp(n_in=sum(widths), n_out=0, n_history=widths[1] if len(widths) > 1 else 0)
    current, width = inputs[0].name, sum(widths)
    nodes = list(g.node)
    if len(inputs) == 2:  # state and history: the chain starts at their concatenation
        skip = ("Constant", "Identity")  # weights, before any data node
        first = next((k for k, n in enumerate(nodes) if n.op_type not in skip), None)
        cat = nodes[first] if first is not None else None
        axis = _attrs(cat).get("axis") if cat is not None else None
        if (
            cat is None
            or cat.op_type != "Concat"
            or axis not in (1, -1)
            or list(cat.input) != [inputs[0].name, inputs[1].name]
        ):
            raise UnsupportedGraph(
                "a graph with two inputs must start with Concat(state, history) on axis 1"
            )
        current = cat.output[0]
        nodes.pop(first)
    for node in nodes:
        name = f"{node.name or '(unnamed)'} ({node.op_type})"
        if node.domain not in ("", "ai.onnx"):
            raise UnsupportedGraph(f"node {name}: custom domain {node.domain!r} is not supported")
        if node.op_type == "Constant":
            a = _attrs(node)
            if "value" in a:
                consts[node.output[0]] = numpy_helper.to_array(a["value"]).astype(np.float32)
            elif "value_float" in a:
                consts[node.output[0]] = np.array(a["value_float"], np.float32)
            elif "value_floats" in a:
                consts[node.output[0]] = np.array(a["value_floats"], np.float32)
            else:
                raise UnsupportedGraph(f"node {name}: unsupported Constant attribute {list(a)}")
            continue
        if node.op_type not in SUPPORTED_OPS:
            raise UnsupportedGraph(
                f"node {name}: op {node.op_type} cannot be translated to C "
                f"(supported: {', '.join(SUPPORTED_OPS)})"
            )
        data = [i for i in node.input if i and i not in consts]
        if node.op_type == "Identity" and not data:
            consts[node.output[0]] = consts[node.input[0]]  # the exporter's shared weights
            continue
        if data != [current] or len(node.output) != 1:
            raise UnsupportedGraph(
                f"node {name}: not a simple chain (data inputs {data}, expected [{current!r}])"
            )
        args = [consts.get(i) if i else None for i in node.input]
        layer = _translate(node, name, args, width)
        if layer is not None:
            # MatMul followed by Add of a vector is one affine layer with a bias.
            prev = mlp.layers[-1] if mlp.layers else None
            if (
                layer.kind == "binary"
                and layer.op == "+"
                and prev is not None
                and prev.kind == "affine"
                and prev.bias is None
                and prev.alpha == 1.0
                and layer.const is not None
                and layer.const.size == width
            ):
                prev.bias = layer.const.reshape(width)
            else:
                mlp.layers.append(layer)
                width = layer.n_out
        current = node.output[0]
    if current != g.output[0].name:
        raise UnsupportedGraph(f"the chain ends at {current!r}, not at output {g.output[0].name!r}")
    mlp.n_out = width
    return mlp


def _translate(
    node: onnx.NodeProto, name: str, args: list[np.ndarray | None], width: int
) -> Layer | None:
    op, a = node.op_type, _attrs(node)
    if op == "Identity":
        return None
    if op in ("Tanh", "Relu", "Sigmoid"):
        return Layer(op.lower(), name, width, width)
    if op == "Gemm":
        if a.get("transA", 0):
            raise UnsupportedGraph(f"node {name}: transA=1 is not supported")
        w = args[1]
        if w is None:
            raise UnsupportedGraph(f"node {name}: B must be a constant")
        w = w if a.get("transB", 0) else w.T  # -> (n_out, n_in)
        if w.shape[1] != width:
            raise UnsupportedGraph(f"node {name}: B has {w.shape[1]} inputs, data has {width}")
        b = args[2] if len(args) > 2 else None
        if b is not None:
            b = np.broadcast_to(b, (w.shape[0],)).astype(np.float32)
        return Layer(
            "affine",
            name,
            width,
            w.shape[0],
            weight=np.ascontiguousarray(w),
            bias=b,
            alpha=float(a.get("alpha", 1.0)),
            beta=float(a.get("beta", 1.0)),
        )
    if op == "MatMul":
        w = args[1]
        if w is None or args[0] is not None or w.ndim != 2 or w.shape[0] != width:
            raise UnsupportedGraph(f"node {name}: only x @ constant (n_in, n_out) is supported")
        return Layer("affine", name, width, w.shape[1], weight=np.ascontiguousarray(w.T))
    if op in ("Add", "Sub", "Mul", "Div"):
        const_left = args[0] is not None
        c = args[0] if const_left else args[1]
        if c is None:
            raise UnsupportedGraph(f"node {name}: one operand must be a constant")
        if c.size not in (1, width) or (c.ndim > 1 and c.shape[-1] != c.size):
            raise UnsupportedGraph(
                f"node {name}: constant of shape {c.shape} does not broadcast over width {width}"
            )
        sym = {"Add": "+", "Sub": "-", "Mul": "*", "Div": "/"}[op]
        return Layer(
            "binary", name, width, width, op=sym, const=c.reshape(-1), const_left=const_left
        )
    if op == "Clip":
        lo, hi = a.get("min"), a.get("max")  # opset < 11 attributes
        for pos, (arg, iname) in enumerate(zip(args[1:], node.input[1:], strict=True), start=1):
            if not iname:
                continue  # an omitted optional bound
            if arg is None:
                raise UnsupportedGraph(f"node {name}: Clip bounds must be constants")
            if pos == 1:
                lo = float(arg.reshape(()))
            else:
                hi = float(arg.reshape(()))
        lo_f = None if lo is None else float(lo)  # type: ignore[arg-type]
        hi_f = None if hi is None else float(hi)  # type: ignore[arg-type]
        return Layer("clip", name, width, width, lo=lo_f, hi=hi_f)
    raise UnsupportedGraph(f"node {name}: op {op} is not supported")  # pragma: no cover
