"""The calibration steps run in a SITL with the scripted operator (`rat-hil calibrate`, the
verb itself), and what they recovered against the errors the SITL injected (`--miscalibrate`:
rat_hil.sim.sitl.ServoErrors, ImuErrors, FootErrors) and the twin's own values."""

from __future__ import annotations

import contextlib
from typing import Any

import numpy as np

from rat_hil.bench.calibration.operator import ScriptedOperator
from rat_hil.sim.sitl import Sitl


def calibrate_in_sitl(
    sitl: Sitl, path: str, out: str, misjudge: dict[int, float] | None = None, ranges: bool = True
) -> tuple[int, dict[int, dict[str, Any]]]:
    """`rat-hil calibrate --only servos --json` on this SITL with the scripted operator
    (misjudge: ScriptedOperator's; ranges=False: with --no-range). Returns the key presses and
    each hip's tilt check (the JSON's: zero_error_rad, diff_rad, flagged)."""
    import io
    import json

    from rat_hil.cli import calibrate as cli
    from rat_hil.cli.main import build_parser

    argv = ["calibrate", "--port", path, "--robot-id", "0", "--out", out, "--json"]
    args = build_parser().parse_args(argv + ([] if ranges else ["--no-range"]))
    op = ScriptedOperator(sitl.twin.servo_setpoints, sitl=sitl, misjudge=misjudge)
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = cli.main(args, operator=op)
    if rc != cli.EXIT_OK:
        raise RuntimeError(f"calibrate exited {rc}")
    checks = {
        s["servo"]: s["tilt_check"] for s in json.loads(buf.getvalue())["servos"] if s["tilt_check"]
    }
    return op.presses, checks


def imu_in_sitl(sitl: Sitl, path: str, out: str) -> dict[str, float]:
    """`rat-hil calibrate --only imu` here: its errors against the IMU model (imu_errors)."""
    from calibration.file import load
    from rat_hil.cli import calibrate as cli
    from rat_hil.cli.main import build_parser

    args = build_parser().parse_args(
        ["calibrate", "--port", path, "--robot-id", "0", "--only", "imu", "--out", out]
    )
    rc = cli.main(args, operator=ScriptedOperator(sitl.twin.servo_setpoints, sitl=sitl))
    if rc != cli.EXIT_OK:
        raise RuntimeError(f"calibrate --only imu exited {rc}")
    return imu_errors(sitl, load(out).imu)


def imu_errors(sitl: Sitl, imu: Any) -> dict[str, float]:
    """Recovered vs the IMU model's own values after the run (its turn-on draws of this
    episode plus the injected fixed parts, the bias walk included): max abs per axis."""
    from calibration.imu import quat_matrix

    model = sitl.twin.imu
    mount = model.spec.mount_matrix()  # sensor axes in the trunk (site) frame
    up_true, up_got = mount[2, :], quat_matrix(imu.mounting)[2, :]  # trunk z in sensor axes
    tilt = float(np.degrees(np.arccos(np.clip(up_true @ up_got, -1.0, 1.0))))
    return {
        "gyro_err": float(np.abs(np.array(imu.gyro_bias) - model.bias[3:]).max()),
        "gyro_bias": float(np.abs(model.bias[3:]).max()),
        "acc_err": float(np.abs(np.array(imu.accel_offset) - model.bias[:3]).max()),
        "acc_bias": float(np.abs(model.bias[:3]).max()),
        "acc_scale_err": float(np.abs(np.array(imu.accel_scale) - 1.0 - model.scale[:3]).max()),
        "acc_scale": float(np.abs(model.scale[:3]).max()),
        "tilt_err_deg": tilt,
        "tilt_deg": float(np.degrees(np.arccos(np.clip(mount[2, 2], -1.0, 1.0)))),
    }


def feet_in_sitl(sitl: Sitl, path: str, out: str) -> dict[str, float]:
    """`rat-hil calibrate --only feet` here: the unloaded reading against the injected
    offset, and the threshold in true newtons as a fraction of the foot's standing load."""
    from calibration.file import load
    from rat_hil.cli import calibrate as cli
    from rat_hil.cli.main import build_parser

    args = build_parser().parse_args(
        ["calibrate", "--port", path, "--robot-id", "0", "--only", "feet", "--out", out]
    )
    rc = cli.main(args, operator=ScriptedOperator(sitl.twin.servo_setpoints, sitl=sitl))
    if rc != cli.EXIT_OK:
        raise RuntimeError(f"calibrate --only feet exited {rc}")
    import mujoco_twin

    e = sitl.foot_errors
    assert e is not None
    feet = load(out).feet
    offset, gain = np.asarray(e.offset_n), np.asarray(e.gain)
    lifted, loaded = np.array(feet.unloaded), np.array(feet.loaded)
    twin = mujoco_twin.Twin("plane")
    standing = twin.read_sample().foot_force  # the settled start pose
    th = (np.array(feet.threshold) - offset) / gain / standing  # of that standing load
    weight = float(twin.model.body_subtreemass[twin.model.jnt_bodyid[0]] * 9.81)
    return {
        "foot_offset": float(np.abs(offset).max()),
        "foot_gain": float(np.abs(gain - 1).max()),
        "foot_offset_err": float(np.abs(lifted - offset).max()),
        "weight_err": float(abs(((loaded - offset) / gain).sum() / weight - 1.0)),
        "threshold_fraction": (float(th.min()), float(th.max())),
    }


def ideal_servos(seed: int) -> Any:
    """The servo calibration that undoes `--miscalibrate seed`'s servo errors (a Calibration
    of robot 0): for tests of the steps that want calibrated servos (the feet stand on them)."""
    import math

    from calibration.file import Calibration, ServoCalibration
    from rat_hil.sim.sitl import ServoErrors

    rows = []
    for ideal in ServoErrors.draw(seed).ideal_calibration():
        c, d, per_rad = ideal["neutral_us"], int(ideal["direction"]), ideal["us_per_rad"]
        ends = sorted(c + d * per_rad * q for q in (-math.pi / 2, math.pi / 2))
        rows.append(
            ServoCalibration(
                neutral_us=c,
                direction=d,
                us_per_rad=per_rad,
                min_rad=-math.pi / 2,
                max_rad=math.pi / 2,
                min_us=max(400, math.floor(ends[0])),
                max_us=min(2600, math.ceil(ends[1])),
            )
        )
    return Calibration(robot_id=0, servos=tuple(rows))


def upload_ideal_servos(path: str, seed: int) -> Any:
    from calibration.upload import upload
    from rat_hil.robot.link import LinkRobot

    cal = ideal_servos(seed)
    with LinkRobot(path) as robot:
        upload(robot, cal)
    return cal


def servo_errors(
    seed: int, cal: Any, stops: list[tuple[float, float]] | None = None
) -> list[dict[str, float]]:
    """Recovered vs injected, per servo: zero (rad at a commanded 0), direction, scale, and
    (stops: joint_stops of the twin) the range's ends against range_truth."""
    from rat_hil.protocol import DEFAULT_SERVO_CALIBRATION
    from rat_hil.sim.sitl import ServoErrors

    errors = ServoErrors.draw(seed)
    centre, k0 = DEFAULT_SERVO_CALIBRATION[0], DEFAULT_SERVO_CALIBRATION[1]
    ideal = errors.ideal_calibration()
    out = []
    for k, s in enumerate(cal.servos):
        d, sc, z = errors.direction[k], errors.scale[k], errors.zero_rad[k]
        out.append(
            {
                "zero_rad": d * sc * (s.neutral_us - centre) / k0 + z,
                "injected_zero_rad": z,
                "direction_ok": s.direction == d,
                "scale_err": s.us_per_rad / ideal[k]["us_per_rad"] - 1.0,
            }
        )
    if stops is not None:
        for e, s, want in zip(out, cal.servos, range_truth(seed, cal, stops), strict=True):
            e["range_err"] = max(abs(s.min_rad - want[0]), abs(s.max_rad - want[1]))
            e["range"] = (s.min_rad, s.max_rad)
    return out


def checked_servo_errors(
    seed: int,
    cal: Any,
    stops: list[tuple[float, float]],
    checks: dict[int, Any],
    misjudged: tuple[list[dict[str, float]], dict[int, Any]] | None,
) -> list[dict[str, Any]]:
    """servo_errors with the tilt check's: per checked servo its zero error against the
    truth and its flag, and with a careless operator's calibration (misjudged: its
    servo_errors and checks) that one's zero, the check's estimate of it and its flag."""
    errs: list[dict[str, Any]] = list(servo_errors(seed, cal, stops))
    for k, c in checks.items():
        errs[k]["check_err"] = c["zero_error_rad"] - errs[k]["zero_rad"]
        errs[k]["check"] = c["zero_error_rad"]
        errs[k]["flagged"] = c["flagged"]
    if misjudged is not None:
        for k, c in misjudged[1].items():
            errs[k]["mis"] = (misjudged[0][k]["zero_rad"], c["zero_error_rad"], c["flagged"])
    return errs


def joint_stops(twin: Any) -> list[tuple[float, float]]:
    """Per servo, the joint angles (rad, the twin's servo frame) where its leg stops following:
    the servo's travel (+-pi/2, the twin clips the command) within the joint's range."""
    from mujoco_twin.names import SERVO_LIMIT_RAD

    m = twin.model
    out = []
    for q in twin._servo_qadr:  # noqa: SLF001 - the test's view of the twin's truth
        j = int(np.nonzero(m.jnt_qposadr == q)[0][0])
        lo, hi = (float(x) for x in m.jnt_range[j])
        out.append((max(lo, -SERVO_LIMIT_RAD), min(hi, SERVO_LIMIT_RAD)))
    return out


def range_truth(
    seed: int | None, cal: Any, stops: list[tuple[float, float]]
) -> list[tuple[float, float]]:
    """The range the STOP poses should give (RANGE_MARGIN_RAD inside the stops, at most
    +-pi/2), in the angles of the recovered calibration `cal`: each joint stop turned into the
    pulse the miscalibrated servo needs for it (the firmware's 400..2600 us at most)."""
    from calibration.servos import ABS_MAX_US, ABS_MIN_US, HALF_PI_F32, RANGE_MARGIN_RAD
    from rat_hil.protocol import DEFAULT_SERVO_CALIBRATION
    from rat_hil.sim.sitl import ServoErrors

    centre, k0 = DEFAULT_SERVO_CALIBRATION[0], DEFAULT_SERVO_CALIBRATION[1]
    e = ServoErrors.draw(seed) if seed is not None else None
    out = []
    for k, s in enumerate(cal.servos):
        d, sc, z = (e.direction[k], e.scale[k], e.zero_rad[k]) if e else (1, 1.0, 0.0)
        pulses = [
            min(ABS_MAX_US, max(ABS_MIN_US, centre + k0 * (q - z) / (d * sc))) for q in stops[k]
        ]
        q = sorted((p - s.neutral_us) / (s.direction * s.us_per_rad) for p in pulses)
        out.append(
            (max(-HALF_PI_F32, q[0] + RANGE_MARGIN_RAD), min(HALF_PI_F32, q[1] - RANGE_MARGIN_RAD))
        )
    return out
