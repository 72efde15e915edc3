"""What `rat-hil calibrate` tells a person (issue 25, item 4): each reference pose described and
drawn as the twin has it, the pulse and angle being sent before every key, a pose answered
without a jog refused at once (the jog goes on, nothing before it lost), and a port that does
not open said so (nothing was armed or moved)."""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np
import pytest

from calibration.operator import Pose
from calibration.poses import COL_MM, LEG_POINTS, leg_of, measure, picture, pose_text
from calibration.servos import RANGE_MARGIN_RAD, jog_servos
from rat_hil.bench.calibration.operator import ScriptedOperator, sitl_in_thread
from rat_hil.cli import calibrate as cli
from rat_hil.cli.main import build_parser
from rat_hil.protocol import DEFAULT_SERVO_CALIBRATION
from rat_hil.robot.link import LinkRobot

pytestmark = pytest.mark.timeout(300)

NAMES = ("fl_hip", "fl_reel", "fr_hip", "fr_reel", "rl_hip", "rl_reel", "rr_hip", "rr_reel")
#: the shown angle against the twin's servo: the pulse is whole microseconds (2 mrad)
ANGLE_TOL_RAD = 0.004
SENT = re.compile(r"(\w+) (\w+): sending (\d+) us = ([+-]\d+\.\d+) rad")


def test_the_pictures_are_the_twins_legs() -> None:
    """LEG_POINTS, which the descriptions and pictures are made of, are the twin's leg at each
    pose (measured again), the right legs the same as the left ones."""
    got = measure()
    for (leg, pose), points in got.items():
        want = LEG_POINTS[(leg_of(leg + "_hip")[0], pose)]
        assert np.abs(np.subtract(points, want)).max() <= 0.5, (leg, pose, points, want)
    # the poses are what the procedure says: PLUS swings the hip forward, the reel lifts the foot
    for end in ("front", "rear"):
        zero, hip, reel = (LEG_POINTS[(end, p)] for p in ("zero", "hip_plus", "reel_plus"))
        tip = math.atan2(hip[-1][0], -hip[-1][1]) - math.atan2(zero[-1][0], -zero[-1][1])
        assert tip == pytest.approx(0.5, abs=0.02)  # the tip turned REF_RAD about the axis
        assert reel[-1][1] > zero[-1][1] and reel[1] == zero[1]  # foot up, thigh unmoved


def test_the_picture_puts_the_foot_where_the_twin_has_it() -> None:
    for name in NAMES:
        end, _, kind = leg_of(name)
        art = picture(name, "plus").splitlines()[2:-1]  # the rows under the trunk line
        width = max(len(line) for line in art)
        rows = [line.ljust(width) for line in art]
        # two views side by side: the ZERO one, then the PLUS one
        axes = [c for c, ch in enumerate(rows[0]) if ch == "O"]
        tips = [(r, c) for r, line in enumerate(rows) for c, ch in enumerate(line) if ch == "*"]
        assert len(axes) == 2 and len(tips) == 2, (name, art)
        tips.sort(key=lambda t: t[1])
        for pose, axis, (_, col) in zip(("zero", f"{kind}_plus"), axes, tips, strict=True):
            dx = LEG_POINTS[(end, pose)][-1][0]
            assert abs((col - axis) * COL_MM - dx) <= COL_MM, (name, pose, col - axis, dx)
    text = pose_text("rl_reel", "plus")
    assert "rear left leg" in text and "mm higher" in text and "ZERO" in text


class Watching(ScriptedOperator):
    """The scripted operator, also noting at each key the angle its servo holds in the twin
    and the last pulse the procedure said it sends."""

    def __init__(self, *args, **kwargs) -> None:  # type: ignore[no-untyped-def]
        super().__init__(*args, **kwargs)
        self.seen: list[tuple[str, str, int, float, float]] = []

    def key(self, servo: int, name: str, pose: Pose, idle):  # type: ignore[no-untyped-def]
        m = SENT.search(self.said[-1])
        assert m is not None and m.group(1) == name, self.said[-1]  # said just before the key
        self.seen.append(
            (name, pose.name, int(m.group(3)), float(m.group(4)), float(self.truth()[servo]))
        )
        return super().key(servo, name, pose, idle)


def test_the_prompts_show_the_pose_and_the_pulse_and_angle_sent() -> None:
    """On the SITL with the default table (its servos exactly the default's), the pulse and
    angle said before each key are what the twin's servo is holding."""
    k0 = DEFAULT_SERVO_CALIBRATION[1]
    with sitl_in_thread() as (sitl, path, _):
        op = Watching(sitl.twin.servo_setpoints, sitl=sitl)
        with LinkRobot(path) as robot:
            jogs = jog_servos(robot, op, servos=(0, 1), ranges=True)
    assert [j.servo for j in jogs] == [0, 1]
    for name in NAMES[:2]:
        for pose in ("zero", "plus"):
            assert any(pose_text(name, pose) in t for t in op.said), (name, pose)
    ref = [s for s in op.seen if s[1] in ("zero", "plus")]
    stops = [s for s in op.seen if s[1] in ("min", "max")]
    assert len(ref) >= 10 and len(stops) >= 10  # every key had its line
    for name, pose, us, shown, held in ref:
        assert shown == pytest.approx((us - 1500) / k0, abs=1e-3), (name, pose, us, shown)
        assert held == pytest.approx(shown, abs=ANGLE_TOL_RAD), (name, pose, us, shown, held)
    for name, pose, us, shown, held in stops:  # from the jogged zero (here about 0 rad)
        if abs(held) < 1.5:  # the twin clips its servo command at +-pi/2
            assert held == pytest.approx(shown, abs=ANGLE_TOL_RAD), (name, pose, us, shown, held)
    # PLUS also says how far it is from ZERO
    plus = [t for t in op.said if " plus: sending " in t]
    assert plus and all(" us from ZERO" in t for t in plus)


class Hasty(ScriptedOperator):
    """Presses Enter alone and then says ok at once at the first PLUS, and ok at once at the
    first MIN stop it is asked for (without a jog), then works as the scripted operator."""

    def __init__(self, *args, **kwargs) -> None:  # type: ignore[no-untyped-def]
        super().__init__(*args, **kwargs)
        self.hasty = {"plus": ["", "ok"], "min": ["ok"]}
        self.prompts_before: dict[str, int] = {}

    def key(self, servo: int, name: str, pose: Pose, idle):  # type: ignore[no-untyped-def]
        keys = self.hasty.get(pose.name)
        if keys:
            self.prompts_before[pose.name] = sum("[" in t and "] servo " in t for t in self.said)
            return keys.pop(0)
        return super().key(servo, name, pose, idle)


def test_a_pose_answered_without_a_jog_is_refused_at_once(tmp_path: Path) -> None:
    with sitl_in_thread(miscalibrate=6) as (sitl, path, _):
        op = Hasty(sitl.twin.servo_setpoints, sitl=sitl)
        with LinkRobot(path) as robot:
            jogs = jog_servos(robot, op, servos=(0, 1), ranges=True)
    assert sum(t.startswith("Enter alone moves nothing") for t in op.said) == 1
    refused = [i for i, t in enumerate(op.said) if t.startswith("refused:")]
    assert len(refused) == 2, [op.said[i] for i in refused]
    plus, stop = (op.said[i] for i in refused)
    assert "servo 0 (fl_hip) is still at" in plus and "the leg has not moved" in plus
    assert "PLUS pose is 28.6 deg from ZERO" in plus and "ZERO is kept" in plus
    assert "servo 0 (fl_hip) is still at its ZERO" in stop and "NEGATIVE sense" in stop
    # at once: the next line is the same pose's next key, before any other pose's prompt
    for i, pose in zip(refused, ("plus", "min"), strict=True):
        assert f"fl_hip {pose}: sending " in op.said[i + 1], op.said[i + 1]
    # asked at servo 0's PLUS (after its ZERO), and at its MIN stop (after both servos' ZERO
    # and PLUS, and the range's first prompt)
    assert op.prompts_before == {"plus": 2, "min": 5}
    # nothing lost: the procedure went on to a good fit of both servos
    errors = sitl.servo.errors
    for j in jogs:
        assert j.calibration.direction == errors.direction[j.servo]
        assert j.stops_us is not None
        assert j.calibration.min_rad < -RANGE_MARGIN_RAD < RANGE_MARGIN_RAD < j.calibration.max_rad


def calibrate(port: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    args = build_parser().parse_args(
        ["calibrate", "--port", port, "--robot-id", "0", "--out", str(tmp_path / "c.toml")]
    )
    code = cli.main(args, operator=ScriptedOperator(lambda: np.zeros(8)))
    return code, capsys.readouterr().err


def test_a_port_that_does_not_open_says_nothing_moved(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, err = calibrate("/dev/nonexistent", tmp_path, capsys)
    assert code == cli.EXIT_LINK, err
    assert "could not open the port '/dev/nonexistent'" in err and "no such port" in err
    assert "nothing was armed or moved, nothing written" in err
    assert "disarmed" not in err  # nothing was connected to be disarmed
    dead = tmp_path / "rat"  # what a killed `rat-hil sitl --link` leaves
    dead.symlink_to(tmp_path / "gone")
    code, err = calibrate(str(dead), tmp_path, capsys)
    assert code == cli.EXIT_USAGE and "dead SITL link" in err and "nothing was armed" in err
    # a port that opens, with nothing answering on it
    master, slave = os.openpty()
    try:
        code, err = calibrate(os.ttyname(slave), tmp_path, capsys)
    finally:
        os.close(master)
        os.close(slave)
    assert code == cli.EXIT_LINK and "no session with a firmware" in err, err
    assert "nothing was armed or moved" in err and "disarmed" not in err
    assert not (tmp_path / "c.toml").exists()
