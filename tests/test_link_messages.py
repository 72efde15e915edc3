"""The host link's layers: logical messages, the MAVLink codec, transports by URL, connect().

Every logical message must be the dialect message of the same fields (so the XML and the
dataclasses cannot drift apart), must survive a round trip through the codec with values that
use each field's range, and must decode with pymavlink's own parser to the same values (the
real dialect, not our reading of it). LinkRobot.connect() is checked against the real SITL
over its pty.
"""

from __future__ import annotations

import dataclasses
import struct
from collections.abc import Iterator

import numpy as np
import pytest

from rat_hil import protocol
from rat_hil.link import messages as lm
from rat_hil.link.codec import MAVLINK_NAMES, LinkCodec, MavlinkCodec
from rat_hil.link.errors import LinkClosed, LinkError
from rat_hil.link.transport import BACKENDS, SerialTransport, Transport, transport_for
from rat_hil.link.truth import SITL_COMPONENT_ID
from rat_hil.protocol import gen_messages
from rat_hil.robot.link import LinkRobot
from rat_hil.sim.sitl import SitlProcess

pytestmark = pytest.mark.timeout(120)

#: dialect messages the host link does not carry: the generator's (the simulator buses, the
#: board's diagnostics) and the standard HEARTBEAT of the included minimal.xml
NOT_HOST_LINK = gen_messages.NOT_HOST_LINK | {"HEARTBEAT"}
_INT_RANGE = {
    "uint8_t": (0, 255),
    "int8_t": (-128, 127),
    "uint16_t": (0, 65535),
    "uint32_t": (0, 2**32 - 1),
    "uint64_t": (0, 2**64 - 1),
}


def _dialect_class(name: str) -> type:
    return protocol.dialect.mavlink_map[protocol.MESSAGE_IDS[name]]


def _payload_fields(cls: type) -> list[str]:
    return [f.name for f in dataclasses.fields(cls) if f.name != "from_sitl"]


def _value(ftype: str, length: int, rng: np.random.Generator) -> object:
    """A random value of one dialect field, exactly representable on the wire."""
    if ftype == "char":
        return "".join(rng.choice(list("0123456789abcdef"), int(rng.integers(1, length + 1))))
    if ftype in ("float", "double"):
        xs = rng.uniform(-1e4, 1e4, max(length, 1))
        if ftype == "float":
            xs = xs.astype(np.float32)
        vals = tuple(float(x) for x in xs)
    else:
        lo, hi = _INT_RANGE[ftype]
        vals = tuple(
            int(rng.integers(lo, hi, endpoint=True, dtype=np.uint64 if hi > 2**63 else np.int64))
            for _ in range(max(length, 1))
        )
    return vals if length else vals[0]


def random_message(cls: type, rng: np.random.Generator) -> lm.Message:
    raw = _dialect_class(MAVLINK_NAMES[cls])
    types = dict(
        zip(raw.fieldnames, zip(raw.fieldtypes, raw.array_lengths, strict=True), strict=True)
    )
    return cls(**{f: _value(*types[f], rng) for f in _payload_fields(cls)})


def test_every_host_link_message_has_a_logical_class_with_the_dialects_fields() -> None:
    carried = set(protocol.HOST_TO_FIRMWARE) | set(protocol.FIRMWARE_TO_HOST)
    assert set(MAVLINK_NAMES.values()) == carried - NOT_HOST_LINK
    assert set(MAVLINK_NAMES) == set(lm.MESSAGE_TYPES)
    for cls, name in MAVLINK_NAMES.items():
        assert sorted(_payload_fields(cls)) == sorted(_dialect_class(name).fieldnames), name


@pytest.mark.parametrize("cls", lm.MESSAGE_TYPES, ids=lambda c: c.__name__)
def test_round_trip_of_every_logical_message(cls: type) -> None:
    rng = np.random.default_rng(13)
    host, fw = MavlinkCodec(), MavlinkCodec(protocol.FIRMWARE_SYSTEM_ID, 1)
    for _ in range(20):
        msg = random_message(cls, rng)
        frame = host.encode(msg)
        assert fw.feed(frame) == [msg]
        # the same bytes through pymavlink's own parser (the real dialect) give the same fields
        (raw,) = protocol.parse_frames(frame, protocol.firmware_mavlink())
        assert raw.get_type() == MAVLINK_NAMES[cls]
        for f in _payload_fields(cls):
            got, want = getattr(raw, f), getattr(msg, f)
            assert (tuple(got) if isinstance(got, list) else got) == want, f


def test_feed_splits_and_resynchronises() -> None:
    rng = np.random.default_rng(5)
    host, fw = MavlinkCodec(), MavlinkCodec(1, 1)
    msgs = [random_message(c, rng) for c in lm.MESSAGE_TYPES]
    stream = b"".join(b"\x00\xfd\x07garbage" + host.encode(m) for m in msgs)
    got: list[lm.Message] = []
    for k in range(len(stream)):  # one byte at a time: partial frames wait for the rest
        got += fw.feed(stream[k : k + 1])
    assert got == msgs
    assert fw.stats.skipped_bytes > 0


def test_sitl_texts_and_foreign_frames() -> None:
    sitl, host = MavlinkCodec(1, SITL_COMPONENT_ID), MavlinkCodec()
    fw = MavlinkCodec(1, 1)
    text = lm.StatusText(tick=1, severity=6, text="sitl scene plane")
    assert host.feed(sitl.encode(text)) == [dataclasses.replace(text, from_sitl=True)]
    assert host.feed(fw.encode(text)) == [text]
    # the standard HEARTBEAT is valid MAVLink but no host-link message: dropped, counted
    standard = (
        protocol.firmware_mavlink()
        .heartbeat_encode(18, 8, 0, 0, 3)
        .pack(protocol.firmware_mavlink())
    )
    assert host.feed(standard) == [] and host.dropped == {"HEARTBEAT": 1}
    with pytest.raises(TypeError, match="not a message of the host link"):
        host.encode("RAT_ACTION")  # type: ignore[arg-type]
    assert isinstance(host, LinkCodec) and host.resync_bytes() == bytes(host.max_frame_bytes)


def test_constants_have_one_owner_the_dialect() -> None:
    from rat_hil.link import pairing
    from rat_hil.protocol import CAP_POLICY, CMD_ARM
    from rat_hil.robot import link
    from rat_hil.sim import sitl

    d = protocol.dialect
    assert protocol.STATE_NAMES == {0: "DISARMED", 1: "ARMED", 2: "RUNNING", 3: "FAULT"}
    assert protocol.RESULT_NAMES[d.RAT_RESULT_NO_HANDSHAKE] == "NO_HANDSHAKE"
    assert protocol.CAPABILITY_NAMES[d.RAT_CAP_RESEND_STATE] == "resend_state"
    # the modules that used to copy them now hold the same objects
    assert link.STATE_NAMES is protocol.STATE_NAMES is sitl.STATE_NAMES
    assert pairing.RESULTS is protocol.RESULT_NAMES
    assert CMD_ARM == d.RAT_CMD_ARM and CAP_POLICY == d.RAT_CAP_POLICY


def test_default_servo_calibration_is_the_firmwares() -> None:
    from rat_hil.native.binding import servo_cal

    cal = servo_cal()  # every field from ratfw_servo_cal_default
    row = tuple(
        getattr(cal, f)
        for f in ("centre_us", "us_per_rad", "min_rad", "max_rad", "min_us", "max_us", "direction")
    )
    assert row == protocol.DEFAULT_SERVO_CALIBRATION
    assert servo_cal(centre_us=1510.0).centre_us == 1510.0


def test_policy_id_is_the_files_hash(tmp_path) -> None:  # type: ignore[no-untyped-def]
    import hashlib

    f = tmp_path / "p.onnx"
    f.write_bytes(b"not really onnx")
    pid = protocol.policy_id(f)
    assert pid == hashlib.sha256(b"not really onnx").hexdigest()[:16]
    info = _dialect_class("RAT_INFO")
    assert info.array_lengths[info.fieldnames.index("policy_id")] == len(pid)


# ---- transports by URL ------------------------------------------------------------------------
def test_port_strings_pick_their_transport() -> None:
    bare = transport_for("/dev/ttyUSB0", 115200)
    assert isinstance(bare, SerialTransport) and bare.port == "/dev/ttyUSB0"
    assert bare.baud == 115200 and not bare.is_open  # chosen, not opened
    explicit = transport_for("serial:///dev/pts/7")
    assert isinstance(explicit, SerialTransport) and explicit.port == "/dev/pts/7"
    loop = transport_for("loop://")
    assert isinstance(loop, SerialTransport) and loop.port == "loop://"


@pytest.mark.parametrize("port", ["slcan:///dev/ttyACM_rat_missing", "socketcan://rat_missing0"])
def test_can_urls_pick_the_can_transport(port: str) -> None:
    from rat_hil.link.can_transport import CanTransport

    assert BACKENDS[port.split("://")[0]][1] == "CanTransport"
    assert isinstance(transport_for(port), CanTransport)
    robot = LinkRobot(port)  # the same table: the robot never guesses
    assert isinstance(robot.transport, CanTransport) and robot.codec.name == "can"
    with pytest.raises(LinkClosed, match="no such"):
        robot.connect()


def test_unknown_scheme_lists_the_supported_ones() -> None:
    with pytest.raises(LinkError, match=r"unknown transport 'can'.*serial://, loop://.*slcan://"):
        transport_for("can://0")


# ---- LinkRobot: construction does no I/O, connect() does ---------------------------------------
class _CountingTransport(Transport):
    """A transport that only counts what is asked of it (nothing answers)."""

    name = "counting"

    def __init__(self) -> None:
        self.opens = self.writes = 0
        self._open = False

    def open(self) -> None:
        self.opens += 1
        self._open = True

    def read(self, timeout_s: float) -> bytes:
        return b""

    def write(self, data: bytes) -> None:
        self.writes += 1

    def close(self) -> None:
        self._open = False

    @property
    def is_open(self) -> bool:
        return self._open


def test_construction_does_no_io() -> None:
    t = _CountingTransport()
    robot = LinkRobot(t, connect_timeout_s=0.2)
    assert (t.opens, t.writes) == (0, 0) and not robot.is_connected
    with pytest.raises(RuntimeError, match="not connected: call connect"):
        _ = robot.info
    with pytest.raises(RuntimeError, match="not connected"):
        robot.reset()
    with pytest.raises(LinkError, match="no answer to RAT_HELLO"):
        robot.connect()
    assert t.opens == 1 and t.writes > 0 and not t.is_open  # closed again after the failure
    with pytest.raises(LinkClosed):
        robot.connect()
    robot.close()  # idempotent after a failed connect


def test_a_missing_port_fails_in_connect_not_in_the_constructor(tmp_path) -> None:  # type: ignore[no-untyped-def]
    robot = LinkRobot(str(tmp_path / "ttyUSB9"))
    with pytest.raises(LinkClosed, match="no such port"):
        robot.connect()


@pytest.fixture(scope="module")
def sitl() -> Iterator[SitlProcess]:
    with SitlProcess("plane") as proc:
        yield proc


def test_connect_against_the_sitl(sitl: SitlProcess) -> None:
    robot = LinkRobot(sitl.path, codec=MavlinkCodec())
    assert not robot.is_connected
    assert robot.connect() is robot and robot.connect() is robot  # idempotent
    info = robot.info
    assert robot.is_connected and info.backend == "link" and info.scene == "plane"
    assert robot.firmware_info.protocol_version == protocol.PROTOCOL_VERSION
    assert {"sitl", "sitl_truth", "lockstep_active"} <= info.capabilities
    assert robot.calibration == (protocol.DEFAULT_SERVO_CALIBRATION,) * 8
    first = robot.reset(seed=3)
    state = robot.step(np.zeros(8))
    assert (first.cluster_id, state.cluster_id) == (0, 1) and "position" in state.truth
    status = robot.request_status()
    assert isinstance(status, lm.Status) and status.state in (1, 2)
    robot.close()
    assert not robot.is_connected
    with LinkRobot(sitl.path) as again:  # `with` connects
        assert again.info.robot_id == info.robot_id


def test_emergency_disarm_is_one_command_frame(sitl: SitlProcess) -> None:
    sent: list[bytes] = []

    class Recording(SerialTransport):
        def write(self, data: bytes) -> None:
            sent.append(data)
            super().write(data)

    robot = LinkRobot(Recording(sitl.path)).connect()
    robot.reset()
    sent.clear()
    seen = len(sitl.events)
    robot.emergency_disarm()
    assert MavlinkCodec(1, 1).feed(b"".join(sent)) == [lm.Command(command=protocol.CMD_DISARM)]
    sitl.wait_event(lambda e: e["event"] == "state" and e["state"] == "DISARMED", 5.0, after=seen)
    robot.close()


def test_float32_fields_are_exact() -> None:
    # the codec's float fields are float32 on the wire: a float64 value comes back rounded
    host, fw = MavlinkCodec(), MavlinkCodec(1, 1)
    (got,) = fw.feed(host.encode(lm.Action(cluster_id=1, action=(0.1,) * 8)))
    assert got.action == (struct.unpack("<f", struct.pack("<f", 0.1))[0],) * 8
