"""The SITL's test stand (TwinBridge.hold, `rat-hil sitl --stand`): SITL-only, it holds the
trunk still in the air at an orientation, as a hand does for an IMU calibration, or stands the
robot back on its feet. Driven here through the bridge's own physics tick (no firmware)."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.imu import FACES
from calibration.operator import Placement
from rat_hil.cli.sitl import read_stand
from rat_hil.sim.sitl import Fixture, SitlOptions, TwinBridge

NEUTRAL_US = [1500] * 8


def ticks(bridge: TwinBridge, n: int) -> tuple[np.ndarray, np.ndarray]:
    """n physics ticks at the neutral pulses: (exact accelerometer, trunk position) per tick."""
    acc, pos = [], []
    for _ in range(n):
        s = bridge._physics_tick(True, NEUTRAL_US, None, True)
        acc.append(s.acc)
        pos.append(bridge.twin.trunk_position())
    return np.array(acc), np.array(pos)


@pytest.fixture
def bridge() -> TwinBridge:
    b = TwinBridge(SitlOptions())
    b._new_episode(0)
    ticks(b, 30)
    return b


@pytest.mark.parametrize("face", FACES, ids=[f.name for f in FACES])
def test_a_held_trunk_is_still_with_gravity_along_the_face(
    bridge: TwinBridge, face: Placement
) -> None:
    bridge.hold(Fixture.facing(face.up))
    acc, pos = ticks(bridge, 90)  # 1.5 s
    g = 9.81  # the twin's gravity
    # the exact accelerometer (no IMU model here) of a still trunk reads the face's up * g
    np.testing.assert_allclose(acc[30:].mean(axis=0), g * np.asarray(face.up), atol=0.01)
    assert acc[30:].std(axis=0).max() < 0.01  # the legs' reactions do not shake it
    assert np.ptp(pos[30:], axis=0).max() < 1e-4  # held: it neither falls nor drifts
    assert pos[-1][2] == pytest.approx(Fixture().height_m, abs=1e-3)


def test_standing_again_and_the_feet_unloaded_when_lifted(bridge: TwinBridge) -> None:
    start = bridge.twin.trunk_position()
    standing = bridge.twin.read_sample().foot_force
    assert standing.min() > 0.3  # on its four feet
    bridge.hold(Fixture())
    ticks(bridge, 30)
    assert np.abs(bridge.twin.read_sample().foot_force).max() == 0.0  # feet in the air
    bridge.hold(None)
    _, pos = ticks(bridge, 60)
    np.testing.assert_allclose(pos[-1], start, atol=2e-3)  # back where it started
    np.testing.assert_allclose(bridge.twin.read_sample().foot_force, standing, atol=0.05)
    assert bridge.twin.model.body_mass[1] < 1.0  # the trunk's own mass again


def test_stand_commands_on_stdin(bridge: TwinBridge, capsys: pytest.CaptureFixture) -> None:
    read_stand(bridge, ["hold upside_down\n", "wobble\n", "\n"])
    assert "unknown command 'wobble'" in capsys.readouterr().err
    acc, _ = ticks(bridge, 30)
    assert bridge._fixture == Fixture((0.0, 1.0, 0.0, 0.0))
    assert acc[-1][2] == pytest.approx(-9.81, abs=0.01)  # on its back
    read_stand(bridge, ["hold lifted", "stand"])
    ticks(bridge, 1)
    assert bridge._fixture is None  # the newest command wins
