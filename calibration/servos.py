"""Servo calibration by jogging: neutral pulse, direction, us per radian and safe range.

The operator moves one servo at a time, in small steps, until its leg matches a reference
pose (docs/calibration.md shows them): first the servo's ZERO pose, then PLUS, REF_RAD from
zero in the joint's positive sense. The pulse the firmware sent at each pose is known
exactly (the firmware's current table through ratfw_servo_map, the one owner of the
mapping), so

    neutral_us = pulse at ZERO,  direction = sign(pulse at PLUS - pulse at ZERO),
    us_per_rad = |pulse at PLUS - pulse at ZERO| / REF_RAD.

Pulses are whole microseconds: at about 500 us/rad the zero is recovered to 1 us (2 mrad) if
the operator matches each pose to a fine step (FINE_STEP, 1 us with the default table), the
scale to 1 us in REF_RAD * us_per_rad (0.4 %).

The range (ranges=True): with the robot lifted, each servo is jogged in each sense until its
leg stops following (a mechanical stop, or the servo's own end of travel) and back until it
just follows again (the STOP poses). It is jogged through a table of its own (range_row: the
fitted zero and direction, the firmware's whole 400..2600 us over the action's -1..1), so a
stop anywhere the firmware can send a pulse is reached, and "+" is the joint's positive
sense. The range is RANGE_MARGIN_RAD inside the stops, at most the policy's +-pi/2
(min_rad/max_rad), and the pulses it maps to (min_us/max_us). The robot's table is put back
before the procedure goes on (or fails).

Safety: nothing moves until the operator confirms (arming); any exception, Ctrl-C or "abort"
leaves with the robot disarmed (the caller closes the LinkRobot) and nothing written; the
result is only uploaded and saved after a second confirmation, with the robot disarmed.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import select
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np

from calibration.file import ServoCalibration
from calibration.operator import LIFTED, STANDING, Aborted, Operator, Placement, Pose
from calibration.poses import REF_RAD, pose_text
from rat_hil.core.config import N_SERVOS

if TYPE_CHECKING:  # the robot interface a procedure drives (any backend that has it)
    from rat_hil.robot.capabilities import CalibrationRobot

#: the second reference pose is REF_RAD (rad, calibration/poses.py) from zero in the joint's
#: positive sense
#: jog steps in normalised action units: 1 and 20 us with the default table (800 us per 1.0)
FINE_STEP = 1.0 / 800.0
COARSE_STEP = 20.0 / 800.0
KEYS: dict[str, float] = {"+": FINE_STEP, "-": -FINE_STEP, "++": COARSE_STEP, "--": -COARSE_STEP}
OK, ABORT = "ok", "abort"
#: clusters held after each jog step: the servo reaches the new angle (and a human sees it)
SETTLE_CLUSTERS = 2
#: a pose that takes more key presses than this is abandoned (an operator that never says ok)
MAX_KEYS_PER_POSE = 4000
#: the firmware's absolute pulse range (docs/protocol.md section 8, RATFW_SERVO_ABS_*_US)
ABS_MIN_US, ABS_MAX_US = 400, 2600
HALF_PI_F32 = float(np.float32(math.pi / 2))
#: the safe range ends this far (rad) inside the stops the jog found: a servo held against a
#: stop stalls (current, heat, a stripped horn); 0.05 rad is about 3 deg
RANGE_MARGIN_RAD = 0.05


POSES = (
    Pose(
        "zero",
        0.0,
        "jog the leg to its ZERO pose (the leg as the twin hangs it at servo angle 0), then ok",
    ),
    Pose(
        "plus",
        REF_RAD,
        f"jog the leg to its PLUS pose, {math.degrees(REF_RAD):.1f} deg from "
        "ZERO in the joint's positive sense, then ok",
    ),
)
_STOP_TEXT = (
    "jog the leg in the joint's {sense} sense ({what}) until it STOPS FOLLOWING (it no "
    "longer moves on a key, the servo may buzz: a mechanical stop or the servo's end "
    "of travel), then back with single steps until it just moves again, then ok"
)
STOP_POSES = (
    Pose(
        "min",
        -math.pi / 2,
        _STOP_TEXT.format(sense="NEGATIVE", what="hip backward, reel unwinding"),
        stop=-1,
    ),
    Pose(
        "max",
        math.pi / 2,
        _STOP_TEXT.format(sense="POSITIVE", what="hip forward, reel winding"),
        stop=1,
    ),
)


@dataclass(frozen=True)
class ServoJog:
    """What the jog found for one servo."""

    servo: int
    name: str
    action: tuple[float, float]  # the normalised action at ZERO and at PLUS
    pulse_us: tuple[int, int]  # the pulses the firmware sent there
    keys: int  # key presses it took
    calibration: ServoCalibration
    #: the pulses at the STOP poses (min, max: the joint's negative and positive sense), or None
    stops_us: tuple[int, int] | None = None
    #: the IMU's check of a hip's zero (calibration/refine.py), or None
    tilt_check: Any = None


def fit_servo(
    pulse_zero: int,
    pulse_plus: int,
    ref_rad: float = REF_RAD,
    stops_us: tuple[int, int] | None = None,
    margin_rad: float = RANGE_MARGIN_RAD,
) -> ServoCalibration:
    """The calibration of a servo from its pulses at the two reference poses, and its range
    from the pulses at its stops (None: the policy's +-pi/2)."""
    delta = float(pulse_plus) - float(pulse_zero)
    if delta == 0.0:
        raise Aborted(
            f"the servo got the same pulse ({pulse_zero} us) at both reference "
            "poses: it is not connected, or the poses were not matched"
        )
    direction = 1 if delta > 0 else -1
    per_rad = abs(delta) / ref_rad
    lo, hi = -HALF_PI_F32, HALF_PI_F32
    if stops_us is not None:
        q = sorted((float(us) - pulse_zero) / (direction * per_rad) for us in stops_us)
        lo, hi = max(lo, q[0] + margin_rad), min(hi, q[1] - margin_rad)
        if not lo < 0.0 < hi:
            raise Aborted(
                f"the stops found ({stops_us[0]} and {stops_us[1]} us: "
                f"{q[0]:+.3f} and {q[1]:+.3f} rad from the zero) leave no range "
                f"around the zero {margin_rad} rad inside them: were the STOP "
                "poses jogged in both senses?"
            )
        lo, hi = float(np.float32(lo)), float(np.float32(hi))
    ends = sorted(pulse_zero + direction * per_rad * q for q in (lo, hi))
    # a pulse range inside the angle range (rounded inwards) with a range; outwards without
    # one, as before (the angle limits are then the ones that act)
    inward = stops_us is not None
    return ServoCalibration(
        neutral_us=float(pulse_zero),
        direction=direction,
        us_per_rad=per_rad,
        min_rad=lo,
        max_rad=hi,
        # (inwards past float32 noise: 1874.99999 us is 1875)
        min_us=max(ABS_MIN_US, math.ceil(ends[0] - 1e-3) if inward else math.floor(ends[0])),
        max_us=min(ABS_MAX_US, math.floor(ends[1] + 1e-3) if inward else math.ceil(ends[1])),
    )


def range_row(neutral_us: float, direction: int) -> tuple[float, ...]:
    """The table row a servo's STOP poses are jogged with (the firmware's calibration fields,
    LinkRobot.calibration's order): its fitted zero at action 0 and direction, so "+" is the
    joint's positive sense, and the firmware's whole pulse range within the action's -1..1."""
    c = float(np.float32(neutral_us))
    per_rad = max(ABS_MAX_US - c, c - ABS_MIN_US) / HALF_PI_F32
    return (c, per_rad, -HALF_PI_F32, HALF_PI_F32, ABS_MIN_US, ABS_MAX_US, int(direction))


def jog_servos(
    robot: CalibrationRobot,
    operator: Operator,
    servos: Sequence[int] = range(N_SERVOS),
    ranges: bool = True,
    tilt_check: bool = False,
) -> list[ServoJog]:
    """Arm (after the operator confirms), jog each servo to ZERO and PLUS, then (ranges) with
    the robot lifted to its stops in each sense, then (tilt_check, all 8 servos jogged; robot
    with tick telemetry of its IMU) standing, the IMU's check of the hips' zeros
    (calibration/refine.py); disarm.

    robot: a connected LinkRobot (disarmed). Returns one ServoJog per servo; raises Aborted
    (robot disarmed by the caller's close) if the operator aborts or declines.
    """
    from rat_hil.core.config import N_SERVOS
    from rat_hil.native.binding import servo_cal, servo_map

    names = _servo_names()
    table = [servo_cal(*row) for row in robot.calibration]  # what the firmware maps with
    if not operator.confirm(
        "The robot will be ARMED: all servos go to their current neutral and then move one "
        "at a time. Is it on its stand with the legs free?",
        robot.idle,
    ):
        raise Aborted("not confirmed: nothing was armed")
    robot.reset()
    action = np.zeros(N_SERVOS)
    fits = []
    for i, k in enumerate(servos):
        actions: list[float] = []
        pulses: list[int] = []
        presses = 0
        for pose in POSES:
            operator.say(
                f"[{i + 1}/{len(servos)}] servo {k} ({names[k]}): {pose.text}\n"
                f"{pose_text(names[k], pose.name)}"
            )
            presses += _jog(
                robot,
                operator,
                k,
                names[k],
                pose,
                action,
                table[k],
                origin_us=pulses[0] if pulses else None,
            )
            _, us, _ = servo_map(float(action[k]), table[k])
            actions.append(float(action[k]))
            pulses.append(int(us))
            operator.say(
                f"servo {k} {pose.name}: {us} us"
                + (
                    ""
                    if len(pulses) > 1 or presses
                    else " (no jog: ZERO is where the "
                    "robot's current table puts the servo's neutral)"
                )
            )
        fits.append((k, actions, pulses, presses))
        action[k] = actions[0]  # the leg back to its zero for the next servos
        for _ in range(SETTLE_CLUSTERS):
            robot.step(action)
    stops: dict[int, tuple[tuple[int, int], int]] = {}
    if ranges:
        stops = _jog_stops(robot, operator, [(k, p) for k, _, p, _ in fits], names)
    results = []
    for k, actions, pulses, presses in fits:
        got, more = stops.get(k, (None, 0))
        cal = fit_servo(pulses[0], pulses[1], stops_us=got)
        results.append(
            ServoJog(
                k,
                names[k],
                (actions[0], actions[1]),
                (pulses[0], pulses[1]),
                presses + more,
                cal,
                got,
            )
        )
    if tilt_check and [r.servo for r in results] == list(range(N_SERVOS)):
        from calibration.refine import check_hips

        if ranges:
            robot.reset()  # the STOP poses disarmed to put the robot's table back
        checks = {c.servo: c for c in check_hips(robot, operator, [r.calibration for r in results])}
        results = [dataclasses.replace(r, tilt_check=checks.get(r.servo)) for r in results]
    robot.disarm()
    return results


def _jog(
    robot: CalibrationRobot,
    operator: Operator,
    k: int,
    name: str,
    pose: Pose,
    action: np.ndarray,
    cal: Any,
    origin_us: int | None = None,
    fit: ServoCalibration | None = None,
) -> int:
    """Keys for servo k until the operator says ok at `pose`; action[k] is left there.
    Returns the key presses.

    Before each key the operator is told the pulse being sent and its angle: for a reference
    pose by the robot's current table `cal` (what the firmware thinks it commands), for a
    STOP pose from the jogged ZERO by `fit` (the fit of the reference poses). An ok that
    cannot be the pose is refused at once and the jog goes on (nothing before it is lost):
    PLUS at ZERO's pulse `origin_us` (the servo was not moved from ZERO), a STOP pose not
    beyond RANGE_MARGIN_RAD in its sense from the zero (no range would be left inside it)."""
    from rat_hil.native.binding import MAP_LIMITED, servo_map

    n = 0
    while True:
        q, us, _ = servo_map(float(action[k]), cal)
        operator.say(_command_text(name, pose, us, q, origin_us, fit))
        key = operator.key(k, name, pose, robot.idle)
        if key == OK:
            refusal = _refusal(k, name, pose, us, origin_us, fit)
            if not refusal:
                return n
            operator.say(refusal)
            continue
        if key == ABORT:
            raise Aborted(f"aborted by the operator at servo {k} ({name})")
        n += 1
        if n > MAX_KEYS_PER_POSE:
            raise Aborted(f"servo {k} ({name}): no '{OK}' after {MAX_KEYS_PER_POSE} steps")
        step = KEYS.get(key)
        if step is None:
            what = "Enter alone moves nothing" if not key else f"unknown key {key!r}"
            operator.say(f"{what}: type one of {' '.join(KEYS)} {OK} {ABORT}, then Enter")
            continue
        new = float(np.float32(np.clip(action[k] + step, -1.0, 1.0)))
        if new == action[k]:
            operator.say(f"servo {k} is at the end of its command range (action {new:+.3f})")
        elif servo_map(new, cal)[2] & MAP_LIMITED and not pose.stop:
            operator.say(
                f"servo {k} is at a limit of the robot's current calibration "
                f"({servo_map(new, cal)[1]} us): if the pose is beyond it, "
                "upload a wider table (e.g. the default) first"
            )
        action[k] = new
        for _ in range(SETTLE_CLUSTERS):
            robot.step(action)


def _from_zero(us: int, fit: ServoCalibration) -> float:
    """The joint angle (rad) of pulse `us` from the jogged ZERO, by the reference poses' fit."""
    return (us - fit.neutral_us) / (fit.direction * fit.us_per_rad)


def _command_text(
    name: str, pose: Pose, us: int, q: float, origin_us: int | None, fit: ServoCalibration | None
) -> str:
    """What is being commanded now, for the operator."""
    if fit is not None:
        a = _from_zero(us, fit)
        return (
            f"  {name} {pose.name}: sending {us} us = {a:+.3f} rad ({math.degrees(a):+.1f} "
            "deg) from the jogged ZERO"
        )
    text = (
        f"  {name} {pose.name}: sending {us} us = {q:+.3f} rad ({math.degrees(q):+.1f} deg) "
        "by the robot's current table"
    )
    return text if origin_us is None else f"{text}, {us - origin_us:+d} us from ZERO"


def _refusal(
    k: int, name: str, pose: Pose, us: int, origin_us: int | None, fit: ServoCalibration | None
) -> str:
    """Why an ok at this pulse cannot be the pose ("" if it can)."""
    if not pose.stop:
        if origin_us is None or us != origin_us:
            return ""
        return (
            f"refused: servo {k} ({name}) is still at {us} us, the pulse of its ZERO, so "
            f"the leg has not moved: the {pose.name.upper()} pose is "
            f"{math.degrees(pose.angle_rad):.1f} deg from ZERO. Jog it there (++ / -- and "
            "+ / -), then ok; its ZERO is kept"
        )
    assert fit is not None
    sense = "NEGATIVE" if pose.stop < 0 else "POSITIVE"
    a = _from_zero(us, fit) * pose.stop  # > 0: in the pose's sense
    if us == round(fit.neutral_us):
        where = f"is still at its ZERO ({us} us): the leg has not moved"
    elif a <= RANGE_MARGIN_RAD:
        where = (
            f"is at {us} us, {abs(a):.3f} rad from its ZERO on the "
            f"{'wrong' if a <= 0 else 'right'} side: a stop there leaves no range "
            f"{RANGE_MARGIN_RAD} rad inside it"
        )
    else:
        return ""
    return (
        f"refused: servo {k} ({name}) {where}. The {pose.name.upper()} stop is found "
        f"by jogging in the joint's {sense} sense until the leg stops following; then ok "
        "(the poses before it are kept)"
    )


def _jog_stops(
    robot: CalibrationRobot, operator: Operator, fits: list, names: Sequence[str]
) -> dict[int, tuple[tuple[int, int], int]]:
    """The STOP poses of every servo, the robot lifted, each through its range_row (uploaded
    while disarmed; the robot's own table is put back at the end, also on failure).
    Returns servo -> ((pulse at min, pulse at max), key presses)."""
    from rat_hil.core.config import N_SERVOS
    from rat_hil.native.binding import MAP_LIMITED, servo_cal, servo_map

    original = tuple(robot.calibration)
    rows = {k: range_row(float(p[0]), 1 if p[1] > p[0] else -1) for k, p in fits}
    fits_by_servo = {k: fit_servo(p[0], p[1]) for k, p in fits}  # for the angles shown
    out: dict[int, tuple[tuple[int, int], int]] = {}
    robot.disarm()
    try:
        for k, row in rows.items():
            robot.set_calibration(k, row)
        robot.reset()  # armed again: every servo at action 0, the jogged ones at their zero
        operator.place(LIFTED, robot.idle)
        action = np.zeros(N_SERVOS)
        for i, (k, row) in enumerate(rows.items()):
            cal = servo_cal(*row)
            got, presses = [], 0
            for pose in STOP_POSES:
                operator.say(f"[range {i + 1}/{len(rows)}] servo {k} ({names[k]}): {pose.text}")
                presses += _jog(
                    robot, operator, k, names[k], pose, action, cal, fit=fits_by_servo[k]
                )
                _, us, bits = servo_map(float(action[k]), cal)
                got.append(int(us))
                end = (
                    " (the end of the firmware's pulse range: no stop before it)"
                    if (bits & MAP_LIMITED)
                    else ""
                )
                operator.say(f"servo {k} {pose.name} stop: {us} us{end}")
                action[k] = 0.0  # back to its zero before the other sense / the next servo
                for _ in range(SETTLE_CLUSTERS):
                    robot.step(action)
            out[k] = ((got[0], got[1]), presses)
        operator.place(STANDING, robot.idle)  # the robot back on its feet for what follows
        robot.disarm()
    finally:
        _restore(robot, original, rows)
    return out


def _restore(robot: CalibrationRobot, original: Sequence[Sequence[float]], changed: Any) -> None:
    """Put the robot's table back (disarmed) where the STOP poses changed it."""
    with contextlib.suppress(Exception):
        robot.disarm()
    for k in changed:
        robot.set_calibration(k, tuple(original[k]))


def _servo_names() -> tuple[str, ...]:
    from mujoco_twin.names import ACTUATOR_NAMES

    return ACTUATOR_NAMES


class TerminalOperator:
    """A human at a terminal: prompts on stderr, one key (a line) at a time on stdin."""

    def __init__(self, stdin: TextIO | None = None, stderr: TextIO | None = None) -> None:
        self.stdin = stdin or sys.stdin
        self.stderr = stderr or sys.stderr

    def say(self, text: str) -> None:
        print(text, file=self.stderr, flush=True)

    def _line(self, idle: Callable[[float], None]) -> str:
        while True:
            ready, _, _ = select.select([self.stdin], [], [], 0.0)
            if ready:
                line = self.stdin.readline()
                if not line:
                    raise Aborted("end of input")
                return line.strip()
            idle(0.1)  # the firmware's watchdog needs us while a human thinks

    def confirm(self, question: str, idle: Callable[[float], None]) -> bool:
        print(f"{question} [y/N] ", end="", file=self.stderr, flush=True)
        return self._line(idle).lower() in ("y", "yes")

    def place(self, placement: Placement, idle: Callable[[float], None]) -> None:
        print(
            f"[{placement.name}] {placement.text}; Enter when done (or abort): ",
            end="",
            file=self.stderr,
            flush=True,
        )
        if self._line(idle).lower() == ABORT:
            raise Aborted(f"aborted by the operator at {placement.name}")

    def key(self, servo: int, name: str, pose: Pose, idle: Callable[[float], None]) -> str:
        print(
            f"[{name} {pose.name}] + - (1 step) ++ -- (20 steps), ok, abort: ",
            end="",
            file=self.stderr,
            flush=True,
        )
        return self._line(idle)
