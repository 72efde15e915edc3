"""ONNX MLP policy -> plain C99 for the firmware (no runtime, no malloc, no libm).

    python -m rat_hil.policy.to_c policy.onnx OUT_DIR      (or `rat-hil export ... --c OUT_DIR`)

It lives in rat_hil (not export/) because the SITL and the firmware benches build on-board
policies with it and rat_hil must not import export; export/to_c.py re-exports it.

writes OUT_DIR/policy.h and OUT_DIR/policy.c with

    void ratfw_policy_run(const float in[23], float out[8]);

The graph must be a chain of nodes with one data input each: Gemm, MatMul (+ Add),
Add/Sub/Mul/Div by a constant, Tanh, Relu, Sigmoid, Clip, Identity. Anything else is refused
with the node's name and op, rather than translated approximately. Weights become `static
const float` arrays (flash on a Cortex-M), activations live in two static ping-pong buffers
(RAM), so the function is not reentrant: call it from one context only.

tanh: by default the generated code uses its own float32 tanh (exp by range reduction and a
degree-7 polynomial, see _C_TANH), so no libm is linked; its absolute error against the exact
tanh is below 2.5e-7 (max 1.3e-7 on a dense grid over [-12, 12] plus powers of two down to
2^-59, tests/test_export_parity.py). Define
RATFW_POLICY_USE_LIBM to use tanhf/expf from <math.h> instead.
"""

from __future__ import annotations

import argparse
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import onnx
from onnx import numpy_helper

from rat_hil.core.config import N_SERVOS, STATE_SIZE
from rat_hil.core.contract import PolicyContract
from rat_hil.policy.runtime import PolicyLoadError
from rat_hil.protocol import policy_id as file_policy_id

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


# ---- C emission ---------------------------------------------------------------------------
def c_float(v: float) -> str:
    """A float32 literal that round-trips exactly (9 significant digits)."""
    f = float(np.float32(v))
    if not np.isfinite(f):
        raise UnsupportedGraph(f"non-finite constant {f} cannot be written to C")
    s = format(f, ".9g")
    if "e" not in s and "." not in s:
        s += ".0"
    return s + "f"


def _array(name: str, a: np.ndarray, per_line: int = 6) -> str:
    """`static const float name[..] = {..};`, one brace group per row of a 2-D array."""
    a = np.asarray(a, np.float32)

    def row(v: np.ndarray, indent: str) -> str:
        flat = [c_float(x) for x in v.reshape(-1)]
        lines = [", ".join(flat[i : i + per_line]) for i in range(0, len(flat), per_line)]
        return indent + f",\n{indent}".join(lines)

    dims = "".join(f"[{d}]" for d in a.shape)
    if a.ndim == 2:
        body = ",\n".join("    {\n" + row(r, "        ") + "\n    }" for r in a)
    else:
        body = row(a, "    ")
    return f"static const float {name}{dims} = {{\n{body}\n}};\n"


_C_TANH = r"""
#ifdef RATFW_POLICY_USE_LIBM
#include <math.h>
static float {p}_tanh(float x) {{ return tanhf(x); }}
#else
/* exp(x) for |x| <= 20: x = k ln2 + r with |r| <= ln2/2 (Cody-Waite split of ln2, so k*C1 is
 * exact), exp(r) by a degree-7 Taylor polynomial (truncation error < 6e-9 relative), times
 * 2^k built in the exponent bits. */
static float {p}_exp(float x)
{{
    union {{ float f; unsigned int u; }} two_k;
    const float kf = x * 1.44269504f;
    const int k = (int)(kf + (kf >= 0.0f ? 0.5f : -0.5f));
    const float r = (x - (float)k * 0.693359375f) + (float)k * 2.12194440e-04f;
    float p = 1.98412698e-04f;
    p = p * r + 1.38888889e-03f;
    p = p * r + 8.33333333e-03f;
    p = p * r + 4.16666667e-02f;
    p = p * r + 1.66666667e-01f;
    p = p * r + 0.5f;
    p = p * r + 1.0f;
    p = p * r + 1.0f;
    two_k.u = (unsigned int)(k + 127) << 23;
    return p * two_k.f;
}}

/* tanh(x) = (e - 1) / (e + 1), e = exp(2x); exact to float32 rounding beyond |x| = 9 and
 * linear below 2^-12 (error < x^3/3). Absolute error < 2.5e-7 overall. */
static float {p}_tanh(float x)
{{
    float e;
    if (x > 9.0f) {{
        return 1.0f;
    }}
    if (x < -9.0f) {{
        return -1.0f;
    }}
    if (x > -2.44140625e-04f && x < 2.44140625e-04f) {{
        return x;
    }}
    e = {p}_exp(2.0f * x);
    return (e - 1.0f) / (e + 1.0f);
}}
#endif
"""

_C_SIGMOID = r"""
/* sigmoid(x) = (1 + tanh(x / 2)) / 2: one approximation for both. */
static float {p}_sigmoid(float x)
{{
    return 0.5f * {p}_tanh(0.5f * x) + 0.5f;
}}
"""


def _wrap_comment(text: str, width: int = 92) -> list[str]:
    words, lines, line = text.split(" "), [], ""
    for w in words:
        if line and len(line) + 1 + len(w) > width:
            lines.append(line)
            line = w
        else:
            line = f"{line} {w}" if line else w
    lines.append(line)
    return ["/* " + lines[0], *(" * " + x for x in lines[1:]), " */"]


def _reward_macros(P: str, contract: PolicyContract) -> list[str]:
    """The reward constants of eq. 7-11 (part of the state) for on-board state building."""
    r = contract.reward
    need = ("w_vel", "k_trap", "w_energy", "t_vel_m_s", "trap_air_s", "fall_tilt_deg", "u_dir")
    if not all(k in r for k in need):
        return ["/* no reward constants in the contract: autonomous mode unavailable */"]
    import math

    cluster_s = contract.n_step / contract.tick_hz
    # Same conversion as rat_hil.core.config.TimingConfig.seconds_to_clusters.
    trap = max(1, math.ceil(float(r["trap_air_s"]) / cluster_s - 1e-9))
    u = [float(v) for v in r["u_dir"]]
    return [
        "",
        "/* Reward constants (paper eq. 7-11, rat_hil.core.config.RewardConfig); the reward of the",
        " * last cluster is state entry 8, so on-board state building needs them. */",
        f"#define {P}_HAS_REWARD 1",
        f"#define {P}_W_VEL {c_float(r['w_vel'])}",
        f"#define {P}_K_TRAP {c_float(r['k_trap'])}",
        f"#define {P}_W_ENERGY {c_float(r['w_energy'])}",
        f"#define {P}_T_VEL {c_float(r['t_vel_m_s'])}",
        f"#define {P}_TRAP_CLUSTERS {trap}u /* {r['trap_air_s']} s of no contact */",
        f"#define {P}_FALL_COS {c_float(math.cos(math.radians(float(r['fall_tilt_deg']))))}"
        f" /* cos({r['fall_tilt_deg']} deg) */",
        f"#define {P}_U_DIR_X {c_float(u[0])}",
        f"#define {P}_U_DIR_Y {c_float(u[1])}",
        f"#define {P}_U_DIR_Z {c_float(u[2])}",
    ]


def _uses(mlp: Mlp, kind: str) -> bool:
    return any(la.kind == kind for la in mlp.layers)


def generate_c(
    mlp: Mlp,
    *,
    prefix: str = "ratfw_policy",
    contract: PolicyContract | None = None,
    source: str = "",
    policy_id: str = "",
) -> tuple[str, str]:
    """(policy.h, policy.c) for `mlp`."""
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", prefix):
        raise ValueError(f"prefix {prefix!r} is not a C identifier")
    P = prefix.upper()
    n_in, n_out, width = mlp.n_in, mlp.n_out, mlp.width
    n_hist = mlp.n_history
    n_state = n_in - n_hist
    head = [
        "/* Generated by rat-hil export (rat_hil/policy/to_c.py)"
        f" from {source or 'an ONNX policy'}.",
        " * Do not edit: re-run `rat-hil export ... --c DIR`.",
        f" * {len(mlp.layers)} layers, {mlp.n_params()} float32 constants, {mlp.macs()} "
        "multiply-adds per call. */",
    ]
    h = [*head, f"#ifndef {P}_H", f"#define {P}_H", ""]
    hist_arg = f"const float hist[{P}_N_HISTORY], " if n_hist else ""
    signature = f"const float in[{P}_N_IN], {hist_arg}float out[{P}_N_OUT]"
    h.append(f"#define {P}_N_IN {n_state}")
    h.append(f"#define {P}_N_OUT {n_out}")
    if n_hist:
        k_hist = contract.history_len if contract is not None and contract.history else 0
        h += [
            "/* History input (rat_hil.core.history): the last HISTORY_LEN cluster states, each",
            " * laid out as the state, newest first; at an episode's first state every slot",
            " * holds that state. */",
            f"#define {P}_N_HISTORY {n_hist}",
            f"#define {P}_HISTORY_LEN {k_hist or n_hist // max(n_state, 1)}",
        ]
    h.append(f"#define {P}_N_PARAMS {mlp.n_params()}")
    h.append(f"#define {P}_MACS {mlp.macs()}")
    if policy_id:
        h.append(f'#define {P}_ID "{policy_id}"')
    if contract is not None:
        h += [
            "",
            "/* Policy contract (see docs/policy-contract.md): the firmware must run with these",
            " * settings and build the state in this order. */",
            f"#define {P}_N_STEP {contract.n_step}",
            f"#define {P}_TICK_HZ {c_float(contract.tick_hz)}",
            f'#define {P}_OBS_MODE "{contract.obs_mode}"',
            f"#define {P}_OBS_MODE_MEAN {1 if contract.obs_mode == 'mean' else 0}",
            f"#define {P}_OBS_MODE_ESTIMATED {1 if contract.obs_mode == 'estimated' else 0}",
            f"#define {P}_ACTION_SCALE_RAD {c_float(contract.action_scale_rad)}",
            *_wrap_comment(
                "state layout: " + ", ".join(f"{i}={n}" for i, n in enumerate(contract.obs_layout))
            ),
            *_reward_macros(P, contract),
        ]
    h += [
        "",
        "#ifdef __cplusplus",
        'extern "C" {',
        "#endif",
        "",
        "/* out = policy(in): raw state s_t (eq. 6) -> normalised action in [-1, 1].",
        " * Uses static scratch buffers: not reentrant, call from one context; in and out",
        " * must not overlap. */",
        f"void {prefix}_run({signature});",
        "",
        f"#ifdef {P}_TEST_HOOKS",
        "/* The activation's tanh, for measuring its error (tests only). */",
        f"float {prefix}_tanh_test(float x);",
        "#endif",
        "",
        "#ifdef __cplusplus",
        "}",
        "#endif",
        "",
        f"#endif /* {P}_H */",
        "",
    ]
    c = [*head, f'#include "{prefix_to_header(prefix)}"', ""]
    if _uses(mlp, "tanh") or _uses(mlp, "sigmoid"):
        c.append(_C_TANH.format(p=prefix).strip("\n") + "\n")
    if _uses(mlp, "sigmoid"):
        c.append(_C_SIGMOID.format(p=prefix).strip("\n") + "\n")
    for k, la in enumerate(mlp.layers):
        if la.kind == "affine":
            assert la.weight is not None
            c.append(f"/* layer {k}: {la.node}, {la.n_in} -> {la.n_out} */")
            c.append(_array(f"k_w{k}", la.weight))
            if la.bias is not None:
                c.append(_array(f"k_b{k}", la.bias))
        elif la.kind == "binary":
            assert la.const is not None
            c.append(f"/* layer {k}: {la.node} */")
            c.append(_array(f"k_c{k}", la.const))
    if _uses(mlp, "tanh") or _uses(mlp, "sigmoid"):
        c += [
            f"#ifdef {P}_TEST_HOOKS",
            f"float {prefix}_tanh_test(float x)",
            "{",
            f"    return {prefix}_tanh(x);",
            "}",
            "#endif",
            "",
        ]
    if n_hist:
        # the first layer reads the state and then the history as one vector: the same
        # order of operations as over the graph's concatenation, and no copy loop
        c += [
            f"static float {prefix}_input(const float *in, const float *hist, int i)",
            "{",
            f"    return i < {n_state} ? in[i] : hist[i - {n_state}];",
            "}",
            "",
        ]
    buffers_at = len(c)  # the scratch buffers that the body uses are declared here
    c.append(f"void {prefix}_run({signature})")
    c.append("{")
    c.append("    int i;")
    if _uses(mlp, "affine"):
        c.append("    int j;")
        c.append("    float acc;")
    # Each layer reads `src` and writes `dst`: the first reads `in` directly and the last
    # writes `out` directly, so there is no copy loop (GCC would turn one into a memcpy call,
    # a libc dependency).
    src = "in"
    last = len(mlp.layers) - 1
    for k, la in enumerate(mlp.layers):
        if k == last:
            dst = "out"
        elif la.kind == "affine":
            dst = "s_buf1" if src == "s_buf0" else "s_buf0"
        else:
            dst = "s_buf0" if src == "in" else src  # in place
        x = src

        def at(i: str, x: str = x, first: bool = k == 0) -> str:
            return f"{prefix}_input(in, hist, {i})" if first and n_hist else f"{x}[{i}]"

        c.append(f"    /* {k}: {la.node} */")
        if la.kind == "affine":
            c.append(f"    for (j = 0; j < {la.n_out}; ++j) {{")
            c.append("        acc = 0.0f;")
            c.append(f"        for (i = 0; i < {la.n_in}; ++i) {{")
            c.append(f"            acc += k_w{k}[j][i] * {at('i')};")
            c.append("        }")
            val = "acc" if la.alpha == 1.0 else f"{c_float(la.alpha)} * acc"
            if la.bias is not None:
                b = f"k_b{k}[j]" if la.beta == 1.0 else f"{c_float(la.beta)} * k_b{k}[j]"
                val = f"{val} + {b}"
            c.append(f"        {dst}[j] = {val};")
            c.append("    }")
            src = dst
            continue
        c.append(f"    for (i = 0; i < {la.n_out}; ++i) {{")
        if la.kind == "binary":
            assert la.const is not None
            cv = f"k_c{k}[i]" if la.const.size > 1 else f"k_c{k}[0]"
            expr = f"{cv} {la.op} {at('i')}" if la.const_left else f"{at('i')} {la.op} {cv}"
            c.append(f"        {dst}[i] = {expr};")
        elif la.kind == "tanh":
            c.append(f"        {dst}[i] = {prefix}_tanh({at('i')});")
        elif la.kind == "sigmoid":
            c.append(f"        {dst}[i] = {prefix}_sigmoid({at('i')});")
        elif la.kind == "relu":
            c.append(f"        {dst}[i] = {at('i')} > 0.0f ? {at('i')} : 0.0f;")
        elif la.kind == "clip":
            # NaN passes through unchanged, as in onnxruntime's Clip; the firmware's own
            # NaN guard handles it.
            lo = c_float(la.lo) if la.lo is not None else None
            hi = c_float(la.hi) if la.hi is not None else None
            v = at("i")
            if lo is not None and hi is not None:
                c.append(f"        {dst}[i] = {v} < {lo} ? {lo} : ({v} > {hi} ? {hi} : {v});")
            elif lo is not None:
                c.append(f"        {dst}[i] = {v} < {lo} ? {lo} : {v};")
            elif hi is not None:
                c.append(f"        {dst}[i] = {v} > {hi} ? {hi} : {v};")
            else:
                c.append(f"        {dst}[i] = {v};")
        c.append("    }")
        src = dst
    if not mlp.layers:
        c.append(f"    for (i = 0; i < {n_out}; ++i) {{")
        c.append("        out[i] = in[i];")
        c.append("    }")
    c.append("}")
    c.append("")
    body = "\n".join(c[buffers_at:])
    used = [f"static float {b}[{width}];" for b in ("s_buf0", "s_buf1") if b in body]
    c[buffers_at:buffers_at] = [*used, ""] if used else []
    return "\n".join(h), "\n".join(c)


def prefix_to_header(prefix: str) -> str:
    return "policy.h" if prefix == "ratfw_policy" else f"{prefix}.h"


def onnx_to_c(
    onnx_path: str | Path,
    out_dir: str | Path,
    *,
    prefix: str = "ratfw_policy",
    vectors: int = 0,
) -> tuple[Path, Path]:
    """Translate an ONNX policy to OUT_DIR/policy.h and policy.c (and policy_vectors.h with
    `vectors` onnxruntime input/output pairs for a C test, if > 0)."""
    onnx_path, out_dir = Path(onnx_path), Path(out_dir)
    model = onnx.load(str(onnx_path))
    mlp = parse_mlp(model)
    try:
        contract = PolicyContract.from_metadata({p.key: p.value for p in model.metadata_props})
    except PolicyLoadError:
        contract = None
    k = contract.history_len if contract is not None else 0
    if mlp.n_in - mlp.n_history != STATE_SIZE or mlp.n_out != N_SERVOS:
        raise UnsupportedGraph(
            f"{onnx_path}: maps {mlp.n_in - mlp.n_history} -> {mlp.n_out}, a policy maps "
            f"{STATE_SIZE} -> {N_SERVOS}"
        )
    if mlp.n_history != k * STATE_SIZE:
        raise UnsupportedGraph(
            f"{onnx_path}: the graph's history input has {mlp.n_history} floats, its "
            f"contract's history of {k} states needs {k * STATE_SIZE}"
        )
    policy_id = file_policy_id(onnx_path)
    header, source = generate_c(
        mlp, prefix=prefix, contract=contract, source=onnx_path.name, policy_id=policy_id
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    hp = out_dir / prefix_to_header(prefix)
    cp = hp.with_suffix(".c")
    hp.write_text(header)
    cp.write_text(source)
    if vectors > 0:
        write_vectors(onnx_path, out_dir / f"{hp.stem}_vectors.h", vectors, prefix)
    return hp, cp


def write_vectors(onnx_path: Path, path: Path, n: int, prefix: str = "ratfw_policy") -> Path:
    """n random states and onnxruntime's actions for them, as a C header for firmware tests."""
    from rat_hil.policy.states import onnx_input_width, ort_run, random_states

    width = onnx_input_width(onnx_path)
    x = random_states(n * (width // STATE_SIZE), np.random.default_rng(12345)).reshape(n, width)
    y = ort_run(onnx_path, x)
    P = prefix.upper()
    hist = [_array(f"k_{prefix}_vec_hist", x[:, STATE_SIZE:])] if width > STATE_SIZE else []
    text = [
        f"/* Generated by rat_hil/policy/to_c.py: {n} states and onnxruntime's actions for",
        f" * {onnx_path.name}. */",
        f"#ifndef {P}_VECTORS_H",
        f"#define {P}_VECTORS_H",
        f"#define {P}_N_VECTORS {n}",
        _array(f"k_{prefix}_vec_in", x[:, :STATE_SIZE]),
        *hist,
        _array(f"k_{prefix}_vec_out", y),
        f"#endif /* {P}_VECTORS_H */",
        "",
    ]
    path.write_text("\n".join(text))
    return path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("onnx", type=Path)
    p.add_argument("out_dir", type=Path)
    p.add_argument("--prefix", default="ratfw_policy")
    p.add_argument("--vectors", type=int, default=0, help="also write N test vectors")
    args = p.parse_args()
    for path in onnx_to_c(args.onnx, args.out_dir, prefix=args.prefix, vectors=args.vectors):
        print(path)


if __name__ == "__main__":
    main()
