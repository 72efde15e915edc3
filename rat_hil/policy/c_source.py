"""policy.c of the generated C policy: the weights as `static const float` arrays (flash on a
Cortex-M), the activations in two static ping-pong buffers (RAM), and `<prefix>_run`.

tanh: by default the generated code uses its own float32 tanh (exp by range reduction and a
degree-7 polynomial, see _C_TANH), so no libm is linked; its absolute error against the exact
tanh is below 2.5e-7 (tests/test_export_parity.py). Define RATFW_POLICY_USE_LIBM to use
tanhf/expf from <math.h> instead.
"""

from __future__ import annotations

from rat_hil.policy.c_graph import Mlp
from rat_hil.policy.c_header import prefix_to_header, run_signature
from rat_hil.policy.c_literals import c_array, c_float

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


def _uses(mlp: Mlp, kind: str) -> bool:
    return any(la.kind == kind for la in mlp.layers)


def policy_source(mlp: Mlp, head: list[str], *, prefix: str) -> str:
    """The text of policy.c; `head` is the generated-file comment both files start with."""
    P = prefix.upper()
    n_out, width = mlp.n_out, mlp.width
    n_hist = mlp.n_history
    n_state = mlp.n_in - n_hist
    signature = run_signature(prefix, n_hist)
    c = [*head, f'#include "{prefix_to_header(prefix)}"', ""]
    if _uses(mlp, "tanh") or _uses(mlp, "sigmoid"):
        c.append(_C_TANH.format(p=prefix).strip("\n") + "\n")
    if _uses(mlp, "sigmoid"):
        c.append(_C_SIGMOID.format(p=prefix).strip("\n") + "\n")
    for k, la in enumerate(mlp.layers):
        if la.kind == "affine":
            assert la.weight is not None
            c.append(f"/* layer {k}: {la.node}, {la.n_in} -> {la.n_out} */")
            c.append(c_array(f"k_w{k}", la.weight))
            if la.bias is not None:
                c.append(c_array(f"k_b{k}", la.bias))
        elif la.kind == "binary":
            assert la.const is not None
            c.append(f"/* layer {k}: {la.node} */")
            c.append(c_array(f"k_c{k}", la.const))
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
    return "\n".join(c)
