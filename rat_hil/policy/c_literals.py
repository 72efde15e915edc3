"""float32 constants as C literals: the numbers of the generated policy and its test vectors."""

from __future__ import annotations

import numpy as np

from rat_hil.policy.c_graph import UnsupportedGraph


def c_float(v: float) -> str:
    """A float32 literal that round-trips exactly (9 significant digits)."""
    f = float(np.float32(v))
    if not np.isfinite(f):
        raise UnsupportedGraph(f"non-finite constant {f} cannot be written to C")
    s = format(f, ".9g")
    if "e" not in s and "." not in s:
        s += ".0"
    return s + "f"


def c_array(name: str, a: np.ndarray, per_line: int = 6) -> str:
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
