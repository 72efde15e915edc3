"""`rat-hil hitl`: the firmware image on an emulated Cortex-M4F (QEMU), fed by the twin; its
host link on a pseudo-terminal, as `rat-hil sitl`."""

from __future__ import annotations

import argparse
import sys


def add_parser(parser: argparse.ArgumentParser) -> None:
    import mujoco_twin
    from rat_hil.cli.sitl import add_miscalibration_args

    add_miscalibration_args(parser)
    parser.add_argument(
        "--board",
        default="netduinoplus2",
        choices=("netduinoplus2", "linux-aarch64", "linux-native"),
        help="netduinoplus2: the Cortex-M4F image in qemu-system-arm, the simulator replacing "
        "its drivers (default); linux-aarch64: the Linux port (ports/linux) cross-compiled "
        "with gcc-aarch64-linux-gnu under qemu-aarch64-static, its real drivers on a socket "
        "bus to the device models fed by the twin; linux-native: the same port built for "
        "this machine",
    )
    parser.add_argument(
        "--pulse-trace",
        metavar="PATH",
        help="--board linux-*: JSON lines of every frame's firmware state and the pulse each "
        "servo's PCA9685 channel puts out (default: none)",
    )
    parser.add_argument(
        "--terrain",
        default="plane",
        choices=mujoco_twin.SCENES,
        help="the twin's scene (default: plane)",
    )
    parser.add_argument(
        "--link", metavar="PATH", help="also make PATH a symlink to the pty (removed on exit)"
    )
    parser.add_argument(
        "--realtime",
        action="store_true",
        help="pace every frame at the tick rate, as `rat-hil sitl --realtime` (default: "
        "lockstep, the SITL's frame schedule, as fast as the host and QEMU answer)",
    )
    parser.add_argument(
        "--board-timer",
        action="store_true",
        help="the board's SysTick (60 Hz of QEMU's virtual time) clocks the frames, free "
        "running; the twin's sample must arrive within the frame",
    )
    parser.add_argument(
        "--reset-noise",
        type=float,
        default=0.0,
        help="uniform joint noise (rad) at each episode start (arm; default 0.0)",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=None,
        help="seed of the reset noise of episode k: SEED + k (a host's RAT_CMD_SITL_RESET "
        "overrides it for the next arm)",
    )
    policy = parser.add_mutually_exclusive_group()
    policy.add_argument(
        "--policy-c",
        metavar="DIR",
        help="build the image with this on-board policy (policy.c/policy.h of "
        "`rat-hil export ... --c DIR`): autonomous mode, RAT_CMD_AUTO_ENTER",
    )
    policy.add_argument(
        "--policy", metavar="ONNX", help="the same, generating the policy's C from this ONNX file"
    )
    parser.add_argument(
        "--events",
        action="store_true",
        help="print JSON lines of events (state changes, episodes, instruction costs at exit)",
    )


def main(args: argparse.Namespace) -> int:
    from rat_hil.cli.sitl import policy_c_of, serve, write_miscalibration
    from rat_hil.sim.hitl import Hitl, HitlUnavailable, check_tools
    from rat_hil.sim.sitl import SitlOptions

    if args.board != "netduinoplus2":
        return main_linux(args)
    if args.pulse_trace:
        print("rat-hil hitl: --pulse-trace is for --board linux-*", file=sys.stderr)
        return 2
    try:
        check_tools()
    except HitlUnavailable as exc:
        print(f"rat-hil hitl: {exc}", file=sys.stderr)
        return 2
    policy_c, problem = policy_c_of(args)
    if problem:
        print(f"rat-hil hitl: {problem}", file=sys.stderr)
        return 2
    write_miscalibration(args)
    options = SitlOptions(
        terrain=args.terrain,
        realtime=args.realtime,
        reset_noise=args.reset_noise,
        seed=args.seed,
        policy_c=policy_c,
        miscalibrate=args.miscalibrate,
    )
    return serve(
        lambda emit: Hitl(options, on_event=emit, board_timer=args.board_timer),
        args,
        "hitl",
        "firmware image in QEMU netduinoplus2",
    )


def main_linux(args: argparse.Namespace) -> int:
    """--board linux-aarch64 / linux-native: the Linux port against the device models."""
    from rat_hil.cli.sitl import serve, write_miscalibration
    from rat_hil.sim.hitl_linux import LinuxHitl, LinuxHitlUnavailable, check_tools
    from rat_hil.sim.sitl import SitlOptions

    problem = ""
    if args.board_timer:
        problem = "--board-timer is the Cortex-M board's; the Linux port always runs on its timerfd"
    elif args.policy or args.policy_c:
        problem = "--policy / --policy-c: the on-board policy is the Cortex-M image's here"
    if not problem:
        try:
            check_tools(args.board)
        except LinuxHitlUnavailable as exc:
            problem = str(exc)
    if problem:
        print(f"rat-hil hitl: {problem}", file=sys.stderr)
        return 2
    write_miscalibration(args)
    options = SitlOptions(
        terrain=args.terrain,
        realtime=True,
        reset_noise=args.reset_noise,
        seed=args.seed,
        miscalibrate=args.miscalibrate,
    )
    what = f"Linux port ({args.board}) with its drivers against device models"
    return serve(
        lambda emit: LinuxHitl(
            options, on_event=emit, board=args.board, pulse_trace=args.pulse_trace
        ),
        args,
        "hitl",
        what,
    )
