"""The foot calibration on the firmware: upload and verify through calibration.upload (as
deploy and `rat-hil calibrate --only feet` do), refused while armed, the SITL's store, and the
point of it: on a miscalibrated SITL the firmware's contact bits are wrong until the
thresholds are uploaded.

The firmware is the real C core behind the SITL (its pty); the foot readings are the twin's
forces with `--miscalibrate`'s injected offset and gain, and the SITL's port gives the
firmware the contact bits an uncalibrated board makes of them (rat_hil.sim.sitl.FootErrors); the
truth is the twin's own bits (rat_hil/bench/calibration/feet.py, ContactSitl).
"""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

import pytest
from calibration_cases import default_servos, deploy_refuses_then_uploads

from calibration.file import (
    Calibration,
    CalibrationMismatch,
    FeetCalibration,
    load,
)
from calibration.upload import feet_hash, takes_feet, upload, upload_feet, verify
from rat_hil.bench.calibration.feet import ContactSitl, contact_errors
from rat_hil.bench.calibration.in_sitl import feet_in_sitl, upload_ideal_servos
from rat_hil.bench.calibration.operator import sitl_in_thread
from rat_hil.link.errors import FirmwareRefused
from rat_hil.link.messages import FootCalibrationSet
from rat_hil.policy.runtime import OnnxPolicy
from rat_hil.robot.link import LinkRobot
from rat_hil.sim.sitl import FootErrors, SitlProcess

pytestmark = pytest.mark.timeout(300)

NONE_HASH = 0xDE492465  # docs/protocol.md section 8: four NaN
FEET = FeetCalibration(
    threshold=(0.31, 0.28, -0.02, 0.4),
    unloaded=(0.07, 0.05, -0.1, 0.1),
    loaded=(1.1, 0.8, 0.25, 1.2),
)
PLANE = Path(__file__).resolve().parents[1] / "rat_hil/policies/plane.onnx"
#: walking, miscalibrated, no foot calibration: at least this share of the firmware's
#: (cluster, foot) contact bits differ from the twin's truth (seeds with an offset > 0.05 N:
#: that foot reads "down" all through its swing) ...
WRONG_WITHOUT = 0.05
#: ... and with the uploaded thresholds at most this share (a touch-down or lift-off whose
#: force stays between the truth's 0.05 N and the calibrated threshold within a cluster)
WRONG_WITH = 0.02


def with_feet(feet: FeetCalibration | None = FEET) -> Calibration:
    return Calibration(robot_id=0, servos=default_servos(), feet=feet)


def test_none_is_the_default_and_hashes_as_documented(sitl: SitlProcess) -> None:
    with LinkRobot(sitl.path) as robot:
        assert takes_feet(robot)
        got = robot.foot_calibration()
        assert got.foot_calibration_hash == NONE_HASH
        assert all(math.isnan(t) for t in got.threshold)


def test_upload_and_verify_round_trip_and_deploy_checks_it(
    sitl: SitlProcess, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cal = with_feet()
    with LinkRobot(sitl.path) as robot:
        servo_hash = robot.info.calibration_hash
        with pytest.raises(CalibrationMismatch, match="foot thresholds hash to"):
            verify(robot, cal)  # the servo table matches, the feet part does not
        assert upload(robot, cal) == servo_hash  # RAT_INFO's hash stays the servo table's
        got = robot.foot_calibration()
        assert got.foot_calibration_hash == feet_hash(FEET) != NONE_HASH
        assert got.threshold == pytest.approx(FEET.threshold, abs=1e-7)  # float32
    with LinkRobot(sitl.path) as robot:  # kept across sessions
        assert verify(robot, cal) == servo_hash
        with pytest.raises(CalibrationMismatch, match="foot thresholds hash to"):
            verify(robot, with_feet(FeetCalibration(threshold=(0.3, 0.3, 0.3, 0.3))))
        assert verify(robot, with_feet(None)) == servo_hash  # a file without [feet]: unchecked
    # deploy goes through calibration.upload: other thresholds are a mismatch (exit 5) ...
    other = FeetCalibration(threshold=(0.2, 0.2, 0.2, 0.2))
    path = with_feet(other).save(tmp_path / "robot.toml")
    # ... which --upload-calibration uploads before arming
    report = deploy_refuses_then_uploads(capsys, sitl.path, path, "foot thresholds hash to")
    assert report["feet_hash"] == f"{feet_hash(other):08x}" != f"{NONE_HASH:08x}", report
    with LinkRobot(sitl.path) as robot:
        assert robot.foot_calibration().foot_calibration_hash == feet_hash(other)


def test_refused_while_armed_and_invalid_values_change_nothing(sitl: SitlProcess) -> None:
    with LinkRobot(sitl.path) as robot:
        upload_feet(robot, with_feet())
        robot.reset()  # armed
        with pytest.raises(FirmwareRefused, match="DENIED.*only while DISARMED"):
            upload_feet(robot, with_feet(FeetCalibration(threshold=(0.1,) * 4)))
        robot.disarm()
        for bad in ((0.1, 0.1, 1e4, 0.1), (0.1, math.inf, 0.1, 0.1)):
            with pytest.raises(FirmwareRefused, match="INVALID"):
                robot.foot_calibration(FootCalibrationSet(threshold=bad))
        assert robot.foot_calibration().foot_calibration_hash == feet_hash(FEET)


def test_the_sitl_store_keeps_the_foot_table(tmp_path: Path) -> None:
    store = tmp_path / "sitl-calibration.json"
    cal = with_feet()
    with SitlProcess("plane", "--calibration-store", str(store)) as proc:
        with LinkRobot(proc.path) as robot:
            upload(robot, cal)
        proc.wait_event(
            lambda e: (
                e["event"] == "calibration_stored"
                and e.get("foot_hash") == f"{feet_hash(FEET):08x}"
            ),
            5.0,
        )
    data = json.loads(store.read_text())
    assert data["foot_calibration_hash"] == f"{feet_hash(FEET):08x}"
    with SitlProcess("plane", "--calibration-store", str(store)) as proc:  # a power cycle
        robot = LinkRobot(proc.path).connect()
        verify(robot, cal)
        robot.close()
    # an older store (before the foot calibration) loads as none
    del data["feet"], data["foot_calibration_hash"]
    store.write_text(json.dumps(data))
    with (
        SitlProcess("plane", "--calibration-store", str(store)) as proc,
        LinkRobot(proc.path) as robot,
    ):
        assert robot.foot_calibration().foot_calibration_hash == NONE_HASH
        assert robot.info.calibration_hash == f"{cal.firmware_hash():08x}"


def test_without_miscalibration_the_contacts_are_the_twins() -> None:
    """No --miscalibrate: the port's bits are the twin's, and the firmware reports exactly
    them, walking."""
    with sitl_in_thread(ContactSitl, reset_noise=0.02) as (sitl, path, _):
        assert sitl.foot_errors is None
        walk = contact_errors(sitl, path, [100], 48, OnnxPolicy(PLANE))
    assert walk["bits"] == 0.0 and walk["n"] == 49


@pytest.mark.parametrize("seed", [2, 6, 13])
def test_the_uploaded_thresholds_fix_the_miscalibrated_contacts(seed: int) -> None:
    """Seeds with a foot offset above the twin's 0.05 N threshold (an uncalibrated board's
    "always down" foot): walking (the plane policy, servos ideally calibrated), the
    firmware's cluster contact bits disagree with the twin's truth on at least WRONG_WITHOUT
    of the bits; after `rat-hil calibrate --only feet` (scripted operator, uploads) on at
    most WRONG_WITH, in the same episode."""
    assert max(FootErrors.draw(seed).offset_n) > 0.05
    policy = OnnxPolicy(PLANE)
    with (
        tempfile.TemporaryDirectory() as tmp,
        sitl_in_thread(ContactSitl, miscalibrate=seed, reset_noise=0.02) as (sitl, path, _),
    ):
        upload_ideal_servos(path, seed)
        without = contact_errors(sitl, path, [100], 60, policy)
        feet_in_sitl(sitl, path, f"{tmp}/cal.toml")
        with LinkRobot(path) as robot:  # the step uploaded what it wrote
            assert robot.foot_calibration().foot_calibration_hash == feet_hash(
                load(f"{tmp}/cal.toml").feet
            )
        with_cal = contact_errors(sitl, path, [100], 60, policy)
    print(f"seed {seed}: wrong bits without {without['bits']:.3f}, with {with_cal['bits']:.3f}")
    assert without["bits"] >= WRONG_WITHOUT, without
    assert with_cal["bits"] <= WRONG_WITH, with_cal
