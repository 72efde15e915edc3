"""The estimator's servo model on the firmware (issue 30 item 4): the generated default and its
documented hash, the upload over MAVLink and CAN with the read-back checked against the
firmware's hash, the firmware's refusals (armed, no session, out of range with the values
named), kept by the SITL's store across a power cycle, deploy's check before arming against
the robot's twin profile (refused on a mismatch naming what differs, uploaded with
--upload-calibration), and SimRobot = SITL bitwise with the same uploaded model.

The firmware is the real C core behind the SITL's pty (`rat-hil sitl`, `--can` for the DBC's
frames over slcan).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from links import LINKS, sitl_args
from sitl_parity import sim_robot_with_servo_chain

from rat_hil.cli.main import main as cli_main
from rat_hil.estimation.params import DEFAULT_PARAMS
from rat_hil.link import messages as lm
from rat_hil.link.errors import FirmwareRefused, LinkError
from rat_hil.native.binding import est_servo_model_check, est_servo_model_hash
from rat_hil.native.structs import EstServoModel
from rat_hil.protocol import CAP_EST_SERVO, RESULT_NAMES, servo_model_hash
from rat_hil.robot.capabilities import EstimatorServoModel
from rat_hil.robot.link import LinkRobot
from rat_hil.sim.profile import TwinProfile
from rat_hil.sim.profile_space import values_of
from rat_hil.sim.sitl import SitlProcess

pytestmark = pytest.mark.timeout(300)

#: docs/protocol.md section 8: the generated model (the legacy twin's servo)
DEFAULT_HASH = 0x08D5A3E4
#: an MG90S behind a 50 Hz frame, a slower joint: unlike the default in every value
OTHER = (8.7, 0.025, 1)


def f32(model: tuple[float, float, int]) -> tuple[float, float, int]:
    return (float(np.float32(model[0])), float(np.float32(model[1])), model[2])


@pytest.fixture(params=LINKS)
def sitl(request: pytest.FixtureRequest) -> Iterator[SitlProcess]:
    """A SITL of its own (these tests change its servo model), on each link."""
    with SitlProcess("plane", *sitl_args(request.param)) as proc:
        yield proc


def test_the_default_is_the_generated_model(sitl: SitlProcess) -> None:
    default = DEFAULT_PARAMS.servo_model()
    assert servo_model_hash(*default) == DEFAULT_HASH
    assert est_servo_model_hash(EstServoModel.of(DEFAULT_PARAMS)) == DEFAULT_HASH  # C = Python
    with LinkRobot(sitl.port) as robot:
        assert isinstance(robot, EstimatorServoModel) and "est_servo" in robot.info.capabilities
        assert robot.servo_model() == f32(default)


def test_upload_is_read_back_and_hash_checked(
    sitl: SitlProcess, monkeypatch: pytest.MonkeyPatch
) -> None:
    with LinkRobot(sitl.port) as robot:
        got = robot.set_servo_model(OTHER)
        assert got == f32(OTHER) and servo_model_hash(*got) != DEFAULT_HASH
    with LinkRobot(sitl.port) as robot:  # kept across sessions
        assert robot.servo_model() == f32(OTHER)
        # an answer that arrives changed (a corrupting link): its hash is not the reported one
        wait = robot._wait

        def corrupt(accept: Any, what: str, *rest: Any) -> Any:
            msg = wait(accept, what, *rest)
            if isinstance(msg, lm.EstServo):
                msg = dataclasses.replace(msg, latency_ticks=msg.latency_ticks + 1)
            return msg

        monkeypatch.setattr(robot, "_wait", corrupt)
        with pytest.raises(LinkError, match="servo model whose hash is .* but it reports"):
            robot.servo_model()


def _raw_set(robot: LinkRobot, speed: float, tau: float, latency: int) -> lm.EstServo:
    """RAT_EST_SERVO_SET as sent, past the host's own range check: the firmware's answer."""
    robot._send(lm.EstServoSet(speed_rad_s=speed, joint_tau_s=tau, latency_ticks=latency))
    return robot._wait(lambda m: isinstance(m, lm.EstServo), "RAT_EST_SERVO")


def test_the_firmware_refuses_armed_sessionless_and_out_of_range(sitl: SitlProcess) -> None:
    with LinkRobot(sitl.port) as robot:
        robot.set_servo_model(OTHER)
        robot.reset()  # armed
        with pytest.raises(FirmwareRefused, match="DENIED.*only while DISARMED.*nothing changed"):
            robot.set_servo_model(DEFAULT_PARAMS.servo_model())
        robot.disarm()  # which ends the session: a frame now comes from no session's host
        msg = _raw_set(robot, *DEFAULT_PARAMS.servo_model())
        assert RESULT_NAMES[int(msg.result)] == "NO_HANDSHAKE" and int(msg.refused) == 0
        assert int(msg.servo_model_hash) == servo_model_hash(*f32(OTHER))
        robot._reopen_session_if_ended()
        # out of range: INVALID, the values named (bit 0 speed, 1 lag, 2 latency), unchanged
        for bad, bits in (((0.0, 0.01, 0), 1), ((9.0, 2.0, 9), 6), ((2e3, -1.0, 0), 3)):
            msg = _raw_set(robot, *bad)
            assert RESULT_NAMES[int(msg.result)] == "INVALID", bad
            assert int(msg.refused) == bits == est_servo_model_check(EstServoModel(*bad)), bad
            assert (msg.speed_rad_s, msg.joint_tau_s, msg.latency_ticks) == f32(OTHER)
        # the host's own check refuses the same before anything is sent
        with pytest.raises(ValueError, match="joint_tau"):
            robot.set_servo_model((9.0, 2.0, 0))
        assert robot.servo_model() == f32(OTHER)
        assert servo_model_hash(*robot.set_servo_model(DEFAULT_PARAMS.servo_model())) == (
            DEFAULT_HASH
        )


def test_a_firmware_without_the_capability_is_told_to_update(sitl: SitlProcess) -> None:
    """A firmware that does not announce RAT_CAP_EST_SERVO (an older one): one clear error,
    nothing sent."""
    with LinkRobot(sitl.port) as robot:
        robot._fw_caps &= ~CAP_EST_SERVO  # as an older firmware's RAT_INFO says
        for call in (robot.servo_model, lambda: robot.set_servo_model(OTHER)):
            with pytest.raises(FirmwareRefused, match="takes no estimator servo model.*update"):
                call()
        robot._fw_caps |= CAP_EST_SERVO
        assert servo_model_hash(*robot.servo_model()) == DEFAULT_HASH  # nothing was uploaded


def test_the_sitl_store_keeps_the_servo_model(tmp_path: Path) -> None:
    store = tmp_path / "sitl-calibration.json"
    want = f"{servo_model_hash(*f32(OTHER)):08x}"
    with SitlProcess("plane", "--calibration-store", str(store)) as proc:
        with LinkRobot(proc.path) as robot:
            robot.set_servo_model(OTHER)
        proc.wait_event(
            lambda e: e["event"] == "calibration_stored" and e.get("servo_model_hash") == want,
            5.0,
        )
    data = json.loads(store.read_text())
    assert data["servo_model_hash"] == want and data["servo_model"]["latency_ticks"] == 1
    with (
        SitlProcess("plane", "--calibration-store", str(store)) as proc,  # a power cycle
        LinkRobot(proc.path) as robot,
    ):
        assert robot.servo_model() == f32(OTHER)
    del data["servo_model"], data["servo_model_hash"]  # an older store: the boot's model
    store.write_text(json.dumps(data))
    with (
        SitlProcess("plane", "--calibration-store", str(store)) as proc,
        LinkRobot(proc.path) as robot,
    ):
        assert servo_model_hash(*robot.servo_model()) == DEFAULT_HASH


def _deploy(port: str, twin: Path, capsys: pytest.CaptureFixture[str], *extra: str) -> Any:
    rc = cli_main(
        ["deploy", "--gait", "--port", port, "--twin", str(twin), "--json", "--quiet", *extra]
    )
    return rc, json.loads(capsys.readouterr()[0])


def test_deploy_checks_the_profiles_servo_model_before_arming(
    sitl: SitlProcess,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A profile of the realistic twin (an MG90S: one tick of latency) without a fitted leg
    table: the leg table matches the firmware's default, the servo model does not."""
    from mujoco_twin.params import PROFILES

    monkeypatch.setenv("RAT_HIL_DATA_DIR", str(tmp_path / "data"))  # --twin FILE remembers it
    with LinkRobot(sitl.port) as robot:
        robot_id = robot.info.robot_id
    prof = TwinProfile(robot_id, values_of(PROFILES["realistic"]))
    want = prof.servo_model()
    assert want == DEFAULT_PARAMS.with_servo_of(prof.twin_params()).servo_model()
    assert want[2] == 1 and servo_model_hash(*want) != DEFAULT_HASH
    path = prof.write(tmp_path / "twin_profile.toml")
    # the firmware holds the default: refused before arming (exit 5), one line naming what
    # differs and the command that fixes it; a dry run uploads nothing
    rc, report = _deploy(sitl.port, path, capsys, "--dry-run", "--upload-calibration")
    assert rc == 5 and not report["armed"], report
    line = report["message"]
    assert "\n" not in line and "servo model" in line and "latency 0 -> 1 ticks" in line, line
    assert "slew" not in line and f"--twin {path} --upload-calibration" in line, line
    # with a fitted leg table as well, both differ: still one line, naming both
    legs = (DEFAULT_PARAMS.leg_table() * 1.05 + 0.001).tolist()
    both = dataclasses.replace(prof, legs=legs, path=None).write(tmp_path / "both.toml")
    rc, report = _deploy(sitl.port, both, capsys, "--dry-run")
    line = report["message"]
    assert rc == 5 and "\n" not in line and "upload them" in line, report
    assert "leg table hashes to d190c86d" in line and "latency 0 -> 1 ticks" in line, line
    with LinkRobot(sitl.port) as robot:
        assert servo_model_hash(*robot.servo_model()) == DEFAULT_HASH
    # --upload-calibration uploads it before arming, and the run goes on
    rc, report = _deploy(
        sitl.port, path, capsys, "--upload-calibration", "--lockstep", "--clusters", "3"
    )
    assert rc == 0 and report["armed"] and report["servo_model"]["uploaded"] is True, report
    assert report["servo_model"]["hash"] == f"{servo_model_hash(*want):08x}"
    assert report["leg_table"]["uploaded"] is False  # the default table: it already matched
    with LinkRobot(sitl.port) as robot:
        assert robot.servo_model() == f32(want)
    # now it matches: checked, not uploaded
    rc, report = _deploy(sitl.port, path, capsys, "--lockstep", "--clusters", "2")
    assert rc == 0 and report["servo_model"]["uploaded"] is False, report


def test_simrobot_and_sitl_estimate_alike_with_the_uploaded_servo_model() -> None:
    """The servo model uploaded to the SITL's firmware and given to SimRobot (EstimatorParams,
    as evaluate/train give it a profile's): bitwise the same estimated cluster states, and
    not those of the default model."""
    params = dataclasses.replace(
        DEFAULT_PARAMS, servo_speed=OTHER[0], joint_tau=OTHER[1], servo_latency_ticks=OTHER[2]
    )
    rng = np.random.default_rng(31)
    seq = rng.uniform(-1, 1, (40, 8)).astype(np.float32).astype(np.float64)
    sim = sim_robot_with_servo_chain("plane", obs_mode="estimated", estimator_params=params)
    default = sim_robot_with_servo_chain("plane", obs_mode="estimated")
    with SitlProcess("plane") as proc, LinkRobot(proc.path, obs_mode="estimated") as link:
        link.set_servo_model(OTHER)
        pairs = [(sim.reset(seed=4), link.reset(seed=4), default.reset(seed=4))]
        pairs += [(sim.step(a), link.step(a), default.step(a)) for a in seq]
    for k, (s, c, _) in enumerate(pairs):
        for name in ("vel", "gyro", "quat"):
            np.testing.assert_array_equal(getattr(s, name), getattr(c, name), f"{k} {name}")
    assert max(float(np.abs(s.vel - d.vel).max()) for s, _, d in pairs) > 1e-3  # it is used
