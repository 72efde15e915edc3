"""The servo step's safe range (its STOP poses) on a miscalibrated SITL whose legs have stops
inside the servos' travel, and that range honoured by the firmware and by deploy's filter.

The default twin has no joint stop inside a servo's travel (hips +-1.75 rad, reels +-1.92,
the travel +-pi/2), so here two hips get stops of their own (the joint's range, as stiff as
the twin's contacts: solref 0.005 s, so a stall presses 3 mrad into them rather than the
default limit's 50). The scripted operator watches the joint's angle, as a human the leg.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest
from test_calibrate_servos import RANGE_TOL_RAD, calibrate

from calibration.file import load
from calibration.limits import action_limits
from calibration.servos import RANGE_MARGIN_RAD
from rat_hil.bench.calibration.in_sitl import joint_stops, range_truth
from rat_hil.bench.calibration.operator import ScriptedOperator, sitl_in_thread
from rat_hil.cli import calibrate as cli
from rat_hil.deploy.safety import SafetyConfig, SafetyFilter
from rat_hil.robot.link import LinkRobot
from rat_hil.sim.sitl import Fixture

pytestmark = pytest.mark.timeout(300)

#: joint -> its stops (rad, the joint's own angle): inside the +-pi/2 travel on one side or both
STOPS = {"fl_hip": (-0.8, 1.0), "rr_hip": (-1.2, 0.6)}
STIFF_STOP = (0.005, 1.0)  # solref of the twin's contacts (mujoco_twin CONTACT_SOLREF)
#: a commanded angle held at the range: the servo's set point within this of max_rad/min_rad
#: (the calibration's zero and scale errors at the range's end: FOLLOW_TOL_RAD's 0.02)
HELD_TOL_RAD = 0.02


def with_stops(twin: object) -> None:
    m = twin.model  # type: ignore[attr-defined]
    for name, rng in STOPS.items():
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        m.jnt_range[j] = rng
        m.jnt_solref[j] = STIFF_STOP


@pytest.mark.parametrize("seed", [3, pytest.param(6, marks=pytest.mark.extended)])
def test_stops_inside_the_travel_are_found_and_honoured(seed: int, tmp_path: Path) -> None:
    out = tmp_path / "cal.toml"
    with sitl_in_thread(miscalibrate=seed) as (sitl, path, events):
        with_stops(sitl.twin)
        op = ScriptedOperator(sitl.twin.servo_setpoints, sitl=sitl)
        assert calibrate(path, out, op) == cli.EXIT_OK
        cal = load(out, robot_id=0)
        stops = joint_stops(sitl.twin)
        want = range_truth(seed, cal, stops)
        for k, s in enumerate(cal.servos):
            assert abs(s.min_rad - want[k][0]) <= RANGE_TOL_RAD, (k, s.min_rad, want[k])
            assert abs(s.max_rad - want[k][1]) <= RANGE_TOL_RAD, (k, s.max_rad, want[k])
        for k in (0, 6):  # the narrowed hips: their range is the stops' less the margin
            lo, hi = STOPS["fl_hip" if k == 0 else "rr_hip"]
            assert cal.servos[k].max_rad < hi - RANGE_MARGIN_RAD / 2, cal.servos[k]
            assert cal.servos[k].min_rad > lo + RANGE_MARGIN_RAD / 2, cal.servos[k]

        # the firmware holds a command beyond the range at its end: the robot lifted (the
        # test stand), every servo commanded to +1 and then -1
        with LinkRobot(path) as robot:
            assert robot.info.calibration_hash == f"{cal.firmware_hash():08x}"
            table = robot.calibration
            robot.reset()
            sitl.hold(Fixture())
            for sense in (1.0, -1.0):
                for _ in range(6):  # the firmware's change limit and the servo's slew
                    robot.step(np.full(8, sense))
                held = sitl.twin.servo_setpoints()
                joint = sitl.twin.servo_positions()
                end = np.array([s.max_rad if sense > 0 else s.min_rad for s in cal.servos])
                assert np.abs(held - end).max() <= HELD_TOL_RAD, (sense, held, end)
                for k in (0, 6):  # the narrowed hips stay off their stops by the margin
                    stop = stops[k][1] if sense > 0 else stops[k][0]
                    assert abs(stop - joint[k]) >= RANGE_MARGIN_RAD / 2, (k, joint[k], stop)
            robot.disarm()

    # deploy's safety filter (rat_hil/deploy/session.py: action_limits of the firmware's table)
    # clamps the policy's action to the same range before the firmware sees it (to within
    # a microsecond's angle, 0.002 normalised: the pulse limits are rounded inwards)
    low, high = action_limits(table)
    filt = SafetyFilter(SafetyConfig(low=low, high=high, max_delta_per_tick=10.0))
    for sense in (1.0, -1.0):
        got = filt(np.full(8, sense), np.zeros(8)).action
        end = np.array([s.max_rad if sense > 0 else s.min_rad for s in cal.servos]) / (np.pi / 2)
        np.testing.assert_allclose(got, end, atol=0.002)
    assert high[0] < (STOPS["fl_hip"][1] - RANGE_MARGIN_RAD / 2) / (np.pi / 2)
    assert low[6] > (STOPS["rr_hip"][0] + RANGE_MARGIN_RAD / 2) / (np.pi / 2)
