"""`rat-hil sweep CONFIG.toml [--address ADDR] [--resume] [--out DIR]` and
`rat-hil sweep report DIR [--json]`: the comparison of learners as Ray tasks (docs/sweep.md).

Ray is an optional extra (`pip install -c constraints.txt '.[sweep]'` in a checkout), imported
only when a sweep runs; the report needs no Ray.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

#: the sweep's copy of its config: a second run must say --resume to continue it
STORED_CONFIG = "sweep.toml"


def add_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "config",
        metavar="CONFIG.toml | report",
        help="a sweep config, or the word 'report' followed by a sweep directory",
    )
    p.add_argument("dir", nargs="?", type=Path, help="(report) the sweep directory")
    p.add_argument(
        "--out",
        type=Path,
        help="sweep directory (default runs/sweep/<config name>); on a cluster a "
        "filesystem every node sees",
    )
    p.add_argument("--address", help="join this Ray cluster (e.g. HEAD:6379, or 'auto')")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the sweep in --out: finished trials are skipped, partial "
        "ones resume from their checkpoints",
    )
    p.add_argument("--cpus", type=int, help="local Ray only: CPUs to use (default: all)")
    p.add_argument("--json", action="store_true", help="(report) print the report as JSON")


def main(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.markup import escape  # messages name [sweep], [budget]: not rich markup

    err = Console(stderr=True)
    if args.config == "report":
        return _report(args, err)
    if args.dir is not None:
        err.print(
            f"[red]error:[/red] unexpected argument {args.dir}; "
            "did you mean 'rat-hil sweep report DIR'?"
        )
        return 2
    from rat_hil.sweep import config as sweep_config
    from rat_hil.sweep.runner import RayMissing, run_sweep

    path = Path(args.config)
    try:
        cfg = sweep_config.load(path)
    except sweep_config.SweepConfigError as exc:
        err.print(f"[red]error:[/red] {escape(str(exc))}")
        return 2
    out = args.out or Path("runs") / "sweep" / path.stem
    stored = out / STORED_CONFIG
    if stored.is_file() and not args.resume:
        err.print(
            f"[red]error:[/red] {out} already holds a sweep; pass --resume to continue "
            "it, or choose another --out"
        )
        return 2
    if stored.is_file() and stored.read_text() != path.read_text():
        err.print(
            f"[yellow]note:[/yellow] {path} differs from the config {out} was started "
            "with; trials whose settings changed refuse their old checkpoints"
        )
    trials = cfg.trials()
    err.print(
        f"sweep {path.name}: {len(trials)} trials "
        f"({len(cfg.scenes)} scenes x {len(cfg.randomisation)} randomisations x "
        f"{len(cfg.methods)} methods x {len(cfg.seeds)} seeds) -> {out}"
    )
    try:
        from rat_hil.sweep.runner import import_ray

        import_ray()
    except RayMissing as exc:
        err.print(f"[red]error:[/red] {escape(str(exc))}")
        return 2
    out.mkdir(parents=True, exist_ok=True)
    stored.write_text(path.read_text())
    outcome = run_sweep(cfg, out, address=args.address, cpus=args.cpus, console=err)
    err.print(
        f"finished {len(outcome.done)}, skipped (finished before) {len(outcome.skipped)}, "
        f"failed {len(outcome.failed)}"
    )
    for tid, why in outcome.failed.items():
        err.print(
            f"  [red]FAILED[/red] {escape(tid)}: {escape(why)} "
            f"(traceback: {escape(str(out / tid / 'error.txt'))})"
        )
    if not outcome.failed:
        err.print(f"report: rat-hil sweep report {out}")
    return outcome.exit_code


def _report(args: argparse.Namespace, err: object) -> int:
    from rat_hil.sweep.report import report, table

    if args.dir is None:
        print("error: rat-hil sweep report DIR: the sweep directory is missing", file=sys.stderr)
        return 2
    try:
        record = report(args.dir)
    except FileNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(record, indent=2))
    else:
        print(table(record["groups"]))
        print(f"written: {args.dir / 'report.md'}, report.png, report.json", file=sys.stderr)
    return 0
