"""What the calibration upload tests share: the firmware's default servo rows and deploy run
in-process with a JSON report (deploy checks and uploads the calibration before arming)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from calibration.file import ServoCalibration
from rat_hil.cli.main import main as cli_main
from rat_hil.protocol import DEFAULT_SERVO_CALIBRATION


def default_servos() -> tuple[ServoCalibration, ...]:
    """The servo table the firmware holds before any upload (its hash is docs/protocol.md's)."""
    return (ServoCalibration.from_firmware_row(DEFAULT_SERVO_CALIBRATION),) * 8


def deploy(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, dict[str, Any]]:
    """`rat-hil deploy --gait ARGS --json --quiet`: its exit code and its report."""
    rc = cli_main(["deploy", "--gait", *args, "--json", "--quiet"])
    out, _ = capsys.readouterr()
    return rc, json.loads(out)


def deploy_refuses_then_uploads(
    capsys: pytest.CaptureFixture[str], port: str, path: Path, mismatch: str
) -> dict[str, Any]:
    """deploy with a calibration file the firmware does not hold: a dry run is refused
    before arming (exit 5, saying `mismatch`), --upload-calibration uploads it and runs 3
    clusters. The second run's calibration report."""
    rc, report = deploy(capsys, "--port", port, "--calibration", str(path), "--dry-run")
    assert rc == 5 and mismatch in report["message"], report
    assert not report["armed"], report
    rc, report = deploy(
        capsys,
        "--port",
        port,
        "--calibration",
        str(path),
        "--upload-calibration",
        "--lockstep",
        "--clusters",
        "3",
    )
    assert rc == 0 and report["calibration"]["uploaded"] is True, report
    return report["calibration"]
