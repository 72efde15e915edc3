"""A calibration file's servo table onto the SITL's firmware, and deploy's check of it.

The firmware is the real C core behind the SITL's pty; nothing is simulated on the host side.
Uploads are refused while armed (by the firmware); deploy refuses a mismatching, foreign,
corrupt or missing calibration before anything arms, with the exit codes of docs/deploy.md
(2 bad input file, 5 mismatch).
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from calibration_cases import default_servos, deploy
from waits import events_before_mark

from calibration.file import Calibration, CalibrationMismatch, ImuCalibration, ServoCalibration
from calibration.upload import imu_hash, upload, verify
from rat_hil.link.errors import FirmwareRefused
from rat_hil.protocol import DEFAULT_SERVO_CALIBRATION, foot_calibration_hash
from rat_hil.robot.link import LinkRobot
from rat_hil.sim.sitl import SitlProcess

pytestmark = pytest.mark.timeout(120)

DEFAULT_HASH = "909f65bd"  # docs/protocol.md section 8


def skewed(robot_id: int = 0, shift_us: float = 0.0) -> Calibration:
    servos = tuple(
        ServoCalibration(
            neutral_us=1450.0 + 10 * k + shift_us,
            direction=-1 if k % 2 else 1,
            us_per_rad=480.0 + k,
            min_rad=-1.5,
            max_rad=1.5,
            min_us=600,
            max_us=2400,
        )
        for k in range(8)
    )
    return Calibration(robot_id=robot_id, servos=servos)


def default_calibration() -> Calibration:
    return Calibration(robot_id=0, servos=default_servos())


def armed_events(events: list[dict]) -> list[dict]:
    return [e for e in events if e["event"] == "state" and e["state"] == "ARMED"]


def test_upload_sets_the_table_and_its_hash_and_it_stays(sitl: SitlProcess) -> None:
    cal = skewed()
    with LinkRobot(sitl.path) as robot:
        assert robot.info.calibration_hash == DEFAULT_HASH
        with pytest.raises(CalibrationMismatch, match=f"firmware.*holds {DEFAULT_HASH}"):
            verify(robot, cal)
        digest = upload(robot, cal)
        assert digest == f"{cal.firmware_hash():08x}" == robot.info.calibration_hash
        assert robot.calibration == cal.firmware_table()
    with LinkRobot(sitl.path) as robot:  # the firmware keeps it across sessions
        assert verify(robot, cal) == digest
        assert robot.calibration == cal.firmware_table()


def test_upload_is_refused_while_armed_and_changes_nothing(sitl: SitlProcess) -> None:
    with LinkRobot(sitl.path) as robot:
        robot.reset()  # armed
        with pytest.raises(FirmwareRefused, match="DENIED.*only while DISARMED"):
            upload(robot, skewed())
        assert robot.read_calibration() == default_calibration().firmware_table()
        assert robot.info.calibration_hash == DEFAULT_HASH


def test_another_robots_file_is_refused_before_anything_is_sent(sitl: SitlProcess) -> None:
    with LinkRobot(sitl.path) as robot:
        for action in (upload, verify):
            with pytest.raises(
                CalibrationMismatch, match="belongs to robot 00000005.*is robot 00000000"
            ):
                action(robot, skewed(robot_id=5))
        assert robot.read_calibration() == default_calibration().firmware_table()


# ---- deploy ---------------------------------------------------------------------------------
def test_deploy_refuses_a_mismatch_before_arming_then_uploads_on_request(
    sitl: SitlProcess, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = skewed().save(tmp_path / "robot.toml")
    seen = len(sitl.events)
    rc, report = deploy(capsys, "--port", sitl.path, "--calibration", str(path))
    assert rc == 5 and report["termination"] == "calibration mismatch", report
    assert str(path) in report["message"] and "--upload-calibration" in report["message"]
    assert not report["armed"]
    rc, report = deploy(
        capsys, "--port", sitl.path, "--calibration", str(path), "--dry-run", "--upload-calibration"
    )
    assert rc == 5, report  # a dry run never uploads
    # the refusal and the dry run armed nothing (all the SITL did before a marker session)
    assert not armed_events(events_before_mark(sitl, seen))
    want = f"{skewed().firmware_hash():08x}"
    rc, report = deploy(
        capsys,
        "--port",
        sitl.path,
        "--calibration",
        str(path),
        "--upload-calibration",
        "--lockstep",
        "--clusters",
        "3",
    )
    assert rc == 0, report
    # the file has no [imu] or [feet]: the firmware reports its defaults for those
    imu = f"{imu_hash(ImuCalibration()):08x}"
    feet = f"{foot_calibration_hash([float('nan')] * 4):08x}"
    assert report["calibration"] == {
        "file": str(path),
        "hash": want,
        "uploaded": True,
        "servo_hash": want,
        "imu_hash": imu,
        "feet_hash": feet,
    }
    assert report["robot"]["calibration_hash"] == want
    rc, report = deploy(capsys, "--port", sitl.path, "--calibration", str(path), "--dry-run")
    assert rc == 0 and report["calibration"]["uploaded"] is False, report
    assert report["calibration"]["servo_hash"] == want, report


def test_deploy_finds_the_robots_own_file_by_robot_id(
    sitl: SitlProcess,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv("RAT_HIL_DATA_DIR", str(tmp_path / "data"))
    rc, report = deploy(capsys, "--port", sitl.path, "--calibration", "auto", "--dry-run")
    assert rc == 2 and report["termination"] == "bad calibration", report
    assert "no calibration for robot 00000000" in report["message"]
    assert "rat-hil calibrate" in report["message"]
    path = default_calibration().save()  # the SITL is robot 00000000
    assert path.is_relative_to(tmp_path / "data" / "robots" / "00000000")
    rc, report = deploy(capsys, "--port", sitl.path, "--calibration", "auto", "--dry-run")
    assert rc == 0 and report["calibration"]["hash"] == DEFAULT_HASH, report
    assert report["calibration"]["file"] == str(path)


def test_deploy_refuses_a_corrupt_file_before_opening_the_port(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = skewed().save(tmp_path / "robot.toml")
    path.write_text(path.read_text().replace("neutral_us = 1450.0", "neutral_us = 1451.0"))
    rc, report = deploy(
        capsys, "--port", str(tmp_path / "ttyUSB_missing"), "--calibration", str(path)
    )
    assert rc == 2 and report["termination"] == "bad calibration", report  # not 3: no port
    assert "edited after it was written" in report["message"]
    rc, report = deploy(capsys, "--port", str(tmp_path / "ttyUSB_missing"), "--upload-calibration")
    assert rc == 2 and "--upload-calibration needs --calibration" in report["message"]


def test_deploy_refuses_another_robots_file(
    sitl: SitlProcess, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = default_calibration()
    path = Calibration(robot_id=0x77, servos=path.servos).save(tmp_path / "other.toml")
    rc, report = deploy(
        capsys, "--port", sitl.path, "--calibration", str(path), "--upload-calibration", "--dry-run"
    )
    assert rc == 5 and "belongs to robot 00000077" in report["message"], report


def test_action_limits_of_a_table() -> None:
    from calibration.limits import action_limits

    assert action_limits([DEFAULT_SERVO_CALIBRATION] * 8) == ((-1.0,) * 8, (1.0,) * 8)
    row = (1000.0, 400.0, -1.2, 0.5, 700, 1200, -1)  # a reversed servo, narrow pulses
    (lo,), (hi,) = action_limits([row])
    # reversed: the pulse 1200 us is the angle (1200 - 1000) / -400 = -0.5 rad (the low end),
    # 700 us is +0.75 rad, beyond the angle limit 0.5 rad (the high end)
    assert lo == pytest.approx(-0.5 / (np.pi / 2), abs=1e-6)
    assert hi == pytest.approx(0.5 / (np.pi / 2), abs=1e-6)


def test_deploy_clamps_to_the_calibrations_range(
    sitl: SitlProcess, capsys: pytest.CaptureFixture[str]
) -> None:
    narrow = default_calibration()
    first = dataclasses.replace(narrow.servos[0], max_rad=0.3)  # servo 0: at most 0.3 rad
    narrow = dataclasses.replace(narrow, servos=(first, *narrow.servos[1:]))
    with LinkRobot(sitl.path) as robot:
        upload(robot, narrow)
    rc, report = deploy(capsys, "--port", sitl.path, "--lockstep", "--clusters", "30")
    assert rc == 0, report
    high = report["servo_limits"]["high"]
    assert high[0] == pytest.approx(0.3 / (np.pi / 2), abs=1e-6) and high[1:] == [1.0] * 7
    assert report["servo_limits"]["low"] == [-1.0] * 8
    assert report["safety"]["clamped"] > 0  # the trot swings servo 0 further
    # a range that excludes the neutral pose: refused before arming
    off = dataclasses.replace(narrow.servos[0], min_rad=0.1, max_rad=0.3)
    with LinkRobot(sitl.path) as robot:
        upload(robot, dataclasses.replace(narrow, servos=(off, *narrow.servos[1:])))
    rc, report = deploy(capsys, "--port", sitl.path, "--dry-run")
    assert rc == 5 and "lets servo 0 move only in" in report["message"], report


def test_the_sitl_keeps_an_uploaded_calibration_across_restarts(tmp_path: Path) -> None:
    store = tmp_path / "sitl-calibration.json"
    cal = skewed()
    with SitlProcess("plane", "--calibration-store", str(store)) as proc:
        with LinkRobot(proc.path) as robot:
            assert robot.info.calibration_hash == DEFAULT_HASH and not store.exists()
            upload(robot, cal)
        proc.wait_event(lambda e: e["event"] == "calibration_stored", 5.0)
    with SitlProcess("plane", "--calibration-store", str(store)) as proc:  # a power cycle
        robot = LinkRobot(proc.path).connect()
        assert verify(robot, cal) == f"{cal.firmware_hash():08x}"
        robot.close()
    store.write_text("{not json")
    run = subprocess.run(
        [sys.executable, "-m", "rat_hil.cli.main", "sitl", "--calibration-store", str(store)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 2 and "not a SITL calibration store" in run.stderr, run.stderr
    assert "Traceback" not in run.stderr
