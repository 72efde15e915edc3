"""`rat-hil deploy policy.onnx --port PORT`: run a policy on the robot (or the SITL), safely.

The sequence, the safety chain and the exit codes are in rat_hil/deploy/session.py and
docs/deploy.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path


def _epilog() -> str:
    from rat_hil.core.exits import EXIT_CODES

    codes = "\n".join(f"  {code:>3}  {text}" for code, text in EXIT_CODES.items())
    return (
        "sequence: open port -> handshake/version -> contract -> (dry run stops) -> arm, "
        "neutral,\nblend the policy in -> control loop with safety -> ramp to rest, disarm.\n"
        "Ctrl-C: ramp to rest and disarm; a second Ctrl-C disarms at once.\n\n"
        f"exit codes:\n{codes}\n\n"
        "USB-serial adapters (FTDI): set the latency timer to 1 ms,\n"
        "  echo 1 | sudo tee /sys/bus/usb-serial/devices/ttyUSB0/latency_timer\n"
        "  (or setserial /dev/ttyUSB0 low_latency). Details: docs/deploy.md"
    )


def _limit(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError as exc:
        raise argparse.ArgumentTypeError("expected LOW,HIGH, e.g. -0.8,0.8") from exc
    if not -1.0 <= lo <= 0.0 <= hi <= 1.0:
        raise argparse.ArgumentTypeError(f"need -1 <= LOW <= 0 <= HIGH <= 1, got {text}")
    return lo, hi


def _positive_int(text: str) -> int:
    n = _int(text)
    if n < 1:
        raise argparse.ArgumentTypeError("must be at least 1")
    return n


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from exc


def _float(text: str) -> float:
    try:
        v = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from exc
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return v


def _seconds(lo: float, hi: float, *, open_low: bool = False):  # type: ignore[no-untyped-def]
    """A float in [lo, hi] ((lo, hi] with open_low): an out-of-range value is exit 2."""

    def parse(text: str) -> float:
        v = _float(text)
        if not ((v > lo) if open_low else (v >= lo)) or v > hi:
            left = "(" if open_low else "["
            raise argparse.ArgumentTypeError(f"must be in {left}{lo:g}, {hi:g}], got {v:g}")
        return v

    return parse


def _watchdog_ticks(text: str) -> int:
    from rat_hil.protocol.limits import WATCHDOG_TICKS_MAX, WATCHDOG_TICKS_MIN

    n = _int(text)
    if n != 0 and not WATCHDOG_TICKS_MIN <= n <= WATCHDOG_TICKS_MAX:
        raise argparse.ArgumentTypeError(
            f"must be {WATCHDOG_TICKS_MIN}..{WATCHDOG_TICKS_MAX} ticks (the firmware's range), "
            f"got {n}; 0 (off) only a debug firmware accepts"
        )
    return n


def _baud(text: str) -> int:
    n = _int(text)
    if not 1200 <= n <= 20_000_000:
        raise argparse.ArgumentTypeError(f"must be 1200..20000000, got {n}")
    return n


#: the options in seconds: flag, DeployOptions field, upper bound, lower bound excluded, help
_DURATIONS: tuple[tuple[str, str, float, bool, str], ...] = (
    ("--connect-timeout", "connect_timeout_s", 600, True, "handshake timeout"),
    (
        "--link-timeout",
        "link_timeout_s",
        60,
        True,
        "no cluster state for this long while armed = link lost",
    ),
    ("--settle", "settle_s", 60, False, "hold the neutral pose after arming"),
    ("--engage", "engage_s", 60, False, "blend from neutral into the policy over this long"),
    ("--ramp", "ramp_s", 60, False, "exit ramp to the rest pose, at least"),
)


def add_parser(p: argparse.ArgumentParser) -> None:
    from rat_hil.core.config import DEFAULT_TICK_HZ
    from rat_hil.deploy.options import DeployOptions
    from rat_hil.protocol.limits import (
        WATCHDOG_TICKS_DEFAULT,
        WATCHDOG_TICKS_MAX,
        WATCHDOG_TICKS_MIN,
    )
    from rat_hil.robot.factory import DEFAULT_BAUD, PORT_HELP

    p.epilog = _epilog()
    p.add_argument("policy", nargs="?", type=Path, help="ONNX policy with its contract")
    p.add_argument("--port", required=True, help=PORT_HELP)
    p.add_argument(
        "--baud", type=_baud, default=DEFAULT_BAUD, help=f"baud rate (default {DEFAULT_BAUD})"
    )
    p.add_argument(
        "--clusters",
        type=_positive_int,
        metavar="N",
        help="stop after N policy clusters (default: run until Ctrl-C)",
    )
    p.add_argument(
        "--dry-run",
        action="store_true",
        help="every check (port, handshake, version, contract, inference), no arming",
    )
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    p.add_argument("--log", type=Path, metavar="PATH", help="telemetry log (MCAP) of the run")
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="firmware waits for each action (SITL/tests); default: free running",
    )
    p.add_argument(
        "--gait",
        action="store_true",
        help="deploy the open-loop trot instead of a policy (bring-up)",
    )
    p.add_argument(
        "--clear-fault",
        action="store_true",
        help="a robot found in FAULT (latched by a host's FAULT or a sensor fault) "
        "is cleared in this host's session, and the report says which fault; "
        "default: refuse (exit 4) with the fault's text",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="run despite a contract mismatch (warned and logged; dangerous)",
    )
    # the durations in seconds: their defaults are DeployOptions' own
    defaults = {f.name: f.default for f in dataclasses.fields(DeployOptions)}
    for flag, field, hi, open_low, text in _DURATIONS:
        default = defaults[field]
        p.add_argument(
            flag,
            type=_seconds(0, hi, open_low=open_low),
            default=default,
            metavar="S",
            help=f"{text} (default {default:g} s)",
        )
    p.add_argument(
        "--max-delta-per-tick",
        type=_seconds(0, 2, open_low=True),
        metavar="A",
        help="largest servo command change per tick, normalised (default 0.2)",
    )
    p.add_argument(
        "--tilt-limit",
        type=_seconds(0, 180, open_low=True),
        metavar="DEG",
        help="tilt stop threshold (default 45 deg for 2 clusters; 75 at once)",
    )
    p.add_argument(
        "--servo-limit",
        type=_limit,
        metavar="LOW,HIGH",
        help="normalised servo limits for all servos (default -1,1)",
    )
    p.add_argument(
        "--deadline-ms",
        type=_seconds(0, 10000, open_low=True),
        metavar="MS",
        help="host deadline, cluster state in -> action out (default one tick)",
    )
    p.add_argument(
        "--watchdog-ticks",
        type=_watchdog_ticks,
        metavar="N",
        help=f"firmware watchdog in ticks, {WATCHDOG_TICKS_MIN}..{WATCHDOG_TICKS_MAX} (default "
        f"{WATCHDOG_TICKS_DEFAULT} = {1000 * WATCHDOG_TICKS_DEFAULT / DEFAULT_TICK_HZ:.0f} ms at "
        f"{DEFAULT_TICK_HZ:g} Hz, set explicitly in every session); 0 = off, debug firmware only",
    )
    p.add_argument(
        "--expect-calibration",
        metavar="HEX",
        help="refuse unless the firmware reports this calibration hash",
    )
    p.add_argument(
        "--calibration",
        metavar="PATH|auto",
        help="the robot's calibration file (auto: its own in the data directory, "
        "by robot id); refuse unless the firmware holds its servo table "
        "(default: no file check)",
    )
    p.add_argument(
        "--upload-calibration",
        action="store_true",
        help="with --calibration: upload its servo table (and IMU and feet parts) "
        "if the firmware holds another, before arming (default: off, verify "
        "only; never in a dry run)",
    )
    p.add_argument(
        "--twin",
        default=None,
        metavar="ROBOT_ID|FILE",
        help="the robot's twin profile (`rat-hil identify`; a robot id or a "
        "twin_profile.toml): refuse unless the firmware's estimator holds its leg table "
        "(the fitted one, else the generated default) and its servo model (the recorded one, "
        "else that of the profile's servos); with --upload-calibration upload them before "
        "arming (docs/deploy.md step 4)",
    )
    p.add_argument(
        "--no-tick-telemetry",
        action="store_true",
        help="do not ask the firmware for per-tick telemetry (default: on with --log)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")


def main(args: argparse.Namespace) -> int:
    from rat_hil.core.exits import EXIT_INTERRUPTED, EXIT_TERMINATED
    from rat_hil.deploy.session import DeployOptions, deploy, report_json

    leg_table, leg_source, leg_robot, servo_model, servo_source = None, "", None, None, ""
    if args.twin is not None:
        from rat_hil.core.exits import EXIT_USAGE
        from rat_hil.sim.profile import ProfileError, resolve

        try:
            profile = resolve(args.twin)
        except ProfileError as exc:
            print(f"error: --twin: {exc}", file=sys.stderr, flush=True)
            return EXIT_USAGE
        leg_table, leg_robot = profile.leg_table(), profile.robot_id
        servo_model = profile.servo_model()
        servo_source = f"twin profile {profile.name}" + (
            ""
            if profile.servo is not None
            else " (no recorded servo model: that of its twin's servos)"
        )
        leg_source = f"twin profile {profile.name}" + (
            "" if profile.legs is not None else " (no fitted leg table: the default)"
        )
    options = DeployOptions(
        leg_table=leg_table,
        leg_table_source=leg_source,
        leg_table_robot_id=leg_robot,
        servo_model=servo_model,
        servo_model_source=servo_source,
        twin=args.twin,
        policy=args.policy,
        port=args.port,
        baud=args.baud,
        clusters=args.clusters,
        dry_run=args.dry_run,
        log=args.log,
        lockstep=args.lockstep,
        gait=args.gait,
        force=args.force,
        connect_timeout_s=args.connect_timeout,
        link_timeout_s=args.link_timeout,
        settle_s=args.settle,
        engage_s=args.engage,
        ramp_s=args.ramp,
        tick_telemetry=False if args.no_tick_telemetry else None,
        watchdog_ticks=args.watchdog_ticks,
        expect_calibration=args.expect_calibration,
        calibration=args.calibration,
        upload_calibration=args.upload_calibration,
        max_delta_per_tick=args.max_delta_per_tick,
        tilt_limit_deg=args.tilt_limit,
        servo_limit=args.servo_limit,
        deadline_ms=args.deadline_ms,
        progress_s=0.0 if args.quiet else 2.0,
        clear_fault=args.clear_fault,
    )

    def say(text: str) -> None:
        if not args.quiet or text.startswith(("warning", "error")):
            print(text, file=sys.stderr, flush=True)

    report = deploy(options, say)
    if args.json:
        if report.exit_code in (EXIT_INTERRUPTED, EXIT_TERMINATED):
            # the user stopped it: not an error (the report says how it ended)
            print(f"deploy: {report.termination}: {report.message}", file=sys.stderr, flush=True)
        elif report.exit_code != 0:
            print(f"error: {report.message}", file=sys.stderr, flush=True)
        print(report_json(report), flush=True)
    else:
        _print_summary(report)
    return report.exit_code


def _print_summary(report: object) -> None:
    from rat_hil.deploy.session import DeployReport

    assert isinstance(report, DeployReport)
    t = report.timing
    lat = t.get("state_to_action", {}) if t else {}
    inf = t.get("inference", {}) if t else {}
    lines = [f"deploy: {report.termination} (exit {report.exit_code}): {report.message}"]
    if report.armed:
        lines.append(
            f"  clusters {report.clusters} + exit ramp {report.ramp_clusters}"
            + (
                f", forward {report.forward_distance_m:+.3f} m (SITL ground truth)"
                if report.forward_distance_m is not None
                else ""
            )
        )
    if lat.get("n"):
        lines.append(
            f"  state->action p50 {lat['p50_ms']} / p99 {lat['p99_ms']} / max {lat['max_ms']} ms"
            f", inference p50 {inf.get('p50_ms')} ms, deadline {t['deadline_ms']} ms missed "
            f"{t['deadline_misses']}x, late {t['late_clusters']}"
        )
    if report.safety:
        lines.append("  safety: " + ", ".join(f"{k} {v}" for k, v in report.safety.items()))
    if report.log:
        lines.append(f"  log: {report.log}")
    print("\n".join(lines), file=sys.stderr, flush=True)
