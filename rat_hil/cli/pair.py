"""`rat-hil pair --port PORT`: set a robot's signing key (MAVLink 2 signing, RAT_AUTH on CAN):
the robot's Pairing part (rat_hil.robot.capabilities; the exchange: rat_hil/link/pairing.py)."""

from __future__ import annotations

import argparse
import sys


def add_parser(p: argparse.ArgumentParser) -> None:
    from rat_hil.robot.factory import DEFAULT_BAUD, PORT_HELP

    p.epilog = (
        "exit codes (deploy's for the same port faults):\n"
        "    0  paired (or unpaired)\n"
        "    2  a port string no transport takes, a dead SITL link\n"
        "    3  the port does not open: missing, no permission, busy, not a tty\n"
        "    4  no answer, or the firmware refused\n\n"
        "why pair: an unpaired robot obeys any program that can write to its port "
        "(a stranger's hello mid-run disarms the owner's deploy, and 52 ms later it "
        "can arm and drive the servos); paired, it obeys only frames signed with the "
        "key kept here. An interrupted pairing (a lost frame or acknowledgement) "
        "keeps both keys; running pair (or deploy) again finds the robot's."
    )
    p.add_argument("--port", required=True, help=PORT_HELP)
    p.add_argument(
        "--baud", type=int, default=DEFAULT_BAUD, help=f"baud rate (default {DEFAULT_BAUD})"
    )
    p.add_argument(
        "--unpair",
        action="store_true",
        help="remove the robot's key (needs the current key): it obeys unsigned frames again",
    )
    p.add_argument("--timeout", type=float, default=3.0, metavar="S", help="answer timeout")


def main(args: argparse.Namespace) -> int:
    from rat_hil.core.exits import EXIT_HANDSHAKE, EXIT_USAGE, DeployError
    from rat_hil.robot.capabilities import LinkError, Pairing
    from rat_hil.robot.ports import open_robot

    try:  # deploy's port path: the same exit codes and messages on the same port faults
        robot = open_robot(args.port, baud=args.baud)
    except DeployError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.code
    try:
        if not isinstance(robot, Pairing):
            print(
                f"error: the {type(robot).__name__} behind {args.port!r} takes no signing key: "
                "pair a robot behind a link",
                file=sys.stderr,
            )
            return EXIT_USAGE
        res = robot.pair(unpair=args.unpair, timeout_s=args.timeout)
    except LinkError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_HANDSHAKE
    finally:
        robot.close()  # (never connected: closes the channel; pairing ended its sessions)
    if res.unpaired:
        print(
            f"pair: robot {res.robot_id:08x} unpaired"
            if res.was_paired
            else f"pair: robot {res.robot_id:08x} was not paired"
        )
    else:
        what = (
            "recovered the key of an interrupted pairing"
            if res.recovered
            else "re-keyed"
            if res.was_paired
            else "paired"
        )
        print(f"pair: robot {res.robot_id:08x} {what}; key in {res.key_path}")
    return 0
