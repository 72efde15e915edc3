"""Footprint of the generated C policy on a Cortex-M4F, its host cost, and its parity.

    python -m export.footprint [--onnx policy.onnx | --checkpoint checkpoint.pt]

Default policy: the shipped plane policy if there is one, else a randomly initialised network
of the learner's architecture (rat_hil.training.stand_in): flash, RAM and time depend on the
layer sizes only, not on the weights. Writes docs/results/policy_footprint.{md,json}.

Cortex-M4F: arm-none-eabi-gcc -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard -Os
(the firmware's -ffp-contract=off and warning set), `arm-none-eabi-size` of the object file,
stack from -fstack-usage. Host: seconds per call of the same C (host cc -O2), and the
instruction count per call under valgrind's callgrind when valgrind is installed.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from rat_hil.native.build import CROSS_GCC
from rat_hil.training.parity import C_STRICT_FP, C_WARNINGS, HOST_CFLAGS, host_cc

ARM_FLAGS = [
    "-std=c99",
    "-mcpu=cortex-m4",
    "-mthumb",
    "-mfpu=fpv4-sp-d16",
    "-mfloat-abi=hard",
    "-Os",
    *C_STRICT_FP,
    *C_WARNINGS,
]

_MAIN = r"""
#include "policy.h"
int main(void);
static volatile float g_in[RATFW_POLICY_N_IN];
static volatile float g_out[RATFW_POLICY_N_OUT];
int main(void)
{
    float in[RATFW_POLICY_N_IN];
    float out[RATFW_POLICY_N_OUT];
    int i;
    long n = N_CALLS;
    for (i = 0; i < RATFW_POLICY_N_IN; ++i) {
        in[i] = g_in[i];
    }
    while (n-- > 0) {
        ratfw_policy_run(in, out);
        in[0] = out[0];
    }
    for (i = 0; i < RATFW_POLICY_N_OUT; ++i) {
        g_out[i] = out[i];
    }
    return 0;
}
"""


def _run(cmd: list[str], **kw: Any) -> subprocess.CompletedProcess[str]:
    res = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{res.stderr[-3000:]}")
    return res


def _size(path: Path) -> dict[str, int]:
    out = _run(["arm-none-eabi-size", "-A", str(path)]).stdout
    sec = {m.group(1): int(m.group(2)) for m in re.finditer(r"^(\.\S+)\s+(\d+)", out, re.M)}
    text = sum(v for k, v in sec.items() if k.startswith((".text", ".rodata")))
    data = sum(v for k, v in sec.items() if k.startswith(".data"))
    bss = sum(v for k, v in sec.items() if k.startswith(".bss"))
    return {"text": text, "data": data, "bss": bss, "flash": text + data, "ram": data + bss}


def cortex_m4(c_dir: Path, work: Path) -> dict[str, Any]:
    """Object-file sizes (own tanh, and with -DRATFW_POLICY_USE_LIBM) and stack use."""
    if shutil.which(CROSS_GCC) is None:
        return {
            "available": False,
            "note": f"{CROSS_GCC} not installed (apt install gcc-arm-none-eabi)",
        }
    version = _run([CROSS_GCC, "--version"]).stdout.splitlines()[0]
    obj = work / "policy.o"
    _run(
        [CROSS_GCC, *ARM_FLAGS, "-fstack-usage", "-c", str(c_dir / "policy.c"), "-o", str(obj)],
        cwd=work,
    )
    sizes = _size(obj)
    su = (work / "policy.su").read_text() if (work / "policy.su").exists() else ""
    stack = {m.group(1): int(m.group(2)) for m in re.finditer(r":(\w+)\s+(\d+)\s+\w+", su)}
    undefined = _run(["arm-none-eabi-nm", "-u", str(obj)]).stdout.split()
    report: dict[str, Any] = {
        "available": True,
        "compiler": version,
        "flags": " ".join(ARM_FLAGS),
        "object": sizes,
        "stack_bytes": stack,
        "undefined_symbols": [s for s in undefined if s != "U"],
    }
    # The on-board loop (firmware/policy/ratfw_autonomous.c: state building + reward).
    fw = Path(__file__).resolve().parents[1] / "firmware"
    glue = fw / "policy" / "ratfw_autonomous.c"
    if glue.is_file():
        gobj = work / "ratfw_autonomous.o"
        _run(
            [
                CROSS_GCC,
                *ARM_FLAGS,
                "-I",
                str(c_dir),
                "-I",
                str(fw / "core" / "include"),
                "-c",
                str(glue),
                "-o",
                str(gobj),
            ]
        )
        report["autonomous_glue"] = _size(gobj)
        report["autonomous_glue_undefined"] = [
            x for x in _run(["arm-none-eabi-nm", "-u", str(gobj)]).stdout.split() if x != "U"
        ]
    # Linked images (newlib nano, no OS): what libm's tanhf would add over the own tanh.
    main_c = work / "main.c"
    main_c.write_text(_MAIN.replace("N_CALLS", "1"))
    linked = {}
    for name, extra in (("own_tanh", []), ("libm_tanhf", ["-DRATFW_POLICY_USE_LIBM"])):
        elf = work / f"{name}.elf"
        try:
            _run(
                [
                    CROSS_GCC,
                    *ARM_FLAGS,
                    *extra,
                    "-ffunction-sections",
                    "-fdata-sections",
                    "-Wl,--gc-sections",
                    "--specs=nano.specs",
                    "--specs=nosys.specs",
                    "-I",
                    str(c_dir),
                    str(c_dir / "policy.c"),
                    str(main_c),
                    "-o",
                    str(elf),
                    "-lm",
                ]
            )
            linked[name] = _size(elf)
        except RuntimeError as exc:
            linked[name] = {"error": str(exc)[-300:]}
    report["linked"] = linked
    return report


def host(c_dir: Path, work: Path, repeats: int = 5) -> dict[str, Any]:
    """Host seconds per call (best and median of `repeats`) and callgrind instructions."""
    from rat_hil.training.parity import build_c

    lib = build_c(c_dir, workdir=work)
    times = sorted(lib.seconds_per_call(50_000) for _ in range(repeats))
    report: dict[str, Any] = {
        "cpu": _cpu(),
        "compiler": _run([host_cc(), "--version"]).stdout.splitlines()[0],
        "flags": "-O2 " + " ".join(f for f in HOST_CFLAGS if f.startswith("-ffp")),
        "seconds_per_call_best": times[0],
        "seconds_per_call_median": times[len(times) // 2],
    }
    if shutil.which("valgrind"):
        counts = []
        for n in (0, 1000):
            exe = work / f"bench{n}"
            (work / "main_host.c").write_text(_MAIN.replace("N_CALLS", str(n)))
            _run(
                [
                    host_cc(),
                    "-std=c99",
                    "-O2",
                    "-ffp-contract=off",
                    "-I",
                    str(c_dir),
                    str(c_dir / "policy.c"),
                    str(work / "main_host.c"),
                    "-o",
                    str(exe),
                ]
            )
            res = subprocess.run(
                ["valgrind", "--tool=callgrind", f"--callgrind-out-file={work}/cg.{n}", str(exe)],
                capture_output=True,
                text=True,
            )
            m = re.search(r"Collected\s*:\s*(\d+)", res.stderr)
            counts.append(int(m.group(1)) if m else -1)
        if min(counts) >= 0:
            report["instructions_per_call"] = (counts[1] - counts[0]) / 1000
    return report


def _cpu() -> str:
    from rat_hil.bench.common import machine

    return str(machine()["cpu"])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--onnx", type=Path)
    p.add_argument("--checkpoint", type=Path)
    p.add_argument("--states", type=int, default=10_000)
    p.add_argument("--no-write", action="store_true", help="print only")
    args = p.parse_args()

    import json

    from rat_hil.bench.common import write_result
    from rat_hil.policies import shipped_policy
    from rat_hil.policy.c_graph import parse_mlp
    from rat_hil.policy.to_c import onnx_to_c
    from rat_hil.training.export import torch_module
    from rat_hil.training.parity import parity, random_states, recorded_states
    from rat_hil.training.stand_in import random_checkpoint

    with tempfile.TemporaryDirectory(prefix="rat_footprint_") as tmp:
        work = Path(tmp)
        ckpt, onnx_path = args.checkpoint, args.onnx
        src_name = str(onnx_path or ckpt or "")
        if onnx_path is None and ckpt is None:
            onnx_path = shipped_policy("plane")
            src_name = "shipped plane policy"
        if onnx_path is None:
            from rat_hil.training.export import export_checkpoint

            if ckpt is None:
                ckpt = random_checkpoint(work / "run" / "checkpoint.pt", seed=0)
                src_name = (
                    "random network of the learner's architecture (rat_hil.training.stand_in)"
                )
            onnx_path = work / "policy.onnx"
            export_checkpoint(ckpt, onnx_path)
        c_dir = work / "c"
        onnx_to_c(onnx_path, c_dir)
        import onnx

        mlp = parse_mlp(onnx.load(str(onnx_path)))
        arm = cortex_m4(c_dir, work)
        hst = host(c_dir, work)
        n_rec = min(2000, args.states // 5)
        rand = random_states(args.states - n_rec, np.random.default_rng(0))
        x = np.concatenate([recorded_states(n_rec, "plane"), rand])
        par = parity(onnx_path, x, torch_module=torch_module(ckpt) if ckpt else None, c_dir=c_dir)
    data = {
        "policy": src_name,
        "layers": [f"{la.kind} {la.n_in}->{la.n_out}" for la in mlp.layers],
        "params": mlp.n_params(),
        "macs": mlp.macs(),
        "cortex_m4": arm,
        "host": hst,
        "parity": par,
    }
    md = _markdown(data)
    if args.no_write:
        print(md)
        print(json.dumps(data, indent=2))
        return
    cmd = (
        "python -m export.footprint"
        + (f" --onnx {args.onnx}" if args.onnx else "")
        + (f" --checkpoint {args.checkpoint}" if args.checkpoint else "")
    )
    print(write_result("policy_footprint", cmd, data, md))


def _markdown(d: dict[str, Any]) -> str:
    arm, hst, par = d["cortex_m4"], d["host"], d["parity"]
    lines = [
        "# Policy in C: footprint, cost and parity",
        "",
        f"Policy: {d['policy']}; layers: {', '.join(d['layers'])}; "
        f"{d['params']} float32 constants, {d['macs']} multiply-adds per inference.",
        "",
    ]
    if arm.get("available"):
        o = arm["object"]
        lines += [
            "## Cortex-M4F (generated policy.c alone)",
            "",
            f"Compiler: {arm['compiler']}  ",
            f"Flags: `{arm['flags']}`",
            "",
            "| | bytes |",
            "|---|---|",
            f"| flash (text + rodata + data) | **{o['flash']}** |",
            f"| RAM (data + bss) | **{o['ram']}** |",
            f"| stack of ratfw_policy_run | {arm['stack_bytes'].get('ratfw_policy_run', '?')} |",
            "",
            f"Undefined symbols (runtime library needs): {arm['undefined_symbols'] or 'none'}.",
            "",
        ]
        if "autonomous_glue" in arm:
            g = arm["autonomous_glue"]
            lines += [
                f"On-board loop (firmware/policy/ratfw_autonomous.c: builds s_t and the reward): "
                f"{g['flash']} B flash, {g['ram']} B RAM (its state struct is caller-owned, "
                f"{4 * (8 + 8 + 23 + 2) + 8} B); needs {arm['autonomous_glue_undefined']}.",
                "",
            ]
        lk = arm["linked"]
        if all("flash" in v for v in lk.values()):
            extra = lk["libm_tanhf"]["flash"] - lk["own_tanh"]["flash"]
            lines += [
                "Linked test image (newlib nano, --gc-sections, includes start-up code): "
                f"own tanh {lk['own_tanh']['flash']} B flash, newlib tanhf "
                f"{lk['libm_tanhf']['flash']} B (libm adds {extra:+d} B).",
                "",
            ]
    else:
        lines += [f"Cortex-M4F: not measured ({arm.get('note')}).", ""]
    lines += [
        "## Host",
        "",
        f"CPU: {hst['cpu']}; {hst['compiler']}, `{hst['flags']}`.",
        "",
        f"Time per inference: best {1e6 * hst['seconds_per_call_best']:.2f} us, median "
        f"{1e6 * hst['seconds_per_call_median']:.2f} us (2 shared cores, other jobs "
        "running).",
    ]
    if "instructions_per_call" in hst:
        lines.append(
            f"Instructions per inference (callgrind, x86-64 -O2): "
            f"{hst['instructions_per_call']:.0f}."
        )
    lines += [
        "",
        "## Parity",
        "",
        f"{par['n_states']} states (recorded twin states and random "
        "ones), max abs difference of the actions:",
        "",
        "| pair | max abs | mean abs |",
        "|---|---|---|",
    ]
    for k in ("torch_vs_ort", "ort_vs_c", "torch_vs_c"):
        if f"{k}_max_abs" in par:
            mean = par.get(f"{k}_mean_abs")
            lines.append(
                f"| {k.replace('_vs_', ' vs ')} | {par[f'{k}_max_abs']:.2e} | "
                f"{'' if mean is None else f'{mean:.2e}'} |"
            )
    lines += ["", f"Tolerance {par['tolerance']:g}: {'met' if par['ok'] else 'NOT met'}.", ""]
    lines += [
        "## Cortex-M4F time (estimate, not measured)",
        "",
        "The inner loop of each layer compiles to 5 instructions per multiply-add (2 VLDM, VMLA,",
        "SUBS, BNE; see `arm-none-eabi-objdump -d policy.o`), about 9-10 cycles on a Cortex-M4F",
        f"with zero-wait-state flash. {d['macs']} multiply-adds plus 128 tanh calls (~50 cycles",
        "each) is roughly 60,000-70,000 cycles: about 0.4 ms at 168 MHz, well inside one",
        "cluster (83 ms at N_step 5, 60 Hz). Measure on the board with the DWT cycle counter.",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
