"""The firmware's CAN transport (firmware/core/src/ratfw_link_can.c, docs/can.md) through the
ctypes binding: 13-byte frame records encoded and decoded here with cantools on the DBC, so
the C side (cantools' generated code) and the host side (cantools' Python codec) meet on the
one schema. The same inputs on the MAVLink link give the same logical messages.
"""

from __future__ import annotations

import hashlib
import struct
from collections import defaultdict
from pathlib import Path
from typing import Any

import cantools
import pytest

from rat_hil.link.codec import Codec
from rat_hil.native.binding import CAN_RECORD_LEN, foot_calibration_hash, servo_cal
from rat_hil.native.firmware import Firmware
from rat_hil.protocol import (
    CMD_ARM,
    CMD_CLEAR_FAULT,
    CMD_DISARM,
    PROTOCOL_VERSION,
    RESULT_ACCEPTED,
    RESULT_DENIED,
    RESULT_NO_HANDSHAKE,
    STATE_ARMED,
    STATE_DISARMED,
    STATE_RUNNING,
)

ROOT = Path(__file__).resolve().parent.parent
DB = cantools.database.load_file(str(ROOT / "firmware" / "protocol" / "rat_hil.dbc"))
AUTH = DB.get_message_by_name("RAT_AUTH")
EXTENDED, ERROR = 1 << 31, 1 << 30
KEY = bytes(range(1, 33))


def _segments(name: str, sender: str) -> list[Any]:
    segs = [
        m
        for m in DB.messages
        if m.dbc.attributes["RatMessage"].value == name and m.senders == [sender]
    ]
    return sorted(segs, key=lambda m: m.frame_id)


def record(frame_id: int, data: bytes) -> bytes:
    return struct.pack("<IB", frame_id, len(data)) + bytes(data).ljust(8, b"\0")


def encode(name: str, sender: str = "HOST", **fields: Any) -> list[tuple[int, bytes]]:
    """(identifier, data) of each segment of a logical message; arrays as lists."""
    flat: dict[str, Any] = {}
    for k, v in fields.items():
        if isinstance(v, (list, tuple, bytes)):
            flat.update({f"{k}_{i}": x for i, x in enumerate(v)})
        else:
            flat[k] = v
    out = []
    for m in _segments(name, sender):
        values = {s.name: flat.get(s.name, 0) for s in m.signals}
        out.append((m.frame_id, m.encode(values, strict=False)))
    return out


def records(name: str, sender: str = "HOST", **fields: Any) -> bytes:
    return b"".join(record(i, d) for i, d in encode(name, sender, **fields))


def auth(segments: list[tuple[int, bytes]], counter: int, key: bytes = KEY) -> bytes:
    """The RAT_AUTH record that follows a host message while paired (docs/can.md)."""
    h = hashlib.sha256(key)
    for frame_id, data in segments:
        h.update(struct.pack("<H", frame_id) + bytes(data).ljust(8, b"\0"))
    h.update(struct.pack("<I", counter))
    mac = struct.unpack("<I", h.digest()[:4])[0]
    return record(AUTH.frame_id, AUTH.encode({"counter": counter, "mac": mac}))


def signed(name: str, counter: int, key: bytes = KEY, **fields: Any) -> bytes:
    segs = encode(name, **fields)
    return b"".join(record(i, d) for i, d in segs) + auth(segs, counter, key)


def decode(tx: bytes) -> list[tuple[str, dict[str, Any]]]:
    """The firmware's records as logical messages (name, fields with arrays as lists)."""
    assert len(tx) % CAN_RECORD_LEN == 0
    out: list[tuple[str, dict[str, Any]]] = []
    parts: dict[str, Any] = {}
    for at in range(0, len(tx), CAN_RECORD_LEN):
        frame_id, dlc = struct.unpack_from("<IB", tx, at)
        m = DB.get_message_by_frame_id(frame_id)
        assert m.senders == ["FIRMWARE"] and dlc == m.length, m.name
        seg = m.dbc.attributes["RatSegment"].value
        if seg == 0:
            parts = {}
        parts.update(m.decode(tx[at + 5 : at + 5 + dlc], decode_choices=False))
        if seg == m.dbc.attributes["RatSegments"].value - 1:
            arrays: dict[str, list[Any]] = defaultdict(list)
            fields: dict[str, Any] = {}
            for k, v in parts.items():
                base, _, idx = k.rpartition("_")
                if base and idx.isdigit() and f"{base}_0" in parts:
                    arrays[base].append(v)
                else:
                    fields[k] = v
            fields.update(arrays)
            out.append((m.dbc.attributes["RatMessage"].value, fields))
    return out


def of(msgs: list[tuple[str, dict[str, Any]]], name: str) -> list[dict[str, Any]]:
    return [f for n, f in msgs if n == name]


def text(fields: dict[str, Any]) -> str:
    return bytes(fields["text"]).rstrip(b"\0").decode()


SAMPLE = {
    "vel": [0.25, -0.5, 0.0],
    "gyro": [0.0, 0.0, 0.125],
    "quat": [1, 0, 0, 0],
    "contact": 0b1011,
}


def fresh(**config: Any) -> Firmware:
    fw = Firmware(link="can", **config)
    fw.step(SAMPLE)  # the first heartbeat and status
    fw.tx()
    return fw


def test_link_is_chosen_and_only_while_disarmed() -> None:
    fw = Firmware(link="can")
    assert fw.link == "can"
    fw.step(SAMPLE)
    names = [n for n, _ in decode(fw.tx())]
    assert names == ["RAT_HEARTBEAT", "RAT_STATUS"]  # records, not MAVLink bytes
    fw.arm()
    assert fw.set_link("mavlink") == RESULT_DENIED
    fw.disarm()
    assert fw.set_link("mavlink") == RESULT_ACCEPTED and fw.link == "mavlink"
    with pytest.raises(ValueError):
        Firmware(link="usb")


def test_hello_info_config_arm_and_clusters() -> None:
    fw = fresh()
    assert fw.rx(records("RAT_HELLO", nonce=0xCAFE, protocol_version=PROTOCOL_VERSION)) == 1
    info = of(decode(fw.tx()), "RAT_INFO")
    assert len(info) == 1 and info[0]["nonce"] == info[0]["session_nonce"] == 0xCAFE
    assert info[0]["protocol_version"] == PROTOCOL_VERSION
    assert info[0]["capabilities"] == fw.capabilities and info[0]["servo_count"] == 8
    assert fw.session_open

    fw.rx(
        records(
            "RAT_CONFIG_SET",
            watchdog_ticks=20,
            n_step=4,
            obs_mode=1,
            lockstep=0,
            telemetry=1,
            hil=0,
            arm_slew_us=0,
        )
    )
    msgs = decode(fw.tx())
    assert of(msgs, "RAT_COMMAND_ACK")[0]["command"] == 0
    assert of(msgs, "RAT_COMMAND_ACK")[0]["result"] == RESULT_ACCEPTED
    cfg = of(msgs, "RAT_CONFIG")[0]
    got = (cfg["n_step"], cfg["obs_mode"], cfg["watchdog_ticks"], cfg["telemetry"])
    assert got == (4, 1, 20, 1)
    assert cfg["tick_hz"] == pytest.approx(60.0)

    fw.rx(records("RAT_COMMAND", command=CMD_ARM, param=0))
    msgs = decode(fw.tx())
    assert of(msgs, "RAT_COMMAND_ACK")[0]["result"] == RESULT_ACCEPTED
    assert text(of(msgs, "RAT_STATUSTEXT")[0]) == "armed"
    assert fw.state == STATE_ARMED

    action = [0.1, -0.1, 0.05, 0.0, 0.0, 0.0, 0.0, -0.05]
    for cid in (1, 2):
        assert fw.rx(records("RAT_ACTION", cluster_id=cid, action=action)) == 1
        for _ in range(4):
            fw.step(SAMPLE)
        msgs = decode(fw.tx())
        cs = of(msgs, "RAT_CLUSTER_STATE")
        assert len(cs) == 1 and cs[0]["cluster_id"] == cid and cs[0]["n_ticks"] == 4
        assert cs[0]["vel"] == [0.25, -0.5, 0.0] and cs[0]["contacts"] == 0b1011
        assert len(of(msgs, "RAT_TICK_TELEMETRY")) == 4  # telemetry on: one per tick
    assert fw.state == STATE_RUNNING
    assert fw.counters["rx_errors"] == fw.counters["rx_foreign"] == 0


def test_same_logical_messages_as_the_serial_link() -> None:
    """One script on both links: the firmware says the same things (the link only frames)."""
    codec = Codec()

    def run(link: str) -> list[tuple[str, dict[str, Any]]]:
        fw = Firmware(link=link, robot_id=7)
        if link == "can":
            send = [
                records("RAT_HELLO", nonce=5, protocol_version=PROTOCOL_VERSION),
                records("RAT_COMMAND", command=CMD_ARM),
                records("RAT_ACTION", cluster_id=1, action=[0.2] * 8),
                records("RAT_CALIB_GET", servo=3),
            ]
        else:
            send = [
                codec.pack("rat_hello", nonce=5, protocol_version=PROTOCOL_VERSION),
                codec.pack("rat_command", command=CMD_ARM, param=0),
                codec.pack("rat_action", cluster_id=1, action=[0.2] * 8),
                codec.pack("rat_calib_get", servo=3),
            ]
        out = b""
        for data in send:
            fw.rx(data)
            out += fw.tx()
        for _ in range(5):
            fw.step(SAMPLE)
            out += fw.tx()
        if link == "can":
            return decode(out)
        msgs = []
        for m in Codec(1, 1).feed(out):
            if m.get_type().startswith("RAT_"):
                d = m.to_dict()
                d.pop("mavpackettype")
                msgs.append((m.get_type(), d))
        return msgs

    can, serial = run("can"), run("mavlink")
    assert [n for n, _ in can] == [n for n, _ in serial]
    for (name, a), (_, b) in zip(can, serial, strict=True):
        if name == "RAT_INFO":
            a["policy_id"] = bytes(a["policy_id"]).rstrip(b"\0").decode()
        if name == "RAT_STATUSTEXT":
            a["text"] = text(a)
        if name == "RAT_STATUS":  # the links count their own frames differently
            continue
        for k, v in b.items():
            assert _bits(a[k]) == _bits(v), (name, k, a[k], v)


def _bits(v: Any) -> Any:
    """Floats as their float32 bits (the links carry float32 unchanged)."""
    if isinstance(v, list):
        return [_bits(x) for x in v]
    return struct.pack("<f", v) if isinstance(v, float) else v


def test_paired_good_auth_opens_bad_mac_replay_and_unsigned_are_refused() -> None:
    fw = fresh()
    fw.set_signing_key(KEY, 100)
    assert fw.paired and fw.signing_timestamp == 100
    # unsigned hello while paired: identified (RAT_INFO), no session, counted
    fw.rx(records("RAT_HELLO", nonce=1, protocol_version=PROTOCOL_VERSION))
    fw.step(SAMPLE)
    fw.step(SAMPLE)  # no RAT_AUTH within the partial-message timeout: unsigned
    info = of(decode(fw.tx()), "RAT_INFO")
    assert info and info[0]["session_nonce"] == 0 and not fw.session_open
    assert fw.counters["rx_unsigned"] == 1
    # a signed hello with the firmware's challenge (RAT_INFO.challenge) opens the session
    challenge = info[0]["challenge"]
    assert challenge == fw.challenge != 0
    fw.rx(signed("RAT_HELLO", 101, nonce=challenge, protocol_version=PROTOCOL_VERSION))
    assert fw.session_open and fw.signing_timestamp == 101
    assert of(decode(fw.tx()), "RAT_INFO")[0]["session_nonce"] == challenge
    assert fw.challenge != challenge  # used up
    # ARM with a wrong key: bad signature, refused
    fw.rx(signed("RAT_COMMAND", 102, key=bytes(32 * [7]), command=CMD_ARM))
    assert fw.counters["rx_bad_signature"] == 1 and fw.state == STATE_DISARMED
    # a replayed counter: refused
    arm = signed("RAT_COMMAND", 101, command=CMD_ARM)
    fw.rx(arm)
    assert fw.counters["rx_replayed"] == 1 and fw.state == STATE_DISARMED
    # an altered message after its MAC: bad signature
    segs = encode("RAT_COMMAND", command=CMD_ARM)
    mac = auth(segs, 103)
    fw.rx(records("RAT_COMMAND", command=CMD_CLEAR_FAULT) + mac)
    assert fw.counters["rx_bad_signature"] == 2
    # missing auth: the next host message arrives first -> the first is unsigned
    fw.rx(records("RAT_COMMAND", command=CMD_ARM))
    fw.rx(signed("RAT_HEARTBEAT", 104, node=1))
    assert fw.counters["rx_unsigned"] == 2 and fw.state == STATE_DISARMED
    # the right one acts
    fw.rx(signed("RAT_COMMAND", 105, command=CMD_ARM))
    assert fw.state == STATE_ARMED and fw.signing_timestamp == 105
    fw.tx()
    # the same frames again (a replay of the whole exchange) do nothing more
    fw.disarm()
    fw.rx(signed("RAT_HELLO", 101, nonce=challenge, protocol_version=PROTOCOL_VERSION))
    assert not fw.session_open and fw.counters["rx_replayed"] == 2  # a hello: counted only
    # a fresh counter but an old challenge: refused as well
    fw.rx(signed("RAT_HELLO", 106, nonce=challenge, protocol_version=PROTOCOL_VERSION))
    assert not fw.session_open and fw.counters["rx_replayed"] == 3
    # a stop needs no signature (it fails safe)
    fw.rx(signed("RAT_HELLO", 107, nonce=fw.challenge, protocol_version=PROTOCOL_VERSION))
    fw.rx(signed("RAT_COMMAND", 108, command=CMD_ARM))
    assert fw.state == STATE_ARMED
    fw.rx(records("RAT_COMMAND", command=CMD_DISARM))
    fw.step(SAMPLE)
    fw.step(SAMPLE)
    assert fw.state == STATE_DISARMED and fw.counters["unsigned_stops"] == 1
    # unpaired, RAT_AUTH frames are ignored
    fw.set_signing_key(bytes(32), 0)
    ignored = fw.counters["rx_ignored"]
    fw.rx(signed("RAT_HELLO", 1, nonce=9, protocol_version=PROTOCOL_VERSION))
    assert fw.session_open and fw.counters["rx_ignored"] == ignored + 1


def test_pairing_over_can_sets_the_counter() -> None:
    fw = fresh()
    fw.rx(records("RAT_SETUP_SIGNING", initial_timestamp=500, secret_key=list(KEY)))
    msgs = decode(fw.tx())
    assert of(msgs, "RAT_COMMAND_ACK")[0]["result"] == RESULT_ACCEPTED
    assert fw.paired and fw.take_signing_key() == (KEY, 500)
    fw.rx(signed("RAT_HELLO", 500, nonce=fw.challenge, protocol_version=PROTOCOL_VERSION))
    assert not fw.session_open and fw.counters["rx_replayed"] == 1  # not newer than 500
    fw.rx(signed("RAT_HELLO", 501, nonce=fw.challenge, protocol_version=PROTOCOL_VERSION))
    assert fw.session_open


def test_a_counter_far_ahead_is_refused_not_adopted() -> None:
    """Issue 26: one message with RAT_AUTH counter 0xFFFF0000 (the owner's key) is refused
    and counted, the newest counter stays, and the owner's next session works; after a power
    cycle a recorded hello (its challenge used up) opens nothing."""
    fw = fresh()
    fw.set_signing_key(KEY, 100)
    fw.set_entropy(1)
    fw.rx(signed("RAT_COMMAND", 0xFFFF0000, command=CMD_ARM))
    fw.rx(signed("RAT_HELLO", 0xFFFF0001, nonce=5, protocol_version=PROTOCOL_VERSION))
    assert fw.counters["rx_future"] == 2 and fw.signing_timestamp == 100
    texts = [bytes(m["text"]).rstrip(b"\0").decode() for m in of(decode(fw.tx()), "RAT_STATUSTEXT")]
    assert any("too new, robot at 100" in t for t in texts), texts
    hello = signed("RAT_HELLO", 101, nonce=fw.challenge, protocol_version=PROTOCOL_VERSION)
    fw.rx(hello)
    assert fw.session_open
    fw.rx(signed("RAT_COMMAND", 102, command=CMD_ARM))
    assert fw.state == STATE_ARMED
    # a power cycle that lost the stored counter: the recorded hello opens no session
    again = fresh()
    again.set_signing_key(KEY, 100)
    again.set_entropy(2)
    again.rx(hello + signed("RAT_COMMAND", 102, command=CMD_ARM))
    assert not again.session_open and again.state == STATE_DISARMED
    assert again.counters["rx_replayed"] == 1 and again.counters["no_session"] == 1
    # a hello with the challenge far ahead (the host's counter file was lost): fresh by it
    again.rx(
        signed("RAT_HELLO", 0xFFFF0000, nonce=again.challenge, protocol_version=PROTOCOL_VERSION)
    )
    assert again.session_open and again.signing_timestamp == 0xFFFF0000


def test_foreign_ids_and_error_frames_are_ignored() -> None:
    fw = fresh()
    fw.rx(records("RAT_HELLO", nonce=1, protocol_version=PROTOCOL_VERSION))
    fw.rx(records("RAT_COMMAND", command=CMD_ARM))
    fw.tx()
    before = fw.counters
    # another firmware's cluster state, the SITL's truth, an extended id, a low id
    junk = (
        records("RAT_CLUSTER_STATE", sender="FIRMWARE", cluster_id=3)
        + records("RAT_SITL_TRUTH", sender="SITL", cluster_id=3)
        + record(EXTENDED | 0x101, b"\1" * 8)
        + record(0x7F, b"\0")
    )
    fw.rx(junk)
    after = fw.counters
    assert after["rx_foreign"] - before["rx_foreign"] == 7 + 7 + 1 + 1
    # error frames and remote frames: ignored, nothing else moves
    fw.rx(record(ERROR | 0x101, b"\xff" * 8) + record((1 << 29) | 0x100, b""))
    end = fw.counters
    assert end["rx_ignored"] - after["rx_ignored"] == 2
    assert {k: v for k, v in end.items() if k != "rx_ignored"} == {
        k: v for k, v in after.items() if k != "rx_ignored"
    }
    assert fw.state == STATE_ARMED and fw.tx() == b""
    # none of it fed the watchdog: only the host's frames do
    for _ in range(15):  # the default watchdog: 15 frames
        fw.rx(junk)
        fw.step(SAMPLE)
    assert fw.state == STATE_DISARMED and fw.counters["watchdog_trips"] == 1


def test_out_of_order_segment_drops_the_message() -> None:
    fw = fresh()
    fw.rx(records("RAT_HELLO", nonce=1, protocol_version=PROTOCOL_VERSION))
    fw.rx(records("RAT_COMMAND", command=CMD_ARM))
    segs = [record(i, d) for i, d in encode("RAT_ACTION", cluster_id=1, action=[0.1] * 8)]
    assert len(segs) == 5
    errors = fw.counters["rx_errors"]
    assert fw.rx(segs[0] + segs[2] + segs[1] + segs[3] + segs[4]) == 0
    assert fw.counters["actions"] == 0 and fw.counters["rx_errors"] > errors
    # a segment repeated (a retransmission): dropped too
    assert fw.rx(segs[0] + segs[1] + segs[1] + segs[2] + segs[3] + segs[4]) == 0
    assert fw.counters["actions"] == 0
    # in order, split across rx calls at odd byte counts: taken
    data = b"".join(segs)
    assert fw.rx(data[:20]) + fw.rx(data[20:47]) + fw.rx(data[47:]) == 1
    assert fw.counters["actions"] == 1


def test_partial_message_times_out() -> None:
    fw = fresh()
    segs = [record(i, d) for i, d in encode("RAT_ACTION", cluster_id=1, action=[0.1] * 8)]
    fw.rx(b"".join(segs[:3]))
    fw.step(SAMPLE)
    assert fw.counters["rx_timeouts"] == 0
    fw.step(SAMPLE)
    assert fw.counters["rx_timeouts"] == 1
    fw.rx(b"".join(segs[3:]))  # the rest, too late: orphans
    assert fw.counters["actions"] == 0


def test_short_segment_is_an_error() -> None:
    fw = fresh()
    ((frame_id, data),) = encode("RAT_HELLO", nonce=1, protocol_version=PROTOCOL_VERSION)
    assert fw.rx(record(frame_id, data[:3])) == 0
    assert not fw.session_open and fw.counters["rx_errors"] == 1


def test_heartbeats_keep_the_watchdog_fed() -> None:
    fw = fresh(watchdog_ticks=15)
    fw.rx(records("RAT_HELLO", nonce=1, protocol_version=PROTOCOL_VERSION))
    fw.rx(records("RAT_COMMAND", command=CMD_ARM))
    for _ in range(60):
        fw.rx(records("RAT_HEARTBEAT", node=1))
        fw.step(SAMPLE)
    assert fw.state == STATE_ARMED
    for _ in range(15):
        fw.step(SAMPLE)
    assert fw.state == STATE_DISARMED and fw.counters["watchdog_trips"] == 1
    texts = [text(f) for f in of(decode(fw.tx()), "RAT_STATUSTEXT")]
    assert any(t.startswith("watchdog: no host frame for 15 ticks") for t in texts)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_random_records_keep_the_firmware_sane(seed: int) -> None:
    """Random frames (mostly host identifiers, any DLC, good and broken segments) and ticks:
    every frame the firmware sends decodes with the DBC and the servo pulses stay zero or
    within the servo's limits; afterwards a good hello still opens a session."""
    import numpy as np

    rng = np.random.default_rng(seed)
    fw = fresh()
    key_pairs = [
        encode("RAT_HELLO", nonce=1, protocol_version=PROTOCOL_VERSION),
        encode("RAT_COMMAND", command=CMD_ARM),
        encode("RAT_ACTION", cluster_id=1, action=[0.3] * 8),
    ]
    cal = servo_cal()
    for i in range(3000):
        r = rng.random()
        if r < 0.3:  # a valid message's segments, sometimes cut or shuffled
            segs = list(key_pairs[int(rng.integers(len(key_pairs)))])
            if rng.random() < 0.3:
                rng.shuffle(segs)
            data = b"".join(record(f, d) for f, d in segs[: int(rng.integers(1, len(segs) + 1))])
        else:
            frame_id = int(rng.choice([rng.integers(0x100, 0x180), rng.integers(0, 1 << 32)]))
            dlc = int(rng.integers(0, 10))
            data = struct.pack("<IB", frame_id, dlc) + rng.bytes(8)
        fw.rx(data)
        if i % 7 == 0:
            _, out = fw.step(SAMPLE)
            on = out.pulse_us[out.pulse_us > 0]
            assert ((on >= cal.min_us) & (on <= cal.max_us)).all()
        decode(fw.tx())  # every record sent is a DBC message of the firmware, DLC exact
    fw.step(SAMPLE)
    fw.step(SAMPLE)  # any partial message has timed out
    fw.tx()
    fw.rx(records("RAT_HELLO", nonce=77, protocol_version=PROTOCOL_VERSION))
    assert of(decode(fw.tx()), "RAT_INFO")[0]["session_nonce"] == 77


def test_foot_calibration_over_can_session_only_disarmed_only() -> None:
    """RAT_CALIB_FEET_SET (2 segments) through the CAN receive switch: refused without a
    session (NO_HANDSHAKE, unchanged), taken in it, read back with RAT_CALIB_GET 253 (NaN,
    a foot without a threshold, travels as itself), refused while armed."""
    import math

    fw = fresh()
    none = foot_calibration_hash([math.nan] * 4)
    th = [0.25, -0.125, 0.5, math.nan]
    fw.rx(records("RAT_CALIB_FEET_SET", threshold=th))
    (got,) = of(decode(fw.tx()), "RAT_CALIB_FEET")
    assert got["result"] == RESULT_NO_HANDSHAKE and got["foot_calibration_hash"] == none
    assert fw.foot_calibration_hash == none and fw.counters["no_session"] == 1
    fw.rx(records("RAT_HELLO", nonce=5, protocol_version=PROTOCOL_VERSION))
    fw.rx(records("RAT_CALIB_FEET_SET", threshold=th))
    (got,) = of(decode(fw.tx()), "RAT_CALIB_FEET")
    assert got["result"] == RESULT_ACCEPTED
    assert got["foot_calibration_hash"] == fw.foot_calibration_hash == foot_calibration_hash(th)
    assert got["threshold"][:3] == th[:3] and math.isnan(got["threshold"][3])
    fw.rx(records("RAT_CALIB_GET", servo=253))
    (got,) = of(decode(fw.tx()), "RAT_CALIB_FEET")
    assert got["foot_calibration_hash"] == foot_calibration_hash(th)
    fw.rx(records("RAT_COMMAND", command=CMD_ARM))
    fw.rx(records("RAT_CALIB_FEET_SET", threshold=[1.0] * 4))
    (got,) = of(decode(fw.tx()), "RAT_CALIB_FEET")
    assert fw.state == STATE_ARMED and got["result"] == RESULT_DENIED
    assert fw.foot_calibration_hash == foot_calibration_hash(th)
