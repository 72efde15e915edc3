"""`rat-hil calibrate --port PORT --robot-id ID [--only servos]`: calibrate a robot, guided.

The servo step (calibration/servos.py) jogs each servo to two reference poses; nothing moves
before the operator confirms, Ctrl-C or "abort" disarms and writes nothing, and the result is
uploaded to the firmware (disarmed) and saved to the robot's calibration file only after a
second confirmation. The IMU and foot-sensor steps are not built yet.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

#: exit codes: 0 written; 1 declined or aborted (nothing written); 2 usage / wrong robot;
#: 3 link or firmware error; 130 Ctrl-C (disarmed, nothing written)
EXIT_OK, EXIT_ABORTED, EXIT_USAGE, EXIT_LINK, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
STEPS = ("servos",)  # imu and feet: not built yet (issue 11)


def add_parser(p: argparse.ArgumentParser) -> None:
    from rat_hil.link.transport import DEFAULT_BAUD

    p.add_argument("--port", required=True, help="serial device or the SITL's pty path")
    p.add_argument("--robot-id", required=True, metavar="ID",
                   help="the robot's id (8 hex digits as `rat-hil deploy --dry-run` prints it; "
                        "the SITL is 00000000): refused if the firmware reports another")
    p.add_argument("--only", choices=STEPS, default="servos",
                   help="the step to run (default servos; IMU and feet are not built yet)")
    p.add_argument("--out", type=Path, metavar="PATH",
                   help="calibration file to write (default: the robot's own file in the data "
                        "directory, which deploy --calibration auto reads)")
    p.add_argument("--baud", type=int, default=DEFAULT_BAUD, help="baud rate (default 1000000)")
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout")


def main(args: argparse.Namespace, operator: object = None) -> int:
    from calibration.file import Calibration, CalibrationError, calibration_path, load
    from calibration.file import parse_robot_id as parse
    from calibration.servos import Aborted, TerminalOperator, jog_servos
    from calibration.upload import upload
    from rat_hil.link.errors import LinkError
    from rat_hil.robot.link import LinkRobot

    def say(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    try:
        robot_id = parse(args.robot_id)
    except ValueError as exc:
        say(f"error: --robot-id: {exc}")
        return EXIT_USAGE
    out = args.out if args.out is not None else calibration_path(robot_id)
    op = operator if operator is not None else TerminalOperator()
    robot = None
    try:
        robot = LinkRobot(args.port, baud=args.baud)
        reported = int(robot.info.robot_id, 16)
        if reported != robot_id:
            say(f"error: the firmware on {args.port!r} is robot {reported:08x}, not "
                f"{robot_id:08x} (--robot-id): check the port, or give its id")
            return EXIT_USAGE
        jogs = jog_servos(robot, op)  # type: ignore[arg-type]
        previous = None
        if out.exists():
            try:
                previous = load(out, robot_id)
            except CalibrationError as exc:  # its IMU/feet parts cannot be kept
                say(f"warning: {exc}")
        cal = Calibration(robot_id=robot_id, servos=tuple(j.calibration for j in jogs),
                          imu=previous.imu if previous else None,
                          feet=previous.feet if previous else None)  # fmt: skip
        for j in jogs:
            c = j.calibration
            say(f"  servo {j.servo} {j.name:8s} neutral {c.neutral_us:6.0f} us  direction "
                f"{c.direction:+d}  {c.us_per_rad:6.1f} us/rad  range {c.min_us}..{c.max_us} us")
        if not op.confirm(f"Upload this servo calibration (hash {cal.firmware_hash():08x}) to "
                          f"the robot and write {out}?", robot.idle):  # type: ignore[attr-defined]
            say("calibrate: not confirmed: nothing was uploaded or written")
            return EXIT_ABORTED
        digest = upload(robot, cal, str(out))
        cal.save(out)
        say(f"calibrate: robot {robot_id:08x}: calibration {digest} uploaded and written to {out}")
        if args.json:
            print(json.dumps({
                "robot_id": f"{robot_id:08x}", "file": str(out), "calibration_hash": digest,
                "servos": [{"servo": j.servo, "name": j.name, "pulse_us": list(j.pulse_us),
                            "keys": j.keys, **vars(j.calibration)} for j in jogs],
            }, indent=1))  # fmt: skip
        return EXIT_OK
    except Aborted as exc:
        say(f"calibrate: {exc}; the robot is disarmed, nothing was written")
        return EXIT_ABORTED
    except KeyboardInterrupt:
        say("calibrate: interrupted: the robot is disarmed, nothing was written")
        return EXIT_INTERRUPTED
    except (LinkError, CalibrationError) as exc:
        say(f"error: {exc}; the robot is disarmed (or its watchdog disarms it), nothing written")
        return EXIT_LINK
    finally:
        if robot is not None:
            robot.close()  # disarms
