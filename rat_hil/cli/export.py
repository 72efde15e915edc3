"""`rat-hil export CHECKPOINT -o policy.onnx [--c DIR]`: a policy with its contract (+ C).

CHECKPOINT is a training checkpoint (rat-hil train's DIR/checkpoint.pt) or an existing ONNX
policy (re-exported with a full contract; `--c` alone then only generates the C). After the
export, a quick parity check (torch vs onnxruntime, onnxruntime vs the generated C, on random
states) runs unless --no-check; the full 10,000-state check is `python -m rat_hil.training.parity`.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

from rat_hil.core.config import OBS_MODES


def add_parser(p: argparse.ArgumentParser) -> None:
    from mujoco_twin.names import SCENES

    p.add_argument("checkpoint", type=Path, help="checkpoint.pt of rat-hil train, or a .onnx")
    p.add_argument("-o", "--out", type=Path, help="ONNX file to write (needed for a .pt)")
    p.add_argument(
        "--force",
        action="store_true",
        help="overwrite an existing --out file; its evaluation is dropped (it described the "
        "overwritten policy: run `rat-hil evaluate` again, or give --evaluation)",
    )
    p.add_argument("--c", dest="c_dir", type=Path, help="also write policy.h/policy.c here")
    p.add_argument("--prefix", default="ratfw_policy", help="C symbol prefix")
    p.add_argument("--vectors", type=int, default=16, help="C test vectors (0: none)")
    p.add_argument(
        "--evaluation",
        type=Path,
        help="evaluation JSON (default: evaluation.json next to a checkpoint, or the ONNX "
        "file's own)",
    )
    p.add_argument("--n-step", type=int, help="N_step for an ONNX file without a contract")
    p.add_argument(
        "--obs-mode", choices=list(OBS_MODES), help="obs mode for an ONNX file without one"
    )
    p.add_argument("--tick-hz", type=float, help="tick rate for an ONNX file without one")
    p.add_argument(
        "--terrain", choices=SCENES, help="training scene for an ONNX file that does not say"
    )
    p.add_argument("--check-states", type=int, default=1000, help="states of the quick parity")
    p.add_argument("--no-check", action="store_true", help="skip the quick parity check")
    p.add_argument("--json", action="store_true", help="machine-readable report on stdout")


def main(args: argparse.Namespace) -> int:
    from rat_hil.policy.c_graph import UnsupportedGraph
    from rat_hil.policy.runtime import PolicyLoadError
    from rat_hil.policy.to_c import onnx_to_c
    from rat_hil.training.export import ExportError, export_checkpoint, export_onnx

    src: Path = args.checkpoint
    if not src.is_file():
        print(f"error: {src} not found", file=sys.stderr)
        return 2
    is_onnx = src.suffix == ".onnx"
    if args.out is None and not (is_onnx and args.c_dir is not None):
        print("error: give -o OUT.onnx (or --c DIR for an existing .onnx)", file=sys.stderr)
        return 2
    if args.terrain is not None and not is_onnx:
        print(
            "error: --terrain is for an ONNX file; a checkpoint records its scene", file=sys.stderr
        )
        return 2
    overwrite = args.out is not None and args.out.exists()
    if overwrite and not args.force:
        print(
            f"error: {args.out} exists; not overwriting its policy and contract. Give another "
            "-o, or --force to overwrite it (its evaluation is then dropped)",
            file=sys.stderr,
        )
        return 2
    report: dict[str, Any] = {"source": str(src)}
    tmp = tempfile.TemporaryDirectory(prefix="rat_export_")
    try:
        out = args.out if args.out is not None else Path(tmp.name) / "policy.onnx"
        overrides = {
            "n_step": args.n_step,
            "obs_mode": args.obs_mode,
            "tick_hz": args.tick_hz,
            "terrain": args.terrain,
        }
        # An overwritten file's evaluation is stale: only an explicit --evaluation goes in.
        if is_onnx:
            contract = export_onnx(
                src,
                out,
                evaluation=args.evaluation,
                overrides=overrides,
                keep_evaluation=not overwrite,
            )
        else:
            contract = export_checkpoint(
                src, out, evaluation=args.evaluation, default_evaluation=not overwrite
            )
        if args.out is not None:
            report["onnx"] = str(out)
        if overwrite:
            report["overwrote"] = str(out)
            report["evaluation_dropped"] = args.evaluation is None
        report["contract"] = json.loads(contract.to_json())
        if args.c_dir is not None:
            paths = onnx_to_c(out, args.c_dir, prefix=args.prefix, vectors=args.vectors)
            report["c"] = [str(p) for p in paths]
        if not args.no_check:
            report["parity"] = _quick_parity(src, out, args, is_onnx)
    except (ExportError, UnsupportedGraph, PolicyLoadError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    finally:
        tmp.cleanup()
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        _print_report(report)
    parity = report.get("parity")
    if parity is not None and not parity["ok"]:
        print(f"error: parity above {parity['tolerance']:g}", file=sys.stderr)
        return 1
    return 0


def _quick_parity(src: Path, out: Path, args: argparse.Namespace, is_onnx: bool) -> dict:
    import numpy as np

    from rat_hil.training.parity import parity, random_states

    module = None
    if not is_onnx:
        from rat_hil.training.export import torch_module

        module = torch_module(src)
    from rat_hil.core.config import STATE_SIZE
    from rat_hil.policy.states import onnx_input_width

    rows = onnx_input_width(out) // STATE_SIZE  # a policy with history: state + K states
    states = random_states(args.check_states * rows, np.random.default_rng(0))
    states = states.reshape(args.check_states, rows * STATE_SIZE)
    return parity(out, states, torch_module=module, c_dir=args.c_dir)


def _print_report(report: dict[str, Any]) -> None:
    c = report["contract"]
    if "onnx" in report:
        print(f"wrote {report['onnx']}" + (" (overwritten)" if "overwrote" in report else ""))
    if report.get("evaluation_dropped"):
        print("evaluation dropped (it described the overwritten policy): run `rat-hil evaluate`")
    for path in report.get("c", []):
        print(f"wrote {path}")
    h = c.get("history")
    hist = f" + a history of {h['length']} states ({h['order']})" if h else ""
    print(
        f"contract {c['schema']}: {len(c['obs_layout'])} inputs{hist} -> {c['n_servos']} actions "
        f"(x {c['action_scale_rad']:.4f} rad), N_step {c['n_step']}, {c['obs_mode']}, "
        f"{c['tick_hz']:g} Hz, trained on {c.get('terrain') or '?'}, seed {c['seed']}, "
        f"revision {c['code_revision'][:12] or '?'}"
    )
    if c.get("evaluation"):
        e = c["evaluation"]
        print(f"evaluation: {json.dumps({k: e[k] for k in list(e)[:6]})}")
    p = report.get("parity")
    if p is not None:
        parts = [f"{k[:-8]} {v:.2e}" for k, v in p.items() if k.endswith("_max_abs")]
        status = "ok" if p["ok"] else "FAILED"
        print(
            f"parity on {p['n_states']} random states (max abs): {', '.join(parts)} "
            f"(tolerance {p['tolerance']:g}: {status})"
        )
