"""The excitation procedure through the Robot interface and deploy's session, its log, the
replay of that log in the twin, and every bad log refused with one line (issue 30, items 1, 5)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mujoco_twin import mystery
from rat_hil.identify import logs
from rat_hil.identify.excitation import MAX_CHANGE, excitation, record, sim_robot
from rat_hil.identify.fit import Replayer
from rat_hil.robot.sim import ACTION_TO_RAD

ROBOT = "0000002a"


@pytest.fixture(scope="module")
def short_logs(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    out = {}
    for seed in (0, 3, 4):  # half speed soft, half speed stiff, unlimited (mujoco_twin/mystery)
        path = tmp_path_factory.mktemp("exc") / f"m{seed}.mcap"
        rep = record(
            path, robot=sim_robot(mystery.draw(seed), ROBOT), length="short", expect_robot=ROBOT
        )
        assert rep.exit_code == 0, rep.message
        out[seed] = path
    return out


@pytest.mark.parametrize("length", ["full", "short"])
@pytest.mark.parametrize("n_step", [1, 5])
def test_sequence_is_safe_and_complete(length: str, n_step: int) -> None:
    exc = excitation(n_step, 60.0, length)
    moves = np.abs(np.diff(np.vstack([np.zeros(8), exc.actions, np.zeros(8)]), axis=0))
    assert moves.max() <= MAX_CHANGE + 1e-12  # below the safety filter's 0.2 per tick x N_step
    assert np.abs(exc.actions).max() <= 1.0
    kinds = {s.kind for s in exc.segments}
    assert kinds == (
        {"stand", "step", "chirp", "gait"} if length == "full" else {"stand", "step", "gait"}
    )
    ends = [s.start + s.clusters for s in exc.segments]
    assert [s.start for s in exc.segments[1:]] == ends[:-1] and ends[-1] == exc.clusters
    assert (
        (40.0 if length == "full" else 12.0) <= exc.seconds <= (50.0 if length == "full" else 16.0)
    )


def test_record_logs_the_sequence_unchanged_and_replays(short_logs: dict[int, Path]) -> None:
    exc = excitation(5, 60.0, "short")
    for seed, path in short_logs.items():
        lg = logs.load(path, ROBOT)
        assert lg.robot_id == ROBOT and lg.n_step == 5 and lg.lead_in_ticks > 0
        first = lg.first_tick
        logged = lg.targets[first : first + exc.clusters * 5 : 5]
        # the safety filter passed every command as the sequence has it
        np.testing.assert_allclose(logged, exc.actions * ACTION_TO_RAD, atol=1e-6)
        # the twin of the truth replays the log: contacts tick for tick, the IMU within the
        # noise of the robot's part (its readings carry noise and a residual bias; the replay
        # none), against a trace that moves 5x more
        tr = Replayer([lg]).replay(mystery.draw(seed), lg)
        assert (tr.contact == lg.contact).mean() >= 0.99, seed
        err = np.sqrt(np.mean((tr.gyro - lg.gyro) ** 2))
        assert err < 0.2 * lg.gyro.std(), (seed, err)


def test_record_refuses_another_robot_before_arming(tmp_path: Path) -> None:
    rep = record(
        tmp_path / "x.mcap", robot=sim_robot(None, "0000002b"), length="short", expect_robot=ROBOT
    )
    assert rep.exit_code == 5 and not rep.armed and "not 0000002a" in rep.message


def _one_line_error(path: Path, robot: str = ROBOT, **kw: float) -> str:
    with pytest.raises(logs.LogError) as info:
        logs.load(path, robot, **kw)
    text = str(info.value)
    assert "\n" not in text and text.startswith(str(path))
    return text


def test_bad_logs_get_one_clear_line(
    short_logs: dict[int, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from rat_hil.cli.main import main

    good = short_logs[0]
    data = good.read_bytes()
    assert "robot 0000002a, not of robot 0000002b" in _one_line_error(good, "0000002b")
    (tmp_path / "junk.mcap").write_bytes(b"not a log at all\n")
    assert "not a readable MCAP" in _one_line_error(tmp_path / "junk.mcap")
    assert "no such log" in _one_line_error(tmp_path / "none.mcap")
    (tmp_path / "head.mcap").write_bytes(data[:3000])
    assert "before its excitation" in _one_line_error(tmp_path / "head.mcap")
    (tmp_path / "cut.mcap").write_bytes(data[: int(len(data) * 0.6)])
    text = _one_line_error(tmp_path / "cut.mcap")
    assert "truncated" in text and "stops after" in text
    cut = logs.load(tmp_path / "cut.mcap", ROBOT, seconds=8.0)  # what it has is usable
    assert math.isclose(cut.seconds(), 8.0, abs_tol=0.1)
    (tmp_path / "short.mcap").write_bytes(data[: int(len(data) * 0.3)])
    assert "too short" in _one_line_error(tmp_path / "short.mcap")
    assert "too short" in _one_line_error(good, seconds=4.0)
    # a deploy log (no excitation sequence in it)
    from rat_hil.deploy.session import DeployOptions, DeploySession

    dep = tmp_path / "deploy.mcap"
    DeploySession(
        DeployOptions(policy=None, port="sim", gait=True, clusters=20, log=dep),
        say=lambda _: None,
        robot=sim_robot(None, ROBOT),
    ).run()
    assert "no excitation sequence" in _one_line_error(dep)
    capsys.readouterr()
    assert main(["identify", str(dep), "--robot-id", ROBOT]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("error:") and "no excitation" in err


@pytest.mark.timeout(180)
def test_record_through_the_link_and_the_sitl(tmp_path: Path) -> None:
    """`rat-hil identify --record --port` on the firmware behind the SITL's pty: the whole
    session (handshake, soft start, safety filter, exit ramp, disarm), a log the fit takes."""
    from rat_hil.cli.main import main
    from rat_hil.sim.sitl import SitlProcess

    log = tmp_path / "sitl.mcap"
    with SitlProcess("plane") as sitl:
        args = [
            "identify",
            "--record",
            "--port",
            sitl.path,
            "--robot-id",
            "00000000",
            "--length",
            "short",
            "--log",
            str(log),
            "--lockstep",
        ]
        assert main(args) == 0
        assert main([*args[:4], "--robot-id", "0000002a", *args[6:]]) == 5  # another robot
    lg = logs.load(log, "00000000")
    exc = excitation(lg.n_step, lg.tick_hz, "short")
    logged = lg.targets[lg.first_tick : lg.first_tick + exc.clusters * lg.n_step : lg.n_step]
    # the firmware's applied targets are the sequence's (its pulses quantise them to 1 us)
    np.testing.assert_allclose(logged, exc.actions * ACTION_TO_RAD, atol=5e-3)
