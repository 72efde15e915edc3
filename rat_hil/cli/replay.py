"""`rat-hil replay LOG [--out DIR] [--policy P]`: plots of a telemetry log, policy comparison.

Reads logs cut off by a crash too (everything up to the last flushed cluster); --recover OUT
rewrites such a log as a complete, indexed MCAP file.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", type=Path, help="MCAP log of rat-hil run --log (or deploy)")
    p.add_argument("--out", type=Path, help="directory for the PNGs (default: LOG_replay/)")
    p.add_argument("--policy", type=Path, help="feed the recorded states through this policy")
    p.add_argument("--no-plots", action="store_true", help="only the summary / comparison")
    p.add_argument("--recover", type=Path, metavar="OUT", help="write a complete copy here")
    p.add_argument("--json", action="store_true", help="machine-readable report on stdout")


def main(args: argparse.Namespace) -> int:
    from rat_hil.deploy.replay import compare_policy, render, summary
    from rat_hil.deploy.telemetry import read_log, recover
    from rat_hil.policy.runtime import PolicyLoadError

    if not args.log.is_file():
        print(f"error: {args.log} not found", file=sys.stderr)
        return 2
    try:
        log = recover(args.log, args.recover) if args.recover else read_log(args.log)
    except Exception as exc:  # noqa: BLE001 - any reason a file is not a log
        print(f"error: {args.log} is not a readable telemetry log ({exc})", file=sys.stderr)
        return 2
    report = summary(log)
    out = args.out or args.log.with_name(args.log.stem + "_replay")
    if not args.no_plots:
        report["plots"] = [str(p) for p in render(log, out)]
    if args.policy is not None:
        try:
            cmp = compare_policy(log, args.policy, None if args.no_plots else out / "policy.png")
        except (PolicyLoadError, ValueError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        report["policy_comparison"] = cmp.as_dict()
        if not args.no_plots:
            report["plots"].append(str(out / "policy.png"))
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    state = "complete" if log.complete else f"cut off ({log.truncation})"
    counts = ", ".join(f"{t} {n}" for t, n in report["messages"].items())
    print(f"{args.log}: {state}; {counts}")
    for i, ep in enumerate(report["episodes"]):
        dist = ep.get("forward_distance_m", float("nan"))
        print(
            f"  episode {i + 1}: {ep.get('clusters')} clusters, {dist:.3f} m, "
            f"{ep.get('termination')}"
        )
    for e in report["errors"]:
        print(f"  error: {e}")
    for p in report.get("plots", []):
        print(f"wrote {p}")
    if "policy_comparison" in report:
        c = report["policy_comparison"]
        print(
            f"policy {c['policy']} on {c['n']} recorded states: max |diff| {c['max_abs']:.3g}, "
            f"mean {c['mean_abs']:.3g}"
        )
        for w in c["warnings"]:
            print(f"  note: {w}")
    if args.recover:
        print(f"wrote {args.recover} (complete copy)")
    return 0
