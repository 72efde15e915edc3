"""The SITL's slcan adapter against python-can's real "slcan" interface on a pty, and
CanTransport (slcan://) over it: what python-can sends is answered as an adapter does, frames
cross both ways as 13-byte records."""

from __future__ import annotations

import os
import select
import threading
import time
import tty
from collections.abc import Iterator

import can
import pytest

from rat_hil.link.can_record import RECORD_LEN, Frame, frame_of
from rat_hil.link.can_transport import CanTransport
from rat_hil.link.slcan_adapter import STATUS_BUS_ERROR, SlcanAdapter
from rat_hil.link.transport import transport_for

pytestmark = pytest.mark.timeout(60)


class PtyAdapter:
    """An SlcanAdapter on a pty master, pumped by a thread; bus frames the host sends are
    collected in `bus` (records), and send_to_host() puts frames onto the host's side."""

    def __init__(self) -> None:
        self.adapter = SlcanAdapter()
        master, slave = os.openpty()
        tty.setraw(master)
        tty.setraw(slave)
        self.master, self.slave = master, slave
        self.path = os.ttyname(slave)
        self.bus: list[bytes] = []
        self.raw: bytearray = bytearray()  # every byte the host wrote
        self._lock = threading.Lock()
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop:
            r, _, _ = select.select([self.master], [], [], 0.02)
            if not r:
                continue
            try:
                data = os.read(self.master, 4096)
            except OSError:
                return
            with self._lock:
                self.raw += data
                replies, records = self.adapter.from_host(data)
                self.bus += [
                    records[i : i + RECORD_LEN] for i in range(0, len(records), RECORD_LEN)
                ]
            if replies:
                os.write(self.master, replies)

    def send_to_host(self, *frames: Frame) -> None:
        with self._lock:
            lines = self.adapter.to_host(b"".join(f.record() for f in frames))
        if lines:
            os.write(self.master, lines)

    def wait_bus(self, n: int, timeout_s: float = 2.0) -> list[Frame]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if len(self.bus) >= n:
                    return [frame_of(r) for r in self.bus]
            time.sleep(0.005)
        raise TimeoutError(f"{len(self.bus)} of {n} frames reached the bus")

    def wait_until(self, cond, timeout_s: float = 2.0) -> None:  # type: ignore[no-untyped-def]
        deadline = time.monotonic() + timeout_s
        while not cond(self.adapter):
            if time.monotonic() > deadline:
                raise TimeoutError("the adapter did not get there")
            time.sleep(0.005)

    def close(self) -> None:
        self._stop = True
        self._thread.join(1.0)
        for fd in (self.master, self.slave):
            os.close(fd)


@pytest.fixture()
def pty_adapter() -> Iterator[PtyAdapter]:
    a = PtyAdapter()
    yield a
    a.close()


def test_python_can_opens_sets_the_bitrate_and_closes(pty_adapter: PtyAdapter) -> None:
    bus = can.Bus(
        interface="slcan", channel=pty_adapter.path, bitrate=1_000_000, sleep_after_open=0
    )
    try:
        assert bus.get_version(1.0) == (1, 1)  # (after S and O: the adapter answered those)
        assert bus.get_serial_number(1.0) == "RATS"
        a = pty_adapter.adapter
        assert a.is_open and not a.listen_only and a.bitrate == 1_000_000
        assert a.stats.commands["S"] == 1 and a.stats.commands["O"] >= 1
    finally:
        bus.shutdown()
    pty_adapter.wait_until(lambda a: not a.is_open)  # shutdown sent C


def test_frames_cross_both_ways(pty_adapter: PtyAdapter) -> None:
    bus = can.Bus(interface="slcan", channel=pty_adapter.path, bitrate=500_000, sleep_after_open=0)
    try:
        sent = [
            can.Message(arbitration_id=0x123, data=bytes(range(8)), is_extended_id=False),
            can.Message(arbitration_id=0x100, data=b"", is_extended_id=False),
            can.Message(arbitration_id=0x1ABCDE0F, data=b"\xff\x00\x7f", is_extended_id=True),
            can.Message(arbitration_id=0x17F, is_remote_frame=True, dlc=4, is_extended_id=False),
        ]
        for m in sent:
            bus.send(m)
        got = pty_adapter.wait_bus(len(sent))
        assert [(f.can_id, f.data, f.extended, f.remote, f.length) for f in got] == [
            (0x123, bytes(range(8)), False, False, 8),
            (0x100, b"", False, False, 0),
            (0x1ABCDE0F, b"\xff\x00\x7f", True, False, 3),
            (0x17F, b"", False, True, 4),
        ]
        assert pty_adapter.raw.count(b"t123") == 1  # the real wire format went over the pty
        back = [
            Frame(0x200, b"\x01\x02"),
            Frame(0x2FF, bytes(8)),
            Frame(0x1FFFFFFF, b"\xaa", extended=True),
            Frame(0x210, remote=True, dlc=2),
        ]
        pty_adapter.adapter.timestamps = True  # python-can ignores the timestamp digits
        pty_adapter.send_to_host(*back)
        recv = [bus.recv(1.0) for _ in back]
        assert all(m is not None for m in recv)
        assert [
            (m.arbitration_id, bytes(m.data), m.is_extended_id, m.is_remote_frame) for m in recv
        ] == [
            (0x200, b"\x01\x02", False, False),
            (0x2FF, bytes(8), False, False),
            (0x1FFFFFFF, b"\xaa", True, False),
            (0x210, b"", False, True),
        ]
    finally:
        bus.shutdown()


def test_the_adapter_refuses_what_an_adapter_refuses() -> None:
    a = SlcanAdapter()
    assert a.from_host(b"t1231AA\r") == (b"\x07", b"")  # channel closed
    assert a.from_host(b"S6\rO\r") == (b"\r\r", b"")
    assert a.bitrate == 500_000 and a.is_open
    assert a.from_host(b"S8\r")[0] == b"\x07"  # no bit rate change while open
    assert a.from_host(b"t12312\r")[0] == b"\x07"  # dlc 2, one data digit
    assert a.from_host(b"t1231AA\r") == (b"z\r", Frame(0x123, b"\xaa").record())
    assert a.from_host(b"tG001AA\r")[0] == b"\x07"  # not hex
    assert a.from_host(b"t1239\r")[0] == b"\x07"  # dlc 9
    assert a.from_host(b"X\r")[0] == b"\x07"  # unknown command
    # an error frame on the bus is no slcan line: it sets the bus-error flag, which F reads
    assert a.to_host(Frame(0, error=True).record()) == b""
    assert a.from_host(b"F\r")[0] == f"F{STATUS_BUS_ERROR:02X}\r".encode()
    assert a.from_host(b"F\r")[0] == b"F00\r"  # read clears
    a.bus_off = True  # nothing crosses while bus off
    assert a.from_host(b"t1231AA\r") == (b"z\r", b"")
    assert a.to_host(Frame(0x200, b"\x01").record()) == b""
    assert a.stats.dropped_closed == 1


def test_eleven_bit_identifiers_are_checked() -> None:
    a = SlcanAdapter()
    a.from_host(b"O\r")
    # "t800": 3 hex digits can say 0x800..0xFFF, which a standard identifier cannot hold
    assert a.from_host(b"t8001AA\r")[0] == b"\x07"
    assert a.from_host(b"t7FF1AA\r")[0] == b"z\r"


def test_can_transport_over_the_adapter(pty_adapter: PtyAdapter) -> None:
    t = transport_for(f"slcan://{pty_adapter.path}?bitrate=1000000")
    assert isinstance(t, CanTransport) and t.bitrate == 1_000_000 and not t.is_open
    t.open()
    try:
        pty_adapter.wait_until(lambda a: a.is_open)
        assert pty_adapter.adapter.bitrate == 1_000_000
        records = Frame(0x101, b"\x10\x20").record() + Frame(0x17F, bytes(range(8))).record()
        t.write(records[:5])  # a write may end inside a record
        t.write(records[5:])
        got = pty_adapter.wait_bus(2)
        assert b"".join(f.record() for f in got) == records
        pty_adapter.send_to_host(Frame(0x200, b"\x01"), Frame(0x201, b"\x02\x03"))
        data = b""
        deadline = time.monotonic() + 2
        while len(data) < 2 * RECORD_LEN and time.monotonic() < deadline:
            data += t.read(0.2)
        assert data == Frame(0x200, b"\x01").record() + Frame(0x201, b"\x02\x03").record()
        assert t.read(0.05) == b""  # bounded wait on a quiet bus
        assert t.frames_out == 2 and t.frames_in == 2
    finally:
        t.close()
    t.close()  # idempotent


def test_the_sitl_bus_reaches_every_node_and_the_firmware() -> None:
    from rat_hil.link import messages as lm
    from rat_hil.link.can_codec import FIRMWARE, CanCodec
    from rat_hil.sim.sitl.can import BUS_OFF_ERROR_FRAMES, SitlCanBus

    bus = SitlCanBus(nodes=2)
    for k in (0, 1):
        bus.from_node(k, b"S6\rO\r")
        assert bus.take(k) == b"\r\r"
    to_fw = bus.from_node(1, b"t3FF1AA\r")  # a foreign node's frame: firmware and host see it
    assert to_fw == Frame(0x3FF, b"\xaa").record()
    assert bus.take(1) == b"z\r" and bus.take(0) == b"t3FF1AA\r"
    info = lm.Info(
        nonce=1,
        firmware_version=2,
        robot_id=3,
        capabilities=4,
        calibration_hash=5,
        tick_hz=60.0,
        protocol_version=1,
        watchdog_ticks=15,
        servo_count=8,
        n_step=5,
        obs_mode=0,
        state=0,
    )
    fw = CanCodec(FIRMWARE)
    info_records, beat_records = fw.encode(info), fw.encode(lm.Heartbeat(tick=1, node=2))
    assert bus.from_firmware(info_records)  # a handshake answer: the SITL adds its scene
    assert not bus.from_firmware(beat_records)
    lines = bus.take(0)
    # one slcan line per frame the firmware sent: Info's segments and the heartbeat
    frames = (len(info_records) + len(beat_records)) // RECORD_LEN
    assert frames >= 3 and lines == bus.take(1) and lines.count(b"\r") == frames
    bus.sitl_message(lm.StatusText(tick=0, severity=6, text="sitl scene plane", from_sitl=True))
    host = CanCodec()
    text = bus.take(0)
    recs = b"".join(
        Frame(int(line[1:4], 16), bytes.fromhex(line[5 : 5 + 2 * int(line[4:5])].decode())).record()
        for line in text.split(b"\r")
        if line
    )
    assert host.feed(recs) == [
        lm.StatusText(tick=0, severity=6, text="sitl scene plane", from_sitl=True)
    ]
    errors = bus.start_bus_off()
    assert len(errors) == 13 * BUS_OFF_ERROR_FRAMES and bus.bus_off
    bus.take(0)
    assert bus.from_node(0, b"t1011AA\r") == b"" and bus.take(0) == b"z\r"  # nothing crosses
    assert not bus.from_firmware(fw.encode(info)) and bus.take(0) == b""
