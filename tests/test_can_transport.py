"""CanTransport: port strings, clear errors, can.Message <-> 13-byte records (error frames
included) over python-can's own in-process "virtual" bus; socketcan:// where the kernel has
vcan (skipped where it has not)."""

from __future__ import annotations

import os
import uuid

import can
import pytest

from rat_hil.link.can_record import FLAG_ERROR, RECORD_LEN, Frame, frame_of
from rat_hil.link.can_transport import DEFAULT_BITRATE, CanTransport, parse_can_port
from rat_hil.link.errors import LinkClosed, LinkError
from rat_hil.link.transport import BACKENDS, codec_for, transport_for


def test_can_port_strings() -> None:
    assert parse_can_port("slcan:///dev/ttyACM0") == ("slcan", "/dev/ttyACM0", DEFAULT_BITRATE)
    assert parse_can_port("slcan:///dev/ttyACM0?bitrate=1000000") == (
        "slcan",
        "/dev/ttyACM0",
        1_000_000,
    )
    assert parse_can_port("socketcan://can0") == ("socketcan", "can0", None)
    t = transport_for("slcan:///dev/ttyACM0")
    assert isinstance(t, CanTransport) and t.interface == "slcan" and not t.is_open
    assert t.name == "slcan:///dev/ttyACM0" and t.bitrate == 500_000
    assert set(BACKENDS) >= {"slcan", "socketcan", "serial"}
    assert codec_for(t).name == "can"  # the table picks the codec with the transport
    assert codec_for(transport_for("/dev/ttyUSB0")).name == "mavlink"


@pytest.mark.parametrize(
    ("port", "words"),
    [
        ("slcan://", "names no CAN channel"),
        ("slcan:///dev/x?bitrate=fast", "not a number"),
        ("slcan:///dev/x?bitrate=123", "one of 10000"),
        ("slcan:///dev/x?speed=1", "unknown option"),
    ],
)
def test_malformed_can_ports_are_refused(port: str, words: str) -> None:
    with pytest.raises(LinkError, match=words):
        transport_for(port)


def test_missing_adapter_and_interface_are_clear_errors() -> None:
    with pytest.raises(LinkClosed, match=r"no such port '/dev/ttyACM_rat_missing'.*plugged in"):
        transport_for("slcan:///dev/ttyACM_rat_missing").open()
    with pytest.raises(LinkClosed, match=r"no such CAN interface 'rat_missing0'.*vcan"):
        transport_for("socketcan://rat_missing0").open()


@pytest.fixture()
def virtual_pair():  # type: ignore[no-untyped-def]
    channel = f"rat-{uuid.uuid4().hex[:8]}"
    t = CanTransport("virtual", channel)
    t.open()
    peer = can.Bus(interface="virtual", channel=channel)
    yield t, peer
    t.close()
    peer.shutdown()


def test_messages_and_records(virtual_pair) -> None:  # type: ignore[no-untyped-def]
    t, peer = virtual_pair
    t.write(
        Frame(0x123, b"\x01\x02\x03").record()
        + Frame(0x1FFFF, b"\xaa", extended=True).record()
        + Frame(0x17F, remote=True, dlc=8).record()
    )
    got = [peer.recv(1.0) for _ in range(3)]
    assert [
        (m.arbitration_id, bytes(m.data), m.is_extended_id, m.is_remote_frame, m.dlc) for m in got
    ] == [
        (0x123, b"\x01\x02\x03", False, False, 3),
        (0x1FFFF, b"\xaa", True, False, 1),
        (0x17F, b"", False, True, 8),
    ]
    peer.send(can.Message(arbitration_id=0x201, data=bytes(range(8)), is_extended_id=False))
    peer.send(
        can.Message(arbitration_id=0x40, is_error_frame=True, dlc=8, data=bytes(8))
    )  # e.g. bus-off (CAN_ERR_BUSOFF), as socketcan reports
    data = t.read(1.0)
    while len(data) < 2 * RECORD_LEN:
        more = t.read(1.0)
        assert more, "the second frame did not come"
        data += more
    first, err = frame_of(data[:RECORD_LEN]), frame_of(data[RECORD_LEN:])
    assert (first.can_id, first.data, first.error) == (0x201, bytes(range(8)), False)
    assert err.error and int.from_bytes(data[RECORD_LEN : RECORD_LEN + 4], "little") & FLAG_ERROR
    assert t.error_frames == 1 and t.frames_in == 2 and t.frames_out == 3


def test_closed_transport_raises(virtual_pair) -> None:  # type: ignore[no-untyped-def]
    t, _ = virtual_pair
    t.close()
    with pytest.raises(LinkClosed, match="not open"):
        t.read(0.01)
    with pytest.raises(LinkClosed, match="not open"):
        t.write(Frame(0x100).record())


@pytest.mark.skipif(
    not os.path.exists("/sys/class/net/vcan0"),
    reason="no vcan0 (sudo modprobe vcan; sudo ip link add dev vcan0 type vcan)",
)
def test_socketcan_on_vcan() -> None:
    t = transport_for("socketcan://vcan0")
    t.open()
    peer = can.Bus(interface="socketcan", channel="vcan0")
    try:
        t.write(Frame(0x155, b"\x05").record())
        m = peer.recv(1.0)
        assert m is not None and m.arbitration_id == 0x155 and bytes(m.data) == b"\x05"
        peer.send(can.Message(arbitration_id=0x255, data=b"\x06", is_extended_id=False))
        assert frame_of(t.read(1.0)[:RECORD_LEN]).can_id == 0x255
    finally:
        t.close()
        peer.shutdown()


def test_can_port_without_the_can_extra_says_what_to_install(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A base install (no python-can/cantools): a CAN port or `sitl --can` is refused with the
    pip command, before anything is opened; serial ports are untouched."""
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util,
        "find_spec",
        lambda name, *a: None if name in ("can", "cantools") else real(name, *a),
    )
    needs = r"python-can and cantools.*pip install -c constraints.txt .*'\.\[can\]'"
    with pytest.raises(LinkError, match=needs):
        transport_for("slcan:///dev/ttyACM0")
    assert transport_for("/dev/ttyUSB0").name == "/dev/ttyUSB0"
    from rat_hil.cli.main import main

    assert main(["sitl", "--can"]) == 2
    err = capsys.readouterr().err
    assert "pip install -c constraints.txt" in err and "'.[can]'" in err
