"""Numeric parity of one policy in its three forms: torch, onnxruntime and the generated C.

    python -m rat_hil.training.parity policy.onnx [--checkpoint checkpoint.pt] [--n 10000]

The C side is the code that `rat_hil.policy.to_c` generates, compiled with the host C compiler into
a small shared library (with a batch shim) and called through ctypes. States: random ones that
cover and exceed the training range (so that the baked-in observation clip is exercised) and
states recorded from a short twin rollout.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rat_hil.core.config import N_SERVOS, STATE_SIZE
from rat_hil.policy.states import ort_run, random_states  # re-exported for callers

#: The tolerance the issue asks for, on the absolute difference of actions in [-1, 1].
TOLERANCE = 1e-5

#: The firmware's warning set (firmware/policy/CMakeLists.txt), errors: the generated C must
#: build in it on the host and for the MCU (export/footprint.py) alike.
C_WARNINGS = [
    "-Wall",
    "-Wextra",
    "-Werror",
    "-pedantic",
    "-Wshadow",
    "-Wconversion",
    "-Wno-sign-conversion",
    "-Wstrict-prototypes",
    "-Wmissing-prototypes",
    "-Wundef",
    "-Wdouble-promotion",
]
#: No FMA contraction, no fast math: the host's float arithmetic is the MCU build's.
C_STRICT_FP = ["-ffp-contract=off", "-fno-fast-math"]

#: Flags for the host build of the generated C: the firmware's warning set, no FMA
#: contraction (same arithmetic as the MCU build, which uses -ffp-contract=off too).
HOST_CFLAGS = ["-std=c99", "-O2", "-fPIC", "-shared", *C_WARNINGS, *C_STRICT_FP]

_SHIM = r"""
#define _POSIX_C_SOURCE 199309L
#include <time.h>
#include "{header}"

void {p}_batch(const float *in, float *out, int n);
double {p}_bench(int n);

#ifdef {P}_N_HISTORY
/* rows of state then history, as the learner observes them (rat_hil.core.history) */
#define {P}_ROW ({P}_N_IN + {P}_N_HISTORY)
#define {P}_CALL(x, y) {p}_run((x), (x) + {P}_N_IN, (y))
static float s_hist[{P}_N_HISTORY];
#define {P}_CALL1(x, y) {p}_run((x), s_hist, (y))
#else
#define {P}_ROW {P}_N_IN
#define {P}_CALL(x, y) {p}_run((x), (y))
#define {P}_CALL1(x, y) {p}_run((x), (y))
#endif
void {p}_batch(const float *in, float *out, int n)
{{
    int k;
    for (k = 0; k < n; ++k) {{
        {P}_CALL(in + k * {P}_ROW, out + k * {P}_N_OUT);
    }}
}}

/* Seconds per call, measured over n calls on a fixed state. */
double {p}_bench(int n)
{{
    static float in[{P}_N_IN];
    static float out[{P}_N_OUT];
    struct timespec t0, t1;
    int k;
    for (k = 0; k < {P}_N_IN; ++k) {{
        in[k] = 0.01f * (float)k;
    }}
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (k = 0; k < n; ++k) {{
        {P}_CALL1(in, out);
        in[0] = out[0]; /* a data dependency, so the calls cannot be folded */
    }}
    clock_gettime(CLOCK_MONOTONIC, &t1);
    return ((double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec)) / n;
}}
"""


def host_cc() -> str:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise RuntimeError("no host C compiler (cc/gcc) found for the C parity check")
    return cc


@dataclass
class CPolicy:
    """The generated C policy as a host shared library."""

    lib: ctypes.CDLL
    prefix: str
    workdir: Path

    #: floats per row: the state, and with history the history input after it
    width: int = STATE_SIZE

    def run(self, x: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(x, np.float32).reshape(-1, self.width)
        y = np.zeros((x.shape[0], N_SERVOS), np.float32)
        f = getattr(self.lib, f"{self.prefix}_batch")
        f(
            x.ctypes.data_as(ctypes.c_void_p),
            y.ctypes.data_as(ctypes.c_void_p),
            ctypes.c_int(x.shape[0]),
        )
        return y

    def tanh(self, x: np.ndarray) -> np.ndarray:
        """The generated code's own tanh, element by element (built with TEST_HOOKS)."""
        f = getattr(self.lib, f"{self.prefix}_tanh_test")
        f.restype, f.argtypes = ctypes.c_float, [ctypes.c_float]
        return np.array([f(float(v)) for v in np.asarray(x, np.float32)], np.float32)

    def seconds_per_call(self, n: int = 100_000) -> float:
        f = getattr(self.lib, f"{self.prefix}_bench")
        f.restype = ctypes.c_double
        return float(f(ctypes.c_int(n)))


def build_c(
    c_dir: str | Path,
    prefix: str = "ratfw_policy",
    workdir: Path | None = None,
    extra_flags: list[str] | None = None,
) -> CPolicy:
    """Compile OUT_DIR/policy.c (+ the batch shim) into a shared library and load it."""
    from rat_hil.policy.c_header import prefix_to_header

    c_dir = Path(c_dir)
    header = prefix_to_header(prefix)
    workdir = workdir or Path(tempfile.mkdtemp(prefix="ratfw_policy_"))
    shim = workdir / "shim.c"
    shim.write_text(_SHIM.format(header=header, p=prefix, P=prefix.upper()))
    lib = workdir / f"lib{prefix}.so"
    # extra_flags go last so that libraries (-lm) follow the sources.
    cmd = [
        host_cc(),
        *HOST_CFLAGS,
        f"-D{prefix.upper()}_TEST_HOOKS",
        "-I",
        str(c_dir),
        str(c_dir / f"{Path(header).stem}.c"),
        str(shim),
        "-o",
        str(lib),
        *(extra_flags or []),
    ]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(
            f"compiling the generated C failed:\n{' '.join(cmd)}\n{res.stderr[-3000:]}"
        )
    text = (c_dir / header).read_text()
    hist = re.search(rf"#define {prefix.upper()}_N_HISTORY (\d+)", text)
    width = STATE_SIZE + (int(hist.group(1)) if hist else 0)
    return CPolicy(ctypes.CDLL(str(lib)), prefix, workdir, width)


def recorded_states(
    n: int, terrain: str = "plane", seed: int = 0, policy: str | Path | None = None
) -> np.ndarray:
    """n states from twin rollouts (the open-loop gait, or `policy` if given)."""
    from rat_hil.policy.runtime import GaitController, OnnxPolicy
    from rat_hil.sim.env import RatEnv

    env = RatEnv(terrain)  # the default episode length (E_ts)
    ctrl: Any = OnnxPolicy(policy) if policy else GaitController(env.timing.cluster_s)
    out: list[np.ndarray] = []
    try:
        episode = 0
        while len(out) < n:
            obs, _ = env.reset(seed=seed + episode)
            ctrl.reset()
            out.append(obs)
            done = False
            while not done and len(out) < n:
                obs, _, term, trunc, _ = env.step(ctrl.act(obs))
                out.append(obs)
                done = term or trunc
            episode += 1
    finally:
        env.close()
    return np.asarray(out[:n], np.float32)


def torch_run(module: Any, x: np.ndarray) -> np.ndarray:
    """The torch module's actions for rows x (state, then any history: split as the graph's
    two inputs when x is wider than a state)."""
    import torch

    t = torch.as_tensor(np.asarray(x, np.float32))
    with torch.no_grad():
        y = module(t) if t.shape[1] == STATE_SIZE else module(t[:, :STATE_SIZE], t[:, STATE_SIZE:])
        return y.numpy().astype(np.float32)


def max_abs(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64))))


def parity(
    onnx_path: str | Path,
    states: np.ndarray,
    *,
    torch_module: Any = None,
    c_dir: str | Path | None = None,
) -> dict[str, Any]:
    """Max abs action differences torch-ORT and ORT-C on `states` (C generated if no c_dir)."""
    from rat_hil.policy.to_c import onnx_to_c

    with tempfile.TemporaryDirectory(prefix="rat_parity_") as tmp:
        if c_dir is None:
            c_dir = Path(tmp) / "c"
            onnx_to_c(onnx_path, c_dir)
        cpol = build_c(c_dir, workdir=Path(tmp))
        y_ort = ort_run(onnx_path, states)
        y_c = cpol.run(states)
        report: dict[str, Any] = {
            "n_states": int(states.shape[0]),
            "ort_vs_c_max_abs": max_abs(y_ort, y_c),
            "ort_vs_c_mean_abs": float(np.mean(np.abs(y_ort - y_c))),
            "c_seconds_per_call": cpol.seconds_per_call(20_000),
        }
        if torch_module is not None:
            y_t = torch_run(torch_module, states)
            report["torch_vs_ort_max_abs"] = max_abs(y_t, y_ort)
            report["torch_vs_ort_mean_abs"] = float(np.mean(np.abs(y_t - y_ort)))
            report["torch_vs_c_max_abs"] = max_abs(y_t, y_c)
    report["tolerance"] = TOLERANCE
    report["ok"] = all(v <= TOLERANCE for k, v in report.items() if k.endswith("_max_abs"))
    return report


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("onnx", type=Path)
    p.add_argument("--checkpoint", type=Path, help="training checkpoint (adds torch)")
    p.add_argument("--n", type=int, default=10_000, help="states in total")
    p.add_argument("--recorded", type=int, default=2000, help="of which from a twin rollout")
    args = p.parse_args()
    rng = np.random.default_rng(0)
    x = np.concatenate(
        [
            recorded_states(args.recorded, policy=args.onnx),
            random_states(args.n - args.recorded, rng),
        ]
    )
    module = None
    if args.checkpoint is not None:
        from rat_hil.training.export import torch_module

        module = torch_module(args.checkpoint)
    print(json.dumps(parity(args.onnx, x, torch_module=module), indent=2))


if __name__ == "__main__":
    main()
