"""`rat-hil calibrate --port PORT --robot-id ID [--only servos|imu|feet]`: calibrate, guided.

servos (calibration/servos.py): each servo is jogged to two reference poses and, the robot
lifted, to its stops in each sense (its safe range; --no-range: the policy's +-pi/2); the
result is uploaded to the firmware (disarmed) and saved. imu (calibration/imu.py): the gyro bias of
the robot standing still, the accelerometer's offset and scale from six orientations and the
mounting tilt from the level one. feet (calibration/feet.py): lifted vs standing readings ->
a contact threshold per foot, with a margin check. The imu part is uploaded (RAT_CALIB_IMU_SET,
disarmed: the firmware corrects its IMU samples with it before its estimator) and saved; the
feet part too (RAT_CALIB_FEET_SET: the firmware makes each foot's contact bit from its reading
and threshold), each checked against the firmware's hash. Nothing moves
before the operator confirms, Ctrl-C or "abort" disarms and writes nothing, and nothing is
uploaded or written before a second confirmation.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

# exit codes: 0 written; 2 usage / wrong robot; 130 Ctrl-C (disarmed, nothing written) are the
# shared ones of every verb that drives a robot (core.exits)
from rat_hil.core.exits import EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE

#: calibrate's own: declined or aborted by the operator (nothing written)
EXIT_ABORTED = 1
#: calibrate's own: link or firmware error (deploy tells port, handshake and loss apart)
EXIT_LINK = 3
STEPS = ("servos", "imu", "feet")


def add_parser(p: argparse.ArgumentParser) -> None:
    from rat_hil.robot.factory import DEFAULT_BAUD, PORT_HELP

    p.add_argument("--port", required=True, help=PORT_HELP)
    p.add_argument(
        "--robot-id",
        required=True,
        metavar="ID",
        help="the robot's id (8 hex digits as `rat-hil deploy --dry-run` prints it; "
        "the SITL is 00000000): refused if the firmware reports another",
    )
    p.add_argument(
        "--only",
        choices=STEPS,
        default="servos",
        help="the step to run (default servos; imu: gyro bias, accelerometer, mounting; "
        "feet: contact thresholds)",
    )
    p.add_argument(
        "--out",
        type=Path,
        metavar="PATH",
        help="calibration file to write (default: the robot's own file in the data "
        "directory, which deploy --calibration auto reads)",
    )
    p.add_argument(
        "--no-range",
        action="store_true",
        help="servos: skip the STOP poses (the range is then the policy's +-pi/2)",
    )
    p.add_argument(
        "--no-tilt-check",
        action="store_true",
        help="servos: skip the IMU's check of the hips' zeros (robot standing, each "
        "hip swung +-0.3 rad)",
    )
    p.add_argument(
        "--baud", type=int, default=DEFAULT_BAUD, help=f"baud rate (default {DEFAULT_BAUD})"
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout")


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


#: what a failed connection did: connecting never arms
NOTHING = "nothing was armed or moved, nothing written"


class NotConnected(Exception):
    """No session with the firmware came about (the port did not open, or nothing answered
    on it): nothing was armed or moved. code: the exit code (deploy's for the same fault)."""

    def __init__(self, message: str, code: int = EXIT_LINK) -> None:
        super().__init__(message)
        self.code = code


def _connect(args: argparse.Namespace) -> Any:
    """The link for the step: the IMU step and the servo step's tilt check want tick
    telemetry of the IMU's readings (on the SITL only observation mode "estimated" gets them;
    a firmware without an estimator sends its IMU as it is). Raises NotConnected when no
    session came about (connecting never arms)."""
    from rat_hil.robot.capabilities import FirmwareRefused, LinkError
    from rat_hil.robot.factory import robot_for
    from rat_hil.robot.ports import dead_port_error, port_error

    def connect(**kw: Any) -> Any:
        try:  # a port string no backend takes (e.g. slcan:// without python-can): usage
            robot = robot_for(args.port, baud=args.baud, **kw)
        except LinkError as exc:
            raise NotConnected(f"{exc} ({NOTHING})", EXIT_USAGE) from exc
        try:
            robot.open()  # apart, so that a port that does not open is said so
        except LinkError as exc:
            dead = dead_port_error(args.port)
            why = dead if dead is not None else port_error(args.port, exc)
            raise NotConnected(
                f"could not open the port {args.port!r} ({NOTHING}): {why}",
                EXIT_USAGE if dead is not None else EXIT_LINK,
            ) from exc
        try:
            return robot.connect()
        except FirmwareRefused:
            raise
        except LinkError as exc:
            raise NotConnected(
                f"no session with a firmware on {args.port!r} ({NOTHING}): {exc}"
            ) from exc

    if args.only == "servos" and args.no_tilt_check:
        return connect()
    if args.only == "feet":
        return connect(telemetry=True)
    try:
        return connect(telemetry=True, obs_mode="estimated")
    except FirmwareRefused:
        return connect(telemetry=True)


def main(args: argparse.Namespace, operator: object = None) -> int:
    from calibration.file import CalibrationError, calibration_path, load
    from calibration.file import parse_robot_id as parse
    from calibration.operator import Aborted
    from calibration.servos import TerminalOperator
    from rat_hil.robot.capabilities import LinkError

    try:
        robot_id = parse(args.robot_id)
    except ValueError as exc:
        _say(f"error: --robot-id: {exc}")
        return EXIT_USAGE
    out = args.out if args.out is not None else calibration_path(robot_id)
    op: Any = operator if operator is not None else TerminalOperator()
    robot = None
    try:
        robot = _connect(args)
        reported = int(robot.info.robot_id, 16)
        if reported != robot_id:
            _say(
                f"error: the firmware on {args.port!r} is robot {reported:08x}, not "
                f"{robot_id:08x} (--robot-id): check the port, or give its id"
            )
            return EXIT_USAGE
        previous = None
        if out.exists():
            try:
                previous = load(out, robot_id)
            except CalibrationError as exc:  # its other parts cannot be kept
                _say(f"warning: {exc}")
        if args.only == "servos":
            return _servos(
                robot,
                op,
                robot_id,
                out,
                previous,
                args.json,
                ranges=not args.no_range,
                tilt=not args.no_tilt_check,
            )
        step = {"imu": _imu, "feet": _feet}[args.only]
        return step(robot, op, robot_id, out, previous, args.json)
    except NotConnected as exc:  # connecting never arms: the robot did not move
        _say(f"error: {exc}")
        return exc.code
    except Aborted as exc:
        _say(f"calibrate: {exc}; the robot is disarmed, nothing was written")
        return EXIT_ABORTED
    except KeyboardInterrupt:
        _say("calibrate: interrupted: the robot is disarmed, nothing was written")
        return EXIT_INTERRUPTED
    except (LinkError, CalibrationError) as exc:
        _say(f"error: {exc}; the robot is disarmed (or its watchdog disarms it), nothing written")
        return EXIT_LINK
    finally:
        if robot is not None:
            robot.close()  # disarms


def _servos(
    robot: Any,
    op: Any,
    robot_id: int,
    out: Path,
    previous: Any,
    as_json: bool,
    ranges: bool = True,
    tilt: bool = True,
) -> int:
    from calibration.file import Calibration
    from calibration.servos import jog_servos
    from calibration.upload import upload

    jogs = jog_servos(robot, op, ranges=ranges, tilt_check=tilt)
    cal = Calibration(
        robot_id=robot_id,
        servos=tuple(j.calibration for j in jogs),
        imu=previous.imu if previous else None,
        feet=previous.feet if previous else None,
    )
    for j in jogs:
        c = j.calibration
        _say(
            f"  servo {j.servo} {j.name:8s} neutral {c.neutral_us:6.0f} us  direction "
            f"{c.direction:+d}  {c.us_per_rad:6.1f} us/rad  range {c.min_rad:+.3f}.."
            f"{c.max_rad:+.3f} rad, {c.min_us}..{c.max_us} us"
            + (f" (stops at {j.stops_us[0]} and {j.stops_us[1]} us)" if j.stops_us else "")
        )
    flagged = [j.servo for j in jogs if j.tilt_check is not None and j.tilt_check.flagged]
    warn = (
        f" The IMU's tilt check flags servo(s) {', '.join(map(str, flagged))}: their zero "
        "looks off (answer n and calibrate again)."
        if flagged
        else ""
    )
    if not op.confirm(
        f"Upload this servo calibration (hash {cal.firmware_hash():08x}) to "
        f"the robot and write {out}?{warn}",
        robot.idle,
    ):
        _say("calibrate: not confirmed: nothing was uploaded or written")
        return EXIT_ABORTED
    digest = upload(robot, cal, str(out))
    cal.save(out)
    _say(f"calibrate: robot {robot_id:08x}: calibration {digest} uploaded and written to {out}")
    if as_json:
        print(
            json.dumps(
                {
                    "robot_id": f"{robot_id:08x}",
                    "file": str(out),
                    "calibration_hash": digest,
                    "servos": [
                        {
                            "servo": j.servo,
                            "name": j.name,
                            "pulse_us": list(j.pulse_us),
                            "stops_us": list(j.stops_us) if j.stops_us else None,
                            "tilt_check": None
                            if j.tilt_check is None
                            else {
                                "diff_rad": list(j.tilt_check.diff),
                                "zero_error_rad": j.tilt_check.zero_error_rad,
                                "flagged": j.tilt_check.flagged,
                            },
                            "keys": j.keys,
                            **vars(j.calibration),
                        }
                        for j in jogs
                    ],
                },
                indent=1,
            )
        )
    return EXIT_OK


def _imu(robot: Any, op: Any, robot_id: int, out: Path, previous: Any, as_json: bool) -> int:
    from calibration.file import Calibration, ImuCalibration
    from calibration.imu import measure_imu
    from calibration.upload import imu_hash, takes_imu, upload_imu

    res = measure_imu(robot, op)
    g, a = res.gyro, res.accel
    _say(
        f"  gyro bias {[round(b, 5) for b in g.bias]} rad/s (std "
        f"{[round(s, 5) for s in g.std]} over {g.ticks} ticks, try {g.tries})"
    )
    _say(
        f"  accelerometer offset {[round(v, 4) for v in a.offset]} m/s^2, scale "
        f"{[round(v, 5) for v in a.scale]}"
    )
    _say(f"  mounting {[round(v, 6) for v in a.mounting]} (w x y z): tilt {a.tilt_deg:.2f} deg")
    imu = ImuCalibration(
        gyro_bias=g.bias, accel_offset=a.offset, accel_scale=a.scale, mounting=a.mounting
    )
    cal = Calibration(
        robot_id=robot_id,
        servos=previous.servos if previous else None,
        imu=imu,
        feet=previous.feet if previous else None,
    )
    takes = takes_imu(robot)
    where = (
        f"upload this IMU calibration (hash {imu_hash(imu):08x}) to the robot and write {out}"
        if takes
        else f"write this IMU calibration to {out} (this firmware takes "
        "no IMU calibration, no RAT_CAP_IMU_CALIBRATION: the file only)"
    )
    report = {
        "gyro_bias": list(g.bias),
        "std": list(g.std),
        "ticks": g.ticks,
        "tries": g.tries,
        "accel_offset": list(a.offset),
        "accel_scale": list(a.scale),
        "mounting": list(a.mounting),
        "tilt_deg": a.tilt_deg,
        "faces": {k: list(v) for k, v in a.faces.items()},
    }
    # disarmed: measure_imu disarmed at its end
    part = _Part("IMU calibration", "imu_calibration_hash", "imu", upload_imu)
    return _confirm_upload(robot, op, robot_id, out, cal, where, part, report, as_json)


def _feet(robot: Any, op: Any, robot_id: int, out: Path, previous: Any, as_json: bool) -> int:
    from calibration.feet import FOOT_NAMES, measure_feet
    from calibration.file import Calibration, FeetCalibration
    from calibration.upload import feet_hash, takes_feet, upload_feet

    res = measure_feet(robot, op)
    for k, name in enumerate(FOOT_NAMES):
        _say(
            f"  foot {name}: lifted {res.unloaded[k]:.3f} N, standing {res.loaded[k]:.3f} N "
            f"-> threshold {res.threshold[k]:.3f} N"
        )
    cal = Calibration(
        robot_id=robot_id,
        servos=previous.servos if previous else None,
        imu=previous.imu if previous else None,
        feet=FeetCalibration(res.threshold, res.unloaded, res.loaded),
    )
    assert cal.feet is not None
    takes = takes_feet(robot)
    where = (
        f"upload these foot thresholds (hash {feet_hash(cal.feet):08x}) to the robot and "
        f"write {out}"
        if takes
        else f"write these foot thresholds to {out} (this firmware "
        "takes no foot calibration, no RAT_CAP_FOOT_CALIBRATION: update it to use them)"
    )
    report = {
        "threshold": list(res.threshold),
        "unloaded": list(res.unloaded),
        "loaded": list(res.loaded),
        "noise": list(res.noise),
    }
    # disarmed: measure_feet disarmed at its end
    part = _Part("foot thresholds", "foot_calibration_hash", "feet", upload_feet)
    return _confirm_upload(robot, op, robot_id, out, cal, where, part, report, as_json)


class _Part(NamedTuple):
    """What differs between the IMU and the feet steps' confirm-upload-write tail."""

    #: the part as the final message names it
    name: str
    #: the JSON report's key of the firmware's hash and of the part's own numbers
    hash_key: str
    key: str
    #: calibration.upload's upload_imu / upload_feet: the firmware's hash, None if not taken
    upload: Callable[[Any, Any, str], str | None]


def _confirm_upload(
    robot: Any,
    op: Any,
    robot_id: int,
    out: Path,
    cal: Any,
    where: str,
    part: _Part,
    report: dict[str, Any],
    as_json: bool,
) -> int:
    """Ask `where` (the sentence, uncapitalised), then upload the part (when the firmware
    takes it), write the file and report."""
    if not op.confirm(where[0].upper() + where[1:] + "?", robot.idle):
        _say("calibrate: not confirmed: nothing was uploaded or written")
        return EXIT_ABORTED
    digest = part.upload(robot, cal, str(out))
    cal.save(out)
    _say(
        f"calibrate: robot {robot_id:08x}: {part.name} "
        f"{'uploaded (hash ' + digest + ') and ' if digest else ''}written to {out}"
    )
    if as_json:
        print(
            json.dumps(
                {
                    "robot_id": f"{robot_id:08x}",
                    "file": str(out),
                    part.hash_key: digest,
                    part.key: report,
                },
                indent=1,
            )
        )
    return EXIT_OK
