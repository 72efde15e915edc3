"""The estimator's leg table on the firmware (issue 30 item 4): the generated default and its
documented hash, the upload row by row over MAVLink and CAN with the read-back checked against
the firmware's hash (a corrupted row is refused), refused while armed, kept by the SITL's
store across a power cycle, and deploy's check before arming against the robot's twin profile
(refused on a mismatch, uploaded with --upload-calibration), as for the servo table.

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

from rat_hil.cli.main import main as cli_main
from rat_hil.estimation.params import DEFAULT_PARAMS
from rat_hil.link import messages as lm
from rat_hil.link.errors import FirmwareRefused, LinkError
from rat_hil.native.binding import default_est_legs, est_legs_hash
from rat_hil.protocol import leg_table_hash
from rat_hil.robot.capabilities import EstimatorLegTable
from rat_hil.robot.link import LinkRobot
from rat_hil.sim.profile import TwinProfile
from rat_hil.sim.profile_space import values_of
from rat_hil.sim.sitl import SitlProcess

pytestmark = pytest.mark.timeout(300)

#: docs/protocol.md section 8: the generated table (the legacy twin's legs)
DEFAULT_HASH = 0xD190C86D


def other_legs(scale: float = 1.06) -> np.ndarray:
    return DEFAULT_PARAMS.leg_table() * scale + 0.001


@pytest.fixture(params=LINKS)
def sitl(request: pytest.FixtureRequest) -> Iterator[SitlProcess]:
    """A SITL of its own (these tests change its leg table), on each link."""
    with SitlProcess("plane", *sitl_args(request.param)) as proc:
        yield proc


def test_the_default_is_the_generated_table(sitl: SitlProcess) -> None:
    assert leg_table_hash(DEFAULT_PARAMS.leg_table()) == DEFAULT_HASH
    assert est_legs_hash(default_est_legs()) == DEFAULT_HASH
    with LinkRobot(sitl.port) as robot:
        assert isinstance(robot, EstimatorLegTable) and "est_legs" in robot.info.capabilities
        got = robot.leg_table()
        assert got.shape == (4, 3, 10) and got.dtype == np.float32
        assert leg_table_hash(got) == DEFAULT_HASH
        np.testing.assert_array_equal(got, default_est_legs())


def test_upload_is_read_back_and_hash_checked(
    sitl: SitlProcess, monkeypatch: pytest.MonkeyPatch
) -> None:
    table = other_legs()
    with LinkRobot(sitl.port) as robot:
        got = robot.set_leg_table(table)
        assert leg_table_hash(got) == leg_table_hash(table) != DEFAULT_HASH
        np.testing.assert_array_equal(got, table.astype(np.float32))
    with LinkRobot(sitl.port) as robot:  # kept across sessions
        assert leg_table_hash(robot.leg_table()) == leg_table_hash(table)
        # a row that arrives changed (a corrupting link): its hash is not the reported one
        wait = robot._wait

        def corrupt(accept: Any, what: str, *rest: Any) -> Any:
            msg = wait(accept, what, *rest)
            if isinstance(msg, lm.EstLegs) and msg.row == 5:
                msg = dataclasses.replace(msg, coef=(msg.coef[0] + 1e-3, *msg.coef[1:]))
            return msg

        monkeypatch.setattr(robot, "_wait", corrupt)
        with pytest.raises(LinkError, match="leg table whose hash is .* but it reports"):
            robot.leg_table()


def test_refused_while_armed_and_bad_tables_change_nothing(sitl: SitlProcess) -> None:
    table = other_legs(0.95)
    with LinkRobot(sitl.port) as robot:
        robot.set_leg_table(table)
        robot.reset()  # armed
        with pytest.raises(FirmwareRefused, match="DENIED.*only while DISARMED"):
            robot.set_leg_table(DEFAULT_PARAMS.leg_table())
        robot.disarm()
        bad = table.copy()
        bad[2, 0, 4] = np.inf
        with pytest.raises(ValueError, match="finite"):  # refused before anything is sent
            robot.set_leg_table(bad)
        with pytest.raises(ValueError, match="shape"):
            robot.set_leg_table(table[:, :2])
        assert leg_table_hash(robot.leg_table()) == leg_table_hash(table)
        # after the disarm (which ended the session) an upload opens a new one and is taken
        assert leg_table_hash(robot.set_leg_table(DEFAULT_PARAMS.leg_table())) == DEFAULT_HASH


def test_the_sitl_store_keeps_the_leg_table(tmp_path: Path) -> None:
    store = tmp_path / "sitl-calibration.json"
    table = other_legs(1.1)
    want = f"{leg_table_hash(table):08x}"
    with SitlProcess("plane", "--calibration-store", str(store)) as proc:
        with LinkRobot(proc.path) as robot:
            robot.set_leg_table(table)
        proc.wait_event(
            lambda e: e["event"] == "calibration_stored" and e.get("leg_table_hash") == want, 5.0
        )
    data = json.loads(store.read_text())
    assert data["leg_table_hash"] == want
    with (
        SitlProcess("plane", "--calibration-store", str(store)) as proc,  # a power cycle
        LinkRobot(proc.path) as robot,
    ):
        assert f"{leg_table_hash(robot.leg_table()):08x}" == want
    del data["legs"], data["leg_table_hash"]  # an older store: the generated table
    store.write_text(json.dumps(data))
    with (
        SitlProcess("plane", "--calibration-store", str(store)) as proc,
        LinkRobot(proc.path) as robot,
    ):
        assert leg_table_hash(robot.leg_table()) == DEFAULT_HASH


def _profile(robot_id: str, legs: np.ndarray | None) -> TwinProfile:
    from mujoco_twin.params import TwinParams

    values = values_of(TwinParams())  # the legacy twin's, as a profile
    return TwinProfile(robot_id, values, legs=None if legs is None else legs.tolist())


def _deploy(port: str, twin: Path, capsys: pytest.CaptureFixture[str], *extra: str) -> Any:
    rc = cli_main(
        ["deploy", "--gait", "--port", port, "--twin", str(twin), "--json", "--quiet", *extra]
    )
    return rc, json.loads(capsys.readouterr()[0])


def test_deploy_checks_the_profiles_leg_table_before_arming(
    sitl: SitlProcess,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv("RAT_HIL_DATA_DIR", str(tmp_path / "data"))  # --twin FILE remembers it
    with LinkRobot(sitl.port) as robot:
        robot_id = robot.info.robot_id
    table = other_legs(1.04)
    fitted = _profile(robot_id, table)
    path = fitted.write(tmp_path / "twin_profile.toml")
    # the firmware holds the default: refused before arming (exit 5), nothing uploaded
    rc, report = _deploy(sitl.port, path, capsys, "--dry-run", "--upload-calibration")
    assert rc == 5 and not report["armed"], report
    assert f"{DEFAULT_HASH:08x}" in report["message"] and "leg table" in report["message"]
    with LinkRobot(sitl.port) as robot:
        assert leg_table_hash(robot.leg_table()) == DEFAULT_HASH
    # --upload-calibration uploads it before arming, and the run goes on
    rc, report = _deploy(
        sitl.port, path, capsys, "--upload-calibration", "--lockstep", "--clusters", "3"
    )
    assert rc == 0 and report["leg_table"]["uploaded"] is True, report
    assert report["leg_table"]["hash"] == f"{leg_table_hash(table):08x}"
    # now it matches: checked, not uploaded
    rc, report = _deploy(sitl.port, path, capsys, "--lockstep", "--clusters", "2")
    assert rc == 0 and report["leg_table"]["uploaded"] is False, report
    # a profile without a fitted table expects the generated one
    plain = _profile(robot_id, None).write(tmp_path / "plain.toml")
    rc, report = _deploy(sitl.port, plain, capsys, "--dry-run")
    assert rc == 5 and f"{DEFAULT_HASH:08x}" in report["message"], report
    # another robot's profile: refused, whatever its table
    other_id = f"{int(robot_id, 16) ^ 0x5A:08x}"
    foreign = _profile(other_id, table).write(tmp_path / "foreign.toml")
    rc, report = _deploy(sitl.port, foreign, capsys, "--dry-run", "--upload-calibration")
    assert rc == 5 and f"robot {other_id}'s" in report["message"], report


def test_simrobot_and_sitl_estimate_alike_with_the_robots_leg_table() -> None:
    """The leg table uploaded to the SITL's firmware and given to SimRobot (EstimatorParams,
    as evaluate/train give it a profile's): bitwise the same estimated cluster states, and
    not those of the default table."""
    from sitl_parity import sim_robot_with_servo_chain

    table = other_legs(1.12)
    rng = np.random.default_rng(30)
    seq = rng.uniform(-1, 1, (40, 8)).astype(np.float32).astype(np.float64)
    sim = sim_robot_with_servo_chain(
        "plane", obs_mode="estimated", estimator_params=DEFAULT_PARAMS.with_legs(table)
    )
    default = sim_robot_with_servo_chain("plane", obs_mode="estimated")
    with SitlProcess("plane") as proc, LinkRobot(proc.path, obs_mode="estimated") as link:
        link.set_leg_table(table)
        pairs = [(sim.reset(seed=4), link.reset(seed=4), default.reset(seed=4))]
        pairs += [(sim.step(a), link.step(a), default.step(a)) for a in seq]
    for k, (s, c, _) in enumerate(pairs):
        for name in ("vel", "gyro", "quat"):
            np.testing.assert_array_equal(getattr(s, name), getattr(c, name), f"{k} {name}")
    assert max(float(np.abs(s.vel - d.vel).max()) for s, _, d in pairs) > 1e-3  # it is used


def test_a_firmware_without_the_capability_is_told_to_update(sitl: SitlProcess) -> None:
    """A firmware that does not announce RAT_CAP_EST_LEGS (an older one): one clear error,
    nothing sent."""
    from rat_hil.protocol import CAP_EST_LEGS

    with LinkRobot(sitl.port) as robot:
        robot._fw_caps &= ~CAP_EST_LEGS  # as an older firmware's RAT_INFO says
        for call in (robot.leg_table, lambda: robot.set_leg_table(other_legs())):
            with pytest.raises(FirmwareRefused, match="takes no estimator leg table.*update it"):
                call()
        robot._fw_caps |= CAP_EST_LEGS
        assert leg_table_hash(robot.leg_table()) == DEFAULT_HASH  # nothing was uploaded
