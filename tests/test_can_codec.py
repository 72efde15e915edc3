"""CanCodec: every logical message round-trips through the DBC's frames (each sender's
layout), the same as through MAVLink; segment assembly, loss, reordering, expiry, error and
foreign frames; RAT_AUTH as docs/can.md specifies it (the MAC recomputed here by hand)."""

from __future__ import annotations

import dataclasses
import hashlib
import random
import struct

import numpy as np
import pytest

from rat_hil.link import messages as lm
from rat_hil.link.can_codec import FIRMWARE, HOST, SITL, CanCodec, layouts, load_dbc
from rat_hil.link.can_record import RECORD_LEN, Frame, frame_of
from rat_hil.link.codec import MavlinkCodec

LAYOUTS = layouts()


def sample(lay, seed: int):  # type: ignore[no-untyped-def]
    """A message of this layout with random values each signal can carry exactly."""
    rng = np.random.default_rng(seed)
    ints = random.Random(seed)  # (numpy's integers stop at int64; uint64 fields exist)
    sigs = {s.name: s for seg in lay.segments for s in seg.signals}
    fields = {}
    for f in dataclasses.fields(lay.cls):
        names = lay.signals.get(f.name)
        if names is None:
            continue  # from_sitl: not a payload field
        if f.name in lay.text_fields:
            n = int(rng.integers(0, len(names) + 1))
            fields[f.name] = "".join(chr(int(c)) for c in rng.integers(32, 127, n))
            continue
        vals = []
        for n in names:
            s = sigs[n]
            if s.is_float:
                v = float(rng.uniform(-1e3, 1e3))
                vals.append(float(np.float32(v)) if s.length == 32 else v)
            else:
                lo, hi = (
                    (-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1)
                    if s.is_signed
                    else (0, (1 << s.length) - 1)
                )
                vals.append(ints.randint(lo, hi))
        fields[f.name] = vals[0] if names == (f.name,) else tuple(vals)
    if lay.cls is lm.StatusText:
        fields["from_sitl"] = lay.sender == SITL
    return lay.cls(**fields)


def receiver_of(sender: str) -> CanCodec:
    return CanCodec(FIRMWARE if sender == HOST else HOST)


@pytest.mark.parametrize(
    "key",
    sorted(LAYOUTS, key=lambda k: (k[1], k[0].__name__)),
    ids=lambda k: f"{k[0].__name__}-{k[1]}",
)
def test_every_message_round_trips(key) -> None:  # type: ignore[no-untyped-def]
    lay = LAYOUTS[key]
    tx, rx = CanCodec(lay.sender), receiver_of(lay.sender)
    for seed in range(5):
        msg = sample(lay, seed)
        data = tx.encode(msg)
        assert len(data) == RECORD_LEN * len(lay.segments)
        assert [
            frame_of(data[i : i + RECORD_LEN]).can_id for i in range(0, len(data), RECORD_LEN)
        ] == list(lay.ids)
        assert rx.feed(data) == [msg]
    assert rx.stats.messages == 5 and rx.stats.rx_errors == 0


def test_every_logical_message_is_on_the_bus_and_mavlink_carries_the_same() -> None:
    carried = {cls for cls, _ in LAYOUTS}
    assert carried == set(lm.MESSAGE_TYPES)
    # the DBC's heartbeat and status text exist for both of their senders
    assert (lm.Heartbeat, HOST) in LAYOUTS and (lm.Heartbeat, FIRMWARE) in LAYOUTS
    assert (lm.StatusText, SITL) in LAYOUTS and (lm.StatusText, FIRMWARE) in LAYOUTS
    host_mav, fw_mav = MavlinkCodec(), MavlinkCodec(1, 1)
    for (cls, sender), lay in LAYOUTS.items():
        if cls is lm.StatusText and sender == SITL:
            continue  # MAVLink tells the SITL by its component id (tests/test_link_messages)
        msg = sample(lay, 7)
        a, b = (host_mav, fw_mav) if sender == HOST else (fw_mav, host_mav)
        assert b.feed(a.encode(msg)) == [msg], cls.__name__


def test_an_independent_cantools_reader_decodes_the_frames() -> None:
    db = load_dbc()
    msg = lm.Action(cluster_id=42, action=(0.5, -0.25, 0.0, 1.0, -1.0, 0.125, 0.75, -0.5))
    data = CanCodec(HOST).encode(msg)
    decoded = {}
    for i in range(0, len(data), RECORD_LEN):
        f = frame_of(data[i : i + RECORD_LEN])
        decoded.update(db.decode_message(f.can_id, f.data))
    assert decoded["cluster_id"] == 42
    assert tuple(decoded[f"action_{k}"] for k in range(8)) == msg.action


def _records(data: bytes) -> list[bytes]:
    return [data[i : i + RECORD_LEN] for i in range(0, len(data), RECORD_LEN)]


def _report(k: int) -> lm.ClusterReport:
    return lm.ClusterReport(
        cluster_id=k,
        tick=5 * k,
        vel=(0.5, 0.25, -1.0),
        gyro=(1.0, 2.0, 3.0),
        quat=(1.0, 0.0, 0.0, 0.0),
        flags=0,
        n_air=k % 5,
        contacts=k & 15,
        n_ticks=5,
    )


def test_lost_reordered_and_foreign_frames() -> None:
    fw, host = CanCodec(FIRMWARE), CanCodec(HOST)
    good = [_records(fw.encode(_report(k))) for k in range(6)]
    stream: list[bytes] = []
    stream += good[0]
    stream += good[1][:3]  # a lost tail: the next message's segment 0 restarts
    stream += good[2]
    stream += [good[3][0], good[3][2], good[3][1], *good[3][3:]]  # two segments swapped
    stream += [
        Frame(0x40, bytes(8), error=True).record(),  # an error frame (bus-off class)
        Frame(0x3FF, b"\x01").record(),  # an identifier outside the DBC
        Frame(0x200, bytes(8), extended=True).record(),  # an extended identifier
        Frame(0x200, remote=True, dlc=8).record(),  # a remote frame
        CanCodec(HOST).encode(lm.Command(command=3)),
    ]  # another host on the bus
    stream += good[4]
    stream += good[5][:1] + [good[5][1][:4] + bytes([3]) + good[5][1][5:]] + good[5][2:]  # short
    blob = b"".join(stream)
    got = []
    for i in range(0, len(blob), 7):  # records split over reads
        got += host.feed(blob[i : i + 7])
    assert [m.cluster_id for m in got] == [0, 2, 4]
    assert got[0] == _report(0)
    s = host.stats
    assert s.error_frames == 1 and s.foreign == 3 and s.not_for_us == 1
    assert s.rx_errors >= 3  # the lost tail, the swap, the short segment


def test_a_partial_message_expires() -> None:
    fw, host = CanCodec(FIRMWARE), CanCodec(HOST)
    recs = _records(fw.encode(_report(1)))
    assert host.feed(b"".join(recs[:4])) == [] and host.pending_segments() == 4
    host.expire(10.0)
    assert host.pending_segments() == 4  # not old yet
    host.expire(0.0)
    assert host.pending_segments() == 0 and host.stats.expired == 1
    assert host.feed(b"".join(recs[4:])) == []  # the tail alone is no message
    assert host.feed(fw.encode(_report(2))) == [_report(2)]


def test_signing_appends_rat_auth_with_the_specified_mac() -> None:
    key = bytes(range(32))
    host = CanCodec(HOST)
    host.setup_signing(key, counter=1000)
    msg = lm.Hello(nonce=0x12345678, protocol_version=1)
    recs = [frame_of(r) for r in _records(host.encode(msg))]
    db = load_dbc()
    auth = db.get_message_by_name("RAT_AUTH")
    assert [f.can_id for f in recs] == [
        db.get_message_by_name("RAT_HELLO_0").frame_id,
        auth.frame_id,
    ]
    counter, mac = struct.unpack("<II", recs[-1].data)
    assert counter == 1001
    blob = key + struct.pack("<H", recs[0].can_id) + recs[0].data.ljust(8, b"\0")
    expect = int.from_bytes(
        hashlib.sha256(blob + struct.pack("<I", counter)).digest()[:4], "little"
    )
    assert mac == expect
    again = [frame_of(r) for r in _records(host.encode(msg))]
    assert struct.unpack("<II", again[-1].data)[0] == 1002  # strictly increasing
    # the firmware end ignores RAT_AUTH as a message (it verifies it in C)
    fw = CanCodec(FIRMWARE)
    assert fw.feed(b"".join(f.record() for f in recs)) == [msg]
    assert fw.stats.auth_frames == 1
    host.setup_signing(key, counter=5)  # never goes back
    assert struct.unpack("<II", frame_of(_records(host.encode(msg))[-1]).data)[0] == 1003


def test_auth_counters_never_repeat_across_codecs(tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    from rat_hil.link import keys

    monkeypatch.setenv(keys.DATA_DIR_ENV, str(tmp_path))
    monkeypatch.setattr(keys, "AUTH_COUNTER_BLOCK", 4)
    key = bytes(range(1, 33))
    msg = lm.Heartbeat(tick=1, node=1)

    def counters(codec: CanCodec, n: int) -> list[int]:
        return [
            struct.unpack("<I", frame_of(_records(codec.encode(msg))[-1]).data[:4])[0]
            for _ in range(n)
        ]

    a = CanCodec()
    a.setup_signing(key)
    first = counters(a, 10)  # crosses two reservations
    assert first == list(range(first[0], first[0] + 10))
    b = CanCodec()  # another run of the host with the same key
    b.setup_signing(key)
    assert counters(b, 1)[0] > first[-1]
    other = CanCodec()  # another key: its own counter
    other.setup_signing(bytes(32))
    assert counters(other, 1) == [1]
