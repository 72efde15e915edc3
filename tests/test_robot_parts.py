"""The bring-up parts beside the Robot interface (issue 27 item 1): `BoardStatus` (rat-hil
doctor) and `Pairing` (rat-hil pair), implemented by the link backend, checked by type; the
verbs refuse a robot without the part with one clear error. Over a scripted transport: the
frames it is given and the bytes it was sent, no firmware and no clock."""

from __future__ import annotations

import argparse
from collections import deque
from typing import Any

import numpy as np
import pytest

from rat_hil.core.cluster import ClusterState
from rat_hil.link import messages as lm
from rat_hil.link.codec import MavlinkCodec
from rat_hil.link.transport import Transport
from rat_hil.protocol import NODE_FIRMWARE
from rat_hil.robot.base import Robot, RobotInfo
from rat_hil.robot.capabilities import BoardStatus, LinkError, Pairing
from rat_hil.robot.link import LinkRobot


class ScriptedTransport(Transport):
    """Hands out the chunks it was given, one per read; keeps what was written."""

    name = "scripted"

    def __init__(self, chunks: list[bytes] | None = None) -> None:
        self.chunks = deque(chunks or [])
        self.written = bytearray()
        self.opened = self.closed = 0

    def open(self) -> None:
        self.opened += 1

    def read(self, timeout_s: float) -> bytes:
        return self.chunks.popleft() if self.chunks else b""

    def write(self, data: bytes) -> None:
        self.written += data

    def close(self) -> None:
        self.closed += 1

    @property
    def is_open(self) -> bool:
        return self.opened > self.closed


class Twin(Robot):
    """A robot with neither part (as SimRobot, without building MuJoCo)."""

    @property
    def info(self) -> RobotInfo:
        raise NotImplementedError

    def reset(self, seed: int | None = None) -> ClusterState:
        raise NotImplementedError

    def step(self, action: np.ndarray) -> ClusterState:
        raise NotImplementedError


def board_frame() -> bytes:
    """A RAT_BOARD_STATUS as the board layer frames it (the SITL's --devices board)."""
    from rat_hil.sim.sitl.devices import DeviceBoard

    return DeviceBoard(1 / 60, 0.05).status_frame(7)


def test_the_link_robot_has_the_bring_up_parts_and_a_twin_not() -> None:
    robot = LinkRobot(ScriptedTransport())
    assert isinstance(robot, BoardStatus) and isinstance(robot, Pairing)
    twin = Twin()
    assert not isinstance(twin, BoardStatus) and not isinstance(twin, Pairing)


def test_listen_board_hears_the_board_and_sends_nothing() -> None:
    heartbeat = MavlinkCodec().encode(lm.Heartbeat(tick=5, flags=0, node=NODE_FIRMWARE, state=0))
    frame = board_frame()
    # a board status split over two reads, garbage in front: the listen keeps reading
    transport = ScriptedTransport([b"\x00\x13", frame[:9], frame[9:], heartbeat])
    robot = LinkRobot(transport)
    robot.open()
    seen = robot.listen_board(timeout_s=30.0)
    assert set(seen) == {"RAT_BOARD_STATUS", "RAT_HEARTBEAT"}
    assert int(seen["RAT_BOARD_STATUS"].pwm_addr) == 0x40
    assert int(seen["RAT_HEARTBEAT"].tick) == 5
    assert not transport.chunks  # it stopped once both came, having read them all
    robot.close()  # never connected: no DISARM (it would end another host's session)
    assert transport.written == b"" and transport.closed == 1


def test_listen_board_without_a_board_returns_no_board_status() -> None:
    heartbeat = MavlinkCodec().encode(lm.Heartbeat(tick=1, flags=0, node=NODE_FIRMWARE, state=0))
    robot = LinkRobot(ScriptedTransport([heartbeat]))
    robot.open()
    seen = robot.listen_board(timeout_s=0.2)
    assert "RAT_BOARD_STATUS" not in seen and "RAT_HEARTBEAT" in seen


def test_listen_board_on_a_can_link_says_it_is_mavlink_only() -> None:
    pytest.importorskip("cantools")
    from rat_hil.link.can_codec import CanCodec

    robot = LinkRobot(ScriptedTransport(), codec=CanCodec())
    with pytest.raises(LinkError, match="MAVLink only; give the board's serial port"):
        robot.listen_board(timeout_s=0.1)


def test_the_parts_refuse_a_connected_robot() -> None:
    robot = LinkRobot(ScriptedTransport())
    robot._info = object()  # type: ignore[assignment]  # as connect() leaves it
    with pytest.raises(RuntimeError, match=r"listen_board\(\) before connect\(\)"):
        robot.listen_board(timeout_s=0.1)
    with pytest.raises(RuntimeError, match=r"pair\(\) before connect\(\)"):
        robot.pair()


def test_doctor_and_pair_refuse_a_robot_without_the_part(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import rat_hil.robot.factory as factory
    import rat_hil.robot.ports as ports
    from rat_hil.cli import doctor, pair

    made: list[Twin] = []

    def twin_for(port: str, **options: Any) -> Twin:
        made.append(Twin())
        return made[-1]

    monkeypatch.setattr(factory, "robot_for", twin_for)
    monkeypatch.setattr(ports, "robot_for", twin_for)
    args = argparse.Namespace(port="twin", baud=1_000_000, timeout=0.1, json=False, unpair=False)
    assert doctor.main(args) == 2
    assert "the Twin behind 'twin' reports no board status" in capsys.readouterr().err
    assert pair.main(args) == 2
    assert "the Twin behind 'twin' takes no signing key" in capsys.readouterr().err
    assert len(made) == 2 and all(r._closed for r in made)  # each released again
