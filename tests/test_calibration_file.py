"""Per-robot calibration files (calibration.file): round trip, hash, and every refusal.

A file that cannot be used must be refused with a CalibrationError that names the file, the
problem and the fix: corrupt (not TOML, edited after writing), foreign (another robot's),
outdated or newer schema, values the firmware would not take.
"""

from __future__ import annotations

import math
import tomllib
from datetime import UTC, datetime
from pathlib import Path

import pytest

from calibration import file as calfile
from calibration.file import (
    SCHEMA,
    Calibration,
    CalibrationError,
    FeetCalibration,
    ImuCalibration,
    ServoCalibration,
)
from rat_hil.protocol import DEFAULT_SERVO_CALIBRATION, calibration_hash


def sample(robot_id: int = 0x2A) -> Calibration:
    servos = tuple(
        ServoCalibration(
            neutral_us=1480.5 + 3 * k,
            direction=-1 if k % 3 == 0 else 1,
            us_per_rad=500.25 - k,
            min_rad=-1.2,
            max_rad=1.3,
            min_us=650,
            max_us=2350,
        )
        for k in range(8)
    )
    imu = ImuCalibration(
        gyro_bias=(0.01, -0.02, 0.003),
        accel_offset=(0.1, -0.2, 0.05),
        accel_scale=(1.01, 0.99, 1.0),
        mounting=(math.cos(0.02), math.sin(0.02), 0.0, 0.0),
    )
    return Calibration(
        robot_id=robot_id,
        servos=servos,
        imu=imu,
        feet=FeetCalibration(threshold=(0.8, 0.9, 1.0, 1.1)),
        date=datetime(2026, 12, 16, 9, 0, tzinfo=UTC),
    )


@pytest.fixture(autouse=True)
def data_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("RAT_HIL_DATA_DIR", str(tmp_path / "data"))
    return tmp_path / "data"


def test_round_trip_in_the_data_dir(data_dir: Path) -> None:
    cal = sample()
    path = cal.save()
    assert path == data_dir / "robots" / "0000002a" / "calibration.toml"
    back = calfile.load_for_robot(0x2A)
    assert back == cal
    assert back.content_hash() == cal.content_hash()
    raw = tomllib.loads(path.read_text())
    assert raw["schema"] == SCHEMA and raw["robot_id"] == "0000002a"
    assert raw["hash"] == cal.content_hash() and raw["tool_version"].startswith("rat-hil ")
    assert len(raw["servo"]) == 8 and raw["servo"][3]["index"] == 3
    # the firmware's hash of the servo part, as RAT_INFO would report it
    assert cal.firmware_hash() == calibration_hash(s.firmware_row() for s in cal.servos)
    assert cal.to_toml() == path.read_text()  # deterministic


def test_default_servos_hash_as_the_firmwares_default_table() -> None:
    row = ServoCalibration.from_firmware_row(DEFAULT_SERVO_CALIBRATION)
    cal = Calibration(robot_id=0, servos=(row,) * 8)
    assert f"{cal.firmware_hash():08x}" == "909f65bd"  # docs/protocol.md section 8


def test_only_some_parts_round_trip(tmp_path: Path) -> None:
    cal = Calibration(robot_id=1, servos=sample().servos)
    back = calfile.load(cal.save(tmp_path / "c.toml"))
    assert back.imu is None and back.feet is None and back.servos == cal.servos
    with pytest.raises(CalibrationError, match="no servo calibration.*--only servos"):
        Calibration(robot_id=1, imu=ImuCalibration()).firmware_table()


def refusal(path: Path, robot_id: int | None = None) -> str:
    with pytest.raises(CalibrationError) as err:
        calfile.load(path, robot_id)
    text = str(err.value)
    assert str(path) in text and err.value.fix in text  # names the file and the fix
    return text


def test_missing_file_is_refused_with_the_command_to_run(data_dir: Path) -> None:
    with pytest.raises(
        CalibrationError,
        match=r"no calibration for robot 00000007.*"
        r"rat-hil calibrate.*--calibration PATH",
    ):
        calfile.load_for_robot(7)
    assert "does not exist" in refusal(data_dir / "nothing.toml")


def test_corrupt_file_is_refused(tmp_path: Path) -> None:
    path = sample().save(tmp_path / "c.toml")
    text = path.read_text()
    path.write_text(text[: len(text) // 2] + "\n[[servo\n")  # truncated, broken table header
    assert "corrupt: not valid TOML" in refusal(path)
    path.write_text(text.replace("neutral_us = 1483.5", "neutral_us = 1490.0"))  # a hand edit
    assert text != path.read_text()
    assert "edited after it was written" in refusal(path)
    path.write_text(text.replace('hash = "sha256:', 'hash = "sha256:0'))
    assert "does not match its hash" in refusal(path)
    path.write_bytes(b"\xff\xfe\x00garbage")
    assert "cannot be read" in refusal(path) or "corrupt" in refusal(path)


def test_foreign_robot_is_refused(tmp_path: Path) -> None:
    path = sample(robot_id=0x2A).save(tmp_path / "c.toml")
    text = refusal(path, robot_id=0x2B)
    assert "belongs to robot 0000002a, not to robot 0000002b" in text
    assert calfile.load(path, robot_id=0x2A).robot_id == 0x2A


def rewrite(path: Path, **changes: object) -> None:
    """Change top-level values and re-hash: a well-formed file of another kind."""
    import tomli_w

    data = tomllib.loads(path.read_text())
    data.update(changes)
    data["hash"] = calfile.content_hash(data)
    path.write_text(tomli_w.dumps(data))


def test_outdated_and_newer_schema_are_refused(tmp_path: Path) -> None:
    path = sample().save(tmp_path / "c.toml")
    rewrite(path, schema=SCHEMA - 1)
    text = refusal(path)
    assert f"outdated schema {SCHEMA - 1}" in text and "rat-hil calibrate" in text
    rewrite(path, schema=SCHEMA + 1)
    assert "upgrade rat-hil" in refusal(path)
    path.write_text('robot_id = "00000000"\n')
    assert "no schema number" in refusal(path)


@pytest.mark.parametrize(
    ("servo", "field", "value", "words"),
    [
        (2, "direction", 0, "not a calibration the firmware takes"),
        (0, "us_per_rad", -3.0, "not a calibration the firmware takes"),
        (5, "min_us", 300, "not a calibration the firmware takes"),
        (1, "neutral_us", 2400.0, "not a calibration the firmware takes"),
        (4, "max_us", "wide", "is not an integer"),
        (7, "index", 6, "servo order"),
    ],
)
def test_values_the_firmware_would_not_take_are_refused(
    tmp_path: Path, servo: int, field: str, value: object, words: str
) -> None:
    path = sample().save(tmp_path / "c.toml")
    servos = tomllib.loads(path.read_text())["servo"]
    servos[servo][field] = value
    rewrite(path, servo=servos)
    text = refusal(path)
    assert "invalid content" in text and words in text and f"servo[{servo}]" in text


def test_imu_and_feet_values_are_checked(tmp_path: Path) -> None:
    path = sample().save(tmp_path / "c.toml")
    rewrite(path, imu={**tomllib.loads(path.read_text())["imu"], "mounting": [1.0, 0.1, 0, 0]})
    assert "not a unit quaternion" in refusal(path)
    rewrite(
        path,
        imu={
            **tomllib.loads(path.read_text())["imu"],
            "mounting": [1.0, 0, 0, 0],
            "accel_scale": [1.0, 0.0, 1.0],
        },
    )
    assert "accel_scale" in refusal(path)
    path = sample().save(tmp_path / "c.toml")
    rewrite(path, feet={"threshold": [1.0, 1.0, 1.0]})
    assert "list of 4 numbers" in refusal(path)
    rewrite(
        path, feet={"threshold": [-0.1, 0.2, 0.2, 0.2], "unloaded": [0.0] * 4, "loaded": [0.5] * 4}
    )
    assert "must lie between unloaded" in refusal(path)
    rewrite(path, feet={"threshold": [0.2] * 4, "unloaded": [0.0] * 4})
    assert "come together" in refusal(path)
    rewrite(
        path,
        feet={
            "threshold": [-0.1, 0.2, 0.2, 0.2],
            "unloaded": [-0.2] + [0.0] * 3,
            "loaded": [0.5] * 4,
        },
    )  # an offset sensor: a negative reading is fine
    assert calfile.load(path).feet.threshold[0] == -0.1


def test_robot_ids_parse_as_robotinfo_prints_them() -> None:
    assert calfile.parse_robot_id("0000002a") == 42 == calfile.parse_robot_id("0x2A")
    with pytest.raises(ValueError, match="not hexadecimal"):
        calfile.parse_robot_id("robot-7")
    with pytest.raises(ValueError, match="32 bits"):
        calfile.parse_robot_id("1" * 9)
