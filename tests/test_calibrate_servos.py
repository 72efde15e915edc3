"""`rat-hil calibrate --only servos` on a deliberately miscalibrated SITL.

The SITL's servos get known random errors (`--miscalibrate SEED`: zero +-0.3 rad, direction
flips, scale +-10 %); a scripted operator (rat_hil/bench/calibration/operator.py) that looks at the
twin's servos jogs each to the two reference poses and, lifted, to its stops. The recovered
calibration must match the injected errors (zero to 5 mrad, direction always, scale to 1 %,
range to RANGE_TOL_RAD of the twin's stops less the margin), and once uploaded the twin's
servos must follow the policy's angles. Nothing moves before the operator confirms; a decline
or abort writes nothing, and the robot's table is what it was.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from calibration.file import load
from calibration.servos import RANGE_MARGIN_RAD, fit_servo
from rat_hil.bench.calibration.in_sitl import joint_stops, range_truth
from rat_hil.bench.calibration.operator import ScriptedOperator, sitl_in_thread
from rat_hil.cli import calibrate as cli
from rat_hil.cli.main import build_parser
from rat_hil.protocol import DEFAULT_SERVO_CALIBRATION
from rat_hil.robot.link import LinkRobot
from rat_hil.sim.sitl import FootErrors, ImuErrors, ServoErrors, SitlProcess

pytestmark = pytest.mark.timeout(300)

ZERO_TOL_RAD = 0.005  # issue 11's goal is 0.02
SCALE_TOL = 0.01
FOLLOW_TOL_RAD = 0.02  # |servo angle - a pi/2| after calibration, over a = -0.9..0.9
#: the range's ends against the twin's stops less the margin: a fine step of the STOP jog
#: (<= 1.6 us, 3 mrad), the scale's error over 1.5 rad (6 mrad), a stop's give (3 mrad)
RANGE_TOL_RAD = 0.015


def calibrate(path: str, out: Path, op: ScriptedOperator, *extra: str) -> int:
    args = build_parser().parse_args(
        ["calibrate", "--port", path, "--robot-id", "0", "--out", str(out), *extra]
    )
    return cli.main(args, operator=op)


def zero_error_rad(errors: ServoErrors, k: int, neutral_us: float) -> float:
    """The angle servo k turns to when commanded to 0 with this neutral pulse."""
    k0, centre = DEFAULT_SERVO_CALIBRATION[1], DEFAULT_SERVO_CALIBRATION[0]
    return errors.direction[k] * errors.scale[k] * (neutral_us - centre) / k0 + errors.zero_rad[k]


def servo_angles_for(robot: LinkRobot, sitl: object, action: np.ndarray) -> np.ndarray:
    for _ in range(3):  # the firmware's change limit and the servo's slew: 3 clusters
        robot.step(action)
    return sitl.twin.servo_setpoints()  # type: ignore[attr-defined]


@pytest.mark.parametrize("seed", [1, pytest.param(2, marks=pytest.mark.extended)])
def test_servo_calibration_recovers_the_injected_errors(seed: int, tmp_path: Path) -> None:
    errors = ServoErrors.draw(seed)
    out = tmp_path / "cal.toml"
    with sitl_in_thread(miscalibrate=seed) as (sitl, path, events):
        probe = np.array([-0.9, 0.9, 0.5, -0.5, 0.0, 0.7, -0.7, 0.3])
        with LinkRobot(path) as robot:  # before: the servos do not do what they are told
            robot.reset()
            before = servo_angles_for(robot, sitl, probe) - probe * np.pi / 2
        assert np.abs(before).max() > 0.2
        op = ScriptedOperator(sitl.twin.servo_setpoints, sitl=sitl)
        assert calibrate(path, out, op, "--json") == cli.EXIT_OK
        assert len(op.questions) == 2  # arm, then write
        # the STOP poses, back on its feet, and standing for the tilt check
        assert op.placed == ["lifted", "standing", "standing"]
        cal = load(out, robot_id=0)
        ideal = errors.ideal_calibration()
        want = range_truth(seed, cal, joint_stops(sitl.twin))
        for k, s in enumerate(cal.servos):
            assert s.direction == errors.direction[k], k
            assert abs(zero_error_rad(errors, k, s.neutral_us)) <= ZERO_TOL_RAD, k
            assert s.us_per_rad == pytest.approx(ideal[k]["us_per_rad"], rel=SCALE_TOL), k
            # the default twin's stops are the servo's travel ends: about +-(pi/2 - margin)
            assert abs(s.min_rad - want[k][0]) <= RANGE_TOL_RAD, (k, s.min_rad, want[k])
            assert abs(s.max_rad - want[k][1]) <= RANGE_TOL_RAD, (k, s.max_rad, want[k])
        with LinkRobot(path) as robot:  # uploaded: the firmware holds the file's table
            assert robot.info.calibration_hash == f"{cal.firmware_hash():08x}"
            robot.reset()
            after = servo_angles_for(robot, sitl, probe) - probe * np.pi / 2
        assert np.abs(after).max() <= FOLLOW_TOL_RAD, after
    print(
        f"seed {seed}: {op.presses} key presses; |angle - commanded| before "
        f"{np.abs(before).max():.3f} rad, after {np.abs(after).max():.4f} rad"
    )


def test_nothing_moves_before_the_operator_confirms(tmp_path: Path) -> None:
    out = tmp_path / "cal.toml"
    with sitl_in_thread(miscalibrate=3) as (sitl, path, events):
        op = ScriptedOperator(sitl.twin.servo_setpoints, answers=[False])
        assert calibrate(path, out, op) == cli.EXIT_ABORTED
        assert op.presses == 0 and not out.exists()
        assert not [e for e in events if e["event"] == "state" and e["state"] == "ARMED"]
        assert sitl.episodes == 0  # never armed: the twin's servos got no pulse
        # declined at the end: jogged, but nothing uploaded or written, and the table the STOP
        # poses were jogged through is gone again
        op = ScriptedOperator(sitl.twin.servo_setpoints, answers=[True, False], sitl=sitl)
        assert calibrate(path, out, op) == cli.EXIT_ABORTED
        assert op.presses > 0 and not out.exists()
        assert op.placed == ["lifted", "standing", "standing"]
        with LinkRobot(path) as robot:
            assert robot.read_calibration() == (DEFAULT_SERVO_CALIBRATION,) * 8


def test_abort_disarms_and_writes_nothing(tmp_path: Path) -> None:
    class Aborting(ScriptedOperator):
        def key(self, servo, name, pose, idle):  # type: ignore[no-untyped-def]
            return "abort" if servo == 2 else super().key(servo, name, pose, idle)

    class AbortingAtAStop(ScriptedOperator):
        def key(self, servo, name, pose, idle):  # type: ignore[no-untyped-def]
            return "abort" if servo == 3 and pose.stop else super().key(servo, name, pose, idle)

    out = tmp_path / "cal.toml"
    with sitl_in_thread(miscalibrate=4) as (sitl, path, events):
        op = Aborting(sitl.twin.servo_setpoints)
        assert calibrate(path, out, op) == cli.EXIT_ABORTED
        assert not out.exists()
        states = [e["state"] for e in events if e["event"] == "state"]
        assert states[-1] == "DISARMED" and "ARMED" in states
        # aborted in the STOP poses, after the jog table went in: the robot's table is back
        op = AbortingAtAStop(sitl.twin.servo_setpoints, sitl=sitl)
        assert calibrate(path, out, op) == cli.EXIT_ABORTED
        assert not out.exists() and op.placed == ["lifted"]
        states = [e["state"] for e in events if e["event"] == "state"]
        assert states[-1] == "DISARMED"
        with LinkRobot(path) as robot:
            assert robot.read_calibration() == (DEFAULT_SERVO_CALIBRATION,) * 8


def test_wrong_robot_id_is_refused_before_anything_moves(tmp_path: Path) -> None:
    with sitl_in_thread() as (sitl, path, events):
        op = ScriptedOperator(sitl.twin.servo_setpoints)
        args = build_parser().parse_args(
            ["calibrate", "--port", path, "--robot-id", "2a", "--out", str(tmp_path / "c.toml")]
        )
        assert cli.main(args, operator=op) == cli.EXIT_USAGE
        assert not op.questions and sitl.episodes == 0


def test_fit_from_two_pulses() -> None:
    c = fit_servo(1400, 1150)  # the pulse fell by 250 us over 0.5 rad: reversed, 500 us/rad
    assert (c.neutral_us, c.direction, c.us_per_rad) == (1400.0, -1, 500.0)
    assert (c.min_us, c.max_us) == (614, 2186)  # +-pi/2 around the neutral
    # stops at 1900 us (-1.0 rad: reversed) and 1000 us (+0.8 rad): the margin inside them
    c = fit_servo(1400, 1150, stops_us=(1900, 1000))
    assert c.min_rad == pytest.approx(-1.0 + RANGE_MARGIN_RAD, abs=1e-6)
    assert c.max_rad == pytest.approx(0.8 - RANGE_MARGIN_RAD, abs=1e-6)
    assert (c.min_us, c.max_us) == (1025, 1875)  # the pulses of those angles, rounded inwards
    c = fit_servo(1400, 1150, stops_us=(300, 2700))  # beyond +-pi/2: the policy's range
    assert (c.min_rad, c.max_rad) == (-float(np.float32(np.pi / 2)), float(np.float32(np.pi / 2)))
    with pytest.raises(Exception, match="leave no range"):
        fit_servo(1400, 1150, stops_us=(1400, 1000))  # a "stop" at the zero


def calibrate_process(
    port: str, robot_id: str, out: Path, keys: str, timeout_s: float
) -> subprocess.CompletedProcess:
    """`rat-hil calibrate` in a process of its own, the terminal operator typing `keys`."""
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "rat_hil.cli.main",
            "calibrate",
            "--port",
            port,
            "--robot-id",
            robot_id,
            "--out",
            str(out),
        ],
        input=keys,
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )


def test_cli_terminal_declined_on_stdin_moves_nothing(tmp_path: Path) -> None:
    """The real terminal path: `rat-hil calibrate` reading 'n' from stdin."""
    with SitlProcess(
        "plane", "--miscalibrate", "5", "--miscalibration-file", str(tmp_path / "errors.json")
    ) as proc:
        injected = json.loads((tmp_path / "errors.json").read_text())
        assert injected == {
            **ServoErrors.draw(5).as_dict(),
            "imu": ImuErrors.draw(5).as_dict(),
            "feet": FootErrors.draw(5).as_dict(),
        }
        assert 0 < injected["imu"]["tilt_deg"] <= 5.0
        assert len(injected["servos"]) == 8 and "ideal" in injected["servos"][0]
        run = calibrate_process(proc.path, "00000000", tmp_path / "c.toml", "n\n", 60)
        assert run.returncode == cli.EXIT_ABORTED, run.stderr
        assert "ARMED" in run.stderr and "nothing was armed" in run.stderr
        assert not (tmp_path / "c.toml").exists()
        assert not [e for e in proc.events if e["event"] == "state" and e["state"] == "ARMED"]


def test_cli_terminal_jogs_from_stdin_and_declines_to_write(tmp_path: Path) -> None:
    """The terminal operator end to end: arm, keys for every servo, the lifted robot's stops,
    then 'n' at the end."""
    per_servo = ["ok", *["++"] * 10, "-", "ok"]  # ZERO where it is; PLUS 199 us further
    # the STOP poses: 10 coarse steps each way (275 us in the STOP jog's table: +-0.69 rad)
    stops = [*["--"] * 10, "ok", *["++"] * 10, "ok"]
    # Enter at "lifted", at "standing" after the stops and at the tilt check's "standing"
    keys = "\n".join(["y", *per_servo * 8, "", *stops * 8, "", "", "n"]) + "\n"
    out = tmp_path / "c.toml"
    with SitlProcess("plane") as proc:
        run = calibrate_process(proc.path, "0", out, keys, 120)
        states = [e["state"] for e in proc.events if e["event"] == "state"]
    assert run.returncode == cli.EXIT_ABORTED, run.stderr
    assert "nothing was uploaded or written" in run.stderr and not out.exists()
    # the table it showed: 199 us over 0.5 rad, from the default table's 1500 us neutral
    assert run.stderr.count("neutral   1500 us  direction +1   398.0 us/rad") == 8, run.stderr
    assert "[lifted]" in run.stderr and run.stderr.count("min stop: 1225 us") == 8, run.stderr
    assert "ARMED" in states and states[-1] == "DISARMED"  # it moved only after the "y"


def test_a_narrow_current_table_is_reported_and_the_jog_gives_up(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The jog moves through the robot's current table: a pose beyond its limits cannot be
    reached; the operator is told why, and after MAX_KEYS_PER_POSE nothing is written."""
    import calibration.servos as servos

    monkeypatch.setattr(servos, "MAX_KEYS_PER_POSE", 100)
    narrow = (1500.0, DEFAULT_SERVO_CALIBRATION[1], -0.05, 0.05, 700, 2300, 1)
    out = tmp_path / "c.toml"
    with sitl_in_thread() as (sitl, path, events):
        with LinkRobot(path) as robot:
            robot.set_calibration(0, narrow)
        op = ScriptedOperator(sitl.twin.servo_setpoints)
        assert calibrate(path, out, op) == cli.EXIT_ABORTED
    assert any("at a limit of the robot's current calibration" in t for t in op.said)
    assert not out.exists() and op.presses > 100
