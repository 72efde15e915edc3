"""`rat-hil sitl`: the firmware core against the twin, its serial side on a pseudo-terminal
(with --can: its CAN link, an slcan adapter on the pseudo-terminal)."""

from __future__ import annotations

import argparse
import json
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any


def add_parser(parser: argparse.ArgumentParser) -> None:
    import mujoco_twin
    from rat_hil.core.config import DEFAULT_TICK_HZ
    from rat_hil.protocol.limits import (
        WATCHDOG_TICKS_DEFAULT,
        WATCHDOG_TICKS_MAX,
        WATCHDOG_TICKS_MIN,
    )

    parser.add_argument(
        "--terrain", default="plane", choices=mujoco_twin.SCENES, help="the twin's scene"
    )
    parser.add_argument(
        "--link",
        metavar="PATH",
        help="also make PATH a symlink to the pty (removed on exit; an old symlink there is "
        "replaced, any other file is refused)",
    )
    parser.add_argument(
        "--realtime",
        action="store_true",
        help="pace every tick at the tick rate (default: lockstep, as fast as the host answers)",
    )
    parser.add_argument(
        "--can",
        action="store_true",
        help="the firmware's CAN link: the pty is a Lawicel (slcan) adapter on the SITL's CAN "
        "bus; the host uses --port slcan://PATH (docs/can.md)",
    )
    parser.add_argument(
        "--can-node",
        metavar="PATH",
        action="append",
        default=[],
        help="with --can: one more slcan adapter on the same bus, its pty linked at PATH (a "
        "second host, a foreign node, a bus reader); repeatable (default: none)",
    )
    parser.add_argument(
        "--tick-hz",
        type=float,
        default=DEFAULT_TICK_HZ,
        metavar="HZ",
        help="servo tick rate; a tick must be a whole number of the twin's physics steps "
        f"(default: {DEFAULT_TICK_HZ:g})",
    )
    parser.add_argument(
        "--servo-input",
        choices=("pulse", "angle"),
        default="pulse",
        help="what drives the twin: pulse, the pulse widths a servo sees, or angle, the "
        "firmware's float angles without the 1 us quantisation (default: pulse)",
    )
    parser.add_argument(
        "--watchdog-ticks",
        type=_watchdog_ticks,
        default=None,
        metavar="N",
        help=f"watchdog every session starts with, {WATCHDOG_TICKS_MIN}..{WATCHDOG_TICKS_MAX} "
        f"ticks (default: the firmware's {WATCHDOG_TICKS_DEFAULT}, "
        f"{1000 * WATCHDOG_TICKS_DEFAULT / DEFAULT_TICK_HZ:.0f} ms at {DEFAULT_TICK_HZ:g} Hz)",
    )
    parser.add_argument(
        "--key-file",
        metavar="PATH",
        help="the SITL's signing key storage (a robot keeps it in flash); `rat-hil pair` "
        "writes it; missing: unpaired (unsigned frames accepted)",
    )
    parser.add_argument(
        "--reset-noise",
        type=float,
        default=0.0,
        metavar="RAD",
        help="uniform joint noise added at each arm, an episode's start (default: 0, no noise)",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=None,
        help="seed of the reset noise of episode k: SEED + k (a host's RAT_CMD_SITL_RESET, "
        "LinkRobot.reset(seed), overrides it for the next arm; default: unseeded)",
    )
    parser.add_argument(
        "--no-truth",
        action="store_true",
        help="do not send the twin's ground truth (behave like a robot)",
    )
    policy = parser.add_mutually_exclusive_group()
    policy.add_argument(
        "--policy-c",
        metavar="DIR",
        help="run a firmware with this on-board policy (policy.c/policy.h of "
        "`rat-hil export ... --c DIR`): autonomous mode, RAT_CMD_AUTO_ENTER",
    )
    policy.add_argument(
        "--policy",
        metavar="ONNX",
        help="the same, generating the policy's C from this ONNX file first",
    )
    add_miscalibration_args(parser)
    parser.add_argument(
        "--stand",
        action="store_true",
        help="SITL-only test stand on stdin, one command a line, for `rat-hil calibrate "
        "--only imu|feet` by hand: `hold PLACEMENT` holds the trunk still in the air (a "
        "placement the procedure asks for: level, upside_down, nose_down, ..., lifted; "
        "docs/calibration.md), `stand` puts it back on its feet",
    )
    parser.add_argument(
        "--calibration-store",
        metavar="PATH",
        help="the SITL's calibration storage (a robot keeps it in flash): loaded at start, "
        "written when a host uploads a calibration; missing: the default table",
    )
    parser.add_argument(
        "--est-servo-latency",
        type=int,
        metavar="TICKS",
        help="the firmware estimator's servo model: commands act TICKS ticks late (what a "
        "robot's port sets for its servos; docs/estimation.md 'The servo model'; default: "
        "the firmware's, 0)",
    )
    parser.add_argument(
        "--viewer",
        action="store_true",
        help="show the twin while a host drives it (e.g. `rat-hil calibrate` jogging a leg): "
        "MuJoCo's viewer window with a display, else a PNG of the robot's two sides rewritten "
        "twice a second (--viewer-png)",
    )
    parser.add_argument(
        "--viewer-png",
        metavar="PATH",
        help="the viewer's picture as this PNG, also with a display (implies --viewer; "
        "default without a display: sitl-view.png)",
    )
    parser.add_argument(
        "--devices",
        action="store_true",
        help="the firmware with its real drivers (PCA9685, MPU-6050, ADS1115: firmware/drivers "
        "and ports/board) against register models of the parts fed by the twin, instead of "
        "the twin's ideal samples; sends RAT_BOARD_STATUS for `rat-hil doctor` "
        "(docs/hardware.md)",
    )
    parser.add_argument(
        "--pulse-trace",
        metavar="PATH",
        help="with --devices: JSON lines of every frame's firmware state and the pulse each "
        "servo's PCA9685 channel puts out (default: none)",
    )
    parser.add_argument(
        "--events",
        action="store_true",
        help="print JSON lines of SITL events (state changes, episodes) to stdout",
    )
    from rat_hil.cli.options import add_twin_argument

    add_twin_argument(parser)  # the physics of a robot's fitted twin (default: legacy)


def add_miscalibration_args(parser: argparse.ArgumentParser) -> None:
    """--miscalibrate SEED and --miscalibration-file (the SITL's and the HITL's)."""
    parser.add_argument(
        "--miscalibrate",
        type=int,
        metavar="SEED",
        help="give the twin known random errors drawn from SEED (servos: zero +-0.3 rad, "
        "direction flips, scale +-10 %%; IMU: gyro bias +-0.05 rad/s, accelerometer bias "
        "+-0.3 m/s^2 and scale +-3 %%, mounting tilt <= 5 deg; feet: offset +-0.1 N, gain "
        "+-20 %%), written to --miscalibration-file (default: no errors)",
    )
    parser.add_argument(
        "--miscalibration-file",
        metavar="PATH",
        default="sitl-miscalibration.json",
        help="where --miscalibrate writes the injected errors as JSON (default: "
        "sitl-miscalibration.json in the working directory)",
    )


def stand_placements() -> dict[str, Any]:
    """The placements of calibrate's procedures by name (what `--stand` can hold)."""
    from calibration.feet import LIFTED
    from calibration.imu import FACES

    return {p.name: p for p in (*FACES, LIFTED)}


def read_stand(bridge: Any, lines: Any) -> None:
    """--stand: apply each stdin command to the bridge's test stand (TwinBridge.hold)."""
    from rat_hil.sim.sitl import Fixture

    places = stand_placements()
    for line in lines:
        words = line.split()
        if words == ["stand"]:
            bridge.hold(None)
        elif len(words) == 2 and words[0] == "hold" and words[1] in places:
            bridge.hold(Fixture.facing(places[words[1]].up))
        elif words:
            print(
                f"stand: unknown command {line.strip()!r}: `hold {'|'.join(places)}` or `stand`",
                file=sys.stderr,
                flush=True,
            )
            continue
        else:
            continue
        print(f"stand: {line.strip()}", file=sys.stderr, flush=True)


def write_miscalibration(args: argparse.Namespace) -> None:
    """With --miscalibrate: the injected errors into --miscalibration-file."""
    if args.miscalibrate is None:
        return
    from rat_hil.sim.sitl import miscalibration

    errors = miscalibration(args.miscalibrate)
    Path(args.miscalibration_file).write_text(json.dumps(errors, indent=1) + "\n")
    print(
        f"servo, IMU and foot-sensor errors of seed {args.miscalibrate} in "
        f"{args.miscalibration_file}",
        file=sys.stderr,
    )


def link_problem(link: str) -> str:
    """Why --link PATH cannot become the pty's symlink ("" if it can)."""
    path = Path(link)
    if path.is_symlink():
        return ""  # an old link (a SITL that was killed): replaced
    if path.exists():
        kind = "a directory" if path.is_dir() else "a file"
        return (
            f"--link {link}: {kind} exists there and is not a symlink; not replacing it. "
            "Give a free path (e.g. /tmp/rat) or remove it"
        )
    if not path.parent.is_dir():
        return f"--link {link}: directory {path.parent} does not exist"
    return ""


def png_problem(png: str) -> str:
    """Why --viewer-png PATH cannot be written ("" if it can)."""
    path = Path(png)
    if path.suffix.lower() != ".png":
        return f"--viewer-png {png}: the file must end in .png"
    if path.is_dir():
        return f"--viewer-png {png}: is a directory"
    if not (path.parent if str(path.parent) else Path(".")).is_dir():
        return f"--viewer-png {png}: directory {path.parent} does not exist"
    return ""


def _watchdog_ticks(text: str) -> int:
    from rat_hil.protocol.limits import WATCHDOG_TICKS_MAX, WATCHDOG_TICKS_MIN

    try:
        n = int(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from exc
    if not WATCHDOG_TICKS_MIN <= n <= WATCHDOG_TICKS_MAX:
        raise argparse.ArgumentTypeError(
            f"must be {WATCHDOG_TICKS_MIN}..{WATCHDOG_TICKS_MAX} ticks, got {n}"
        )
    return n


def policy_c_of(args: argparse.Namespace) -> tuple[str | None, str]:
    """The on-board policy's C directory (--policy-c, or generated from --policy) and the
    problem that refuses it ("" if none): a graph the generator cannot translate (another op,
    a history beyond the firmware's ring) is a usage error, not a traceback."""
    if not args.policy:
        return args.policy_c, ""
    from rat_hil.core.contract import PolicyLoadError
    from rat_hil.policy.c_graph import UnsupportedGraph
    from rat_hil.sim.sitl import policy_c_from_onnx

    try:
        return policy_c_from_onnx(args.policy), ""
    except (UnsupportedGraph, PolicyLoadError, OSError) as exc:
        return None, f"--policy: {exc}"


def main(args: argparse.Namespace) -> int:
    import mujoco_twin
    from rat_hil.sim.sitl import Sitl, SitlOptions

    # usage errors first, before the firmware is built or anything opened
    problem = link_problem(args.link) if args.link is not None else ""
    view, where = None, ""
    if not problem and (args.viewer or args.viewer_png is not None):
        problem = png_problem(args.viewer_png) if args.viewer_png is not None else ""
        if not problem:  # before mujoco is imported: it fixes its GL backend then
            from rat_hil.sim.sitl.view import make_view

            view, where = make_view(args.viewer_png)
    if not problem:
        try:
            mujoco_twin.check_tick_hz(args.tick_hz, args.terrain)
        except ValueError as exc:
            problem = f"--tick-hz {args.tick_hz:g}: {exc}"
    for node in args.can_node:
        problem = problem or link_problem(node).replace("--link", "--can-node")
    if not problem and args.can_node and not args.can:
        problem = "--can-node needs --can (it is a node of the SITL's CAN bus)"
    if not problem and args.can:
        from rat_hil.link.transport import BACKENDS, missing_libraries

        problem = missing_libraries(BACKENDS["slcan"])
    if not problem and args.pulse_trace and not args.devices:
        problem = "--pulse-trace needs --devices (the trace is the PCA9685 model's output)"
    if not problem and args.devices and args.servo_input != "pulse":
        problem = "--devices: the servos see the PCA9685's pulses; it needs --servo-input pulse"
    if not problem and args.miscalibrate is not None and args.servo_input != "pulse":
        problem = "--miscalibrate acts on the pulses: it needs --servo-input pulse"
    twin_params = None
    if not problem and args.twin is not None:
        from rat_hil.sim.profile import resolve

        try:
            twin_params = resolve(args.twin).twin_params()
        except ValueError as exc:
            problem = str(exc)
    policy_c = None
    if not problem:
        policy_c, problem = policy_c_of(args)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    write_miscalibration(args)

    options = SitlOptions(
        terrain=args.terrain,
        realtime=args.realtime,
        tick_hz=args.tick_hz,
        servo_input=args.servo_input,
        watchdog_ticks=args.watchdog_ticks,
        reset_noise=args.reset_noise,
        seed=args.seed,
        truth=not args.no_truth,
        policy_c=policy_c,
        key_file=args.key_file,
        miscalibrate=args.miscalibrate,
        calibration_store=args.calibration_store,
        can=args.can,
        can_nodes=tuple(args.can_node),
        est_servo_latency=args.est_servo_latency,
        twin_params=twin_params,
    )
    what = "firmware (CAN link, slcan adapter)" if args.can else "firmware"
    if args.devices:
        what += " with its drivers against device models"

    def make(emit: Callable[[dict[str, Any]], None]) -> Sitl:
        if args.devices:
            from rat_hil.sim.sitl.devices import DeviceSitl

            bridge: Sitl = DeviceSitl(options, on_event=emit, pulse_trace=args.pulse_trace)
        else:
            bridge = Sitl(options, on_event=emit)
        if view is not None:
            bridge.view = view
            print(f"sitl: showing the twin in {where}", file=sys.stderr, flush=True)
        return bridge

    return serve(make, args, "sitl", what)


def serve(
    make: Callable[[Callable[[dict[str, Any]], None]], Any],
    args: argparse.Namespace,
    name: str,
    what: str,
) -> int:
    """Run a TwinBridge (the SITL or the HITL) on its pty until SIGTERM/SIGINT; prints the pty
    path as the first line of stdout, events as JSON lines with --events."""

    def emit(event: dict[str, Any]) -> None:
        if event["event"] == "pty":
            return  # the path goes out as the first line of stdout, below
        if args.events:
            print(json.dumps(event), flush=True)
        elif event["event"] == "state":
            print(
                f"{name}: {event['previous']} -> {event['state']} at frame {event['frame']}",
                file=sys.stderr,
                flush=True,
            )
        elif event["event"] == "mode":
            hz = bridge.opt.tick_hz
            mode = "lockstep" if event["lockstep"] else f"free running ({hz:g} Hz)"
            print(f"{name}: the host set the firmware to {mode}", file=sys.stderr, flush=True)

    try:
        bridge = make(emit)
    except ValueError as exc:  # a bad storage file (--key-file, --calibration-store)
        print(f"error: {exc}", file=sys.stderr)
        return 2
    # handlers before the path is printed: whoever read the path may signal at once
    signal.signal(signal.SIGTERM, lambda *_: bridge.stop())
    signal.signal(signal.SIGINT, lambda *_: bridge.stop())
    signal.signal(signal.SIGUSR1, lambda *_: bridge.request_unplug())
    if getattr(bridge, "can_bus", None) is not None:  # a bus-off episode (docs/can.md)
        signal.signal(signal.SIGUSR2, lambda *_: bridge.request_bus_off())
    try:
        try:
            path = bridge.open_pty(args.link)
        except OSError as exc:  # a race with the check above, or no permission there
            print(f"error: --link {args.link}: {exc}", file=sys.stderr)
            return 2
        print(path, flush=True)  # first line of stdout: the port to give the host
        # the mode it starts in; the host's RAT_CONFIG_SET decides (deploy: free running)
        mode = "realtime" if args.realtime else "starts in lockstep, the host may switch it"
        policy_id = bridge.fw.policy_id if hasattr(bridge, "fw") else bridge.policy_id
        if policy_id:
            mode += f", on-board policy {policy_id}"
        print(
            f"{name}: {what} on {path} ({args.terrain}, {mode}, {bridge.opt.tick_hz:g} Hz); "
            "SIGUSR1 pulls the cable, "
            + ("SIGUSR2 bus off, " if getattr(bridge, "can_bus", None) is not None else "")
            + "Ctrl-C stops",
            file=sys.stderr,
            flush=True,
        )
        if getattr(args, "stand", False):
            import threading

            threading.Thread(target=read_stand, args=(bridge, sys.stdin), daemon=True).start()
        bridge.run()
    finally:
        bridge.close()
    return 0
