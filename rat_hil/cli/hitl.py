"""`rat-hil hitl`: the firmware image on an emulated Cortex-M4F (QEMU), fed by the twin; its
host link on a pseudo-terminal, as `rat-hil sitl`."""

from __future__ import annotations

import argparse
import sys


def add_parser(parser: argparse.ArgumentParser) -> None:
    import mujoco_twin
    from rat_hil.cli.sitl import add_miscalibration_args

    add_miscalibration_args(parser)
    parser.add_argument("--terrain", default="plane", choices=mujoco_twin.SCENES,
                        help="the twin's scene (default: plane)")  # fmt: skip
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
        "--reset-noise", type=float, default=0.0,
        help="uniform joint noise (rad) at each episode start (arm; default 0.0)",
    )  # fmt: skip
    parser.add_argument(
        "--seed", type=int, default=None,
        help="seed of the reset noise of episode k: SEED + k (a host's RAT_CMD_SITL_RESET "
        "overrides it for the next arm)",
    )  # fmt: skip
    policy = parser.add_mutually_exclusive_group()
    policy.add_argument(
        "--policy-c", metavar="DIR",
        help="build the image with this on-board policy (policy.c/policy.h of "
        "`rat-hil export ... --c DIR`): autonomous mode, RAT_CMD_AUTO_ENTER",
    )  # fmt: skip
    policy.add_argument(
        "--policy", metavar="ONNX", help="the same, generating the policy's C from this ONNX file"
    )
    parser.add_argument(
        "--events", action="store_true",
        help="print JSON lines of events (state changes, episodes, instruction costs at exit)",
    )  # fmt: skip


def main(args: argparse.Namespace) -> int:
    from rat_hil.cli.sitl import serve, write_miscalibration
    from rat_hil.hitl import Hitl, HitlUnavailable, check_tools
    from rat_hil.sitl import SitlOptions, policy_c_from_onnx

    try:
        check_tools()
    except HitlUnavailable as exc:
        print(f"rat-hil hitl: {exc}", file=sys.stderr)
        return 2
    write_miscalibration(args)
    options = SitlOptions(
        terrain=args.terrain, realtime=args.realtime, reset_noise=args.reset_noise,
        seed=args.seed,
        policy_c=policy_c_from_onnx(args.policy) if args.policy else args.policy_c,
        miscalibrate=args.miscalibrate,
    )  # fmt: skip
    return serve(lambda emit: Hitl(options, on_event=emit, board_timer=args.board_timer), args,
                 "hitl",
                 "firmware image in QEMU netduinoplus2")  # fmt: skip
