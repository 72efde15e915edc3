"""The SITL's CAN bus (`rat-hil sitl --can`): the firmware's CAN link, the SITL's own frames
(truth, scene text) and Lawicel adapters on ptys, one virtual bus (docs/can.md).

Node 0 is the host's adapter on the SITL's pty; --can-node PATH adds more (another host, a
foreign node, an independent reader): as on a real bus every frame reaches every other node
and the firmware. The firmware takes host-range frames only and counts the rest; a frame is
delivered whole and in order (no bit timing: the bus load is computed, docs/results/can.md).
"""

from __future__ import annotations

import contextlib
import errno
import os
import time
import tty

from rat_hil.link import messages as lm
from rat_hil.link.can_codec import FIRMWARE, SITL, CanCodec, layouts
from rat_hil.link.can_record import RECORD_LEN, Frame, RecordBuffer
from rat_hil.link.slcan_adapter import SlcanAdapter
from rat_hil.sim.sitl.pty_link import PtyLink

#: bytes a node's output may hold before the oldest are dropped (a node that does not read)
_NODE_BUFFER = 1 << 16
#: a bus-off episode (SIGUSR2 to `rat-hil sitl --can`): error frames, then nothing crosses
#: the bus for this long (a controller's recovery takes 128 x 11 recessive bits once the
#: fault is gone; the fault, a short or a missing terminator, lasts this long)
BUS_OFF_S = 1.0
BUS_OFF_ERROR_FRAMES = 32  # transmit error counter +8 per error: 256 is bus off


class SitlCanBus:
    """Adapters (nodes), the firmware and the SITL's frames on one bus. No I/O."""

    def __init__(self, nodes: int = 1) -> None:
        self.adapters = [SlcanAdapter(serial_number=f"RAT{k}") for k in range(nodes)]
        self.out = [bytearray() for _ in range(nodes)]
        self.dropped = [0] * nodes
        self.codec = CanCodec(SITL)
        self._info_id = layouts()[(lm.Info, FIRMWARE)].ids[0]
        self._from_fw = RecordBuffer()
        self.bus_off_s = BUS_OFF_S
        self._off_until = 0.0
        self.bus_off_episodes = 0
        self.frames = 0  # frames that crossed the bus

    @property
    def bus_off(self) -> bool:
        return time.monotonic() < self._off_until

    def start_bus_off(self) -> bytes:
        """Fault injection: error frames, then bus off for bus_off_s; returns the error
        frames' records for the firmware (the nodes' adapters flag them: F)."""
        records = b"".join(self.error_frame() for _ in range(BUS_OFF_ERROR_FRAMES))
        self._off_until = time.monotonic() + self.bus_off_s
        self.bus_off_episodes += 1
        return records

    def add_node(self) -> int:
        self.adapters.append(SlcanAdapter(serial_number=f"RAT{len(self.adapters)}"))
        self.out.append(bytearray())
        self.dropped.append(0)
        return len(self.adapters) - 1

    def _send(self, data: bytes, k: int) -> None:
        out = self.out[k]
        out += data
        if len(out) > _NODE_BUFFER:
            cut = len(out) - _NODE_BUFFER
            self.dropped[k] += cut
            del out[:cut]

    def _broadcast(self, records: bytes, skip: int | None = None) -> None:
        if not records:
            return
        self.frames += len(records) // RECORD_LEN
        for k, a in enumerate(self.adapters):
            if k != skip:
                line = a.to_host(records)
                if line:
                    self._send(line, k)

    def from_node(self, k: int, data: bytes) -> bytes:
        """Bytes node k's host wrote; returns the records for the firmware."""
        reply, records = self.adapters[k].from_host(data)
        if reply:
            self._send(reply, k)
        if self.bus_off:
            return b""
        self._broadcast(records, skip=k)
        return records

    def from_firmware(self, records: bytes) -> bool:
        """The firmware's records onto the bus; True if they carry a RAT_INFO (a handshake)."""
        recs = self._from_fw.feed(records)
        if self.bus_off or not recs:
            return False
        self._broadcast(b"".join(recs))
        return any(int.from_bytes(r[:4], "little") == self._info_id for r in recs)

    def sitl_message(self, msg: lm.Message) -> None:
        """One of the SITL's own messages (truth, scene text) onto the bus."""
        if not self.bus_off:
            self._broadcast(self.codec.encode(msg))

    def error_frame(self) -> bytes:
        """Fault injection: an error frame on the bus; returns its record for the firmware."""
        record = Frame(0, b"", error=True).record()
        self._broadcast(record)
        return record

    def take(self, k: int) -> bytes:
        data, self.out[k] = bytes(self.out[k]), bytearray()
        return data

    def put_back(self, k: int, data: bytes) -> None:
        """What a node's pty did not take (kept in order before anything newer)."""
        self.out[k][:0] = data


class NodePty:
    """An extra bus node's pty (--can-node PATH: a symlink to it), pumped by the SITL loop."""

    def __init__(self, bus: SitlCanBus, link: str | None = None) -> None:
        self.bus = bus
        self.index = bus.add_node()
        master, slave = os.openpty()
        tty.setraw(master)
        tty.setraw(slave)
        os.set_blocking(master, False)
        self.master: int | None = master
        self.slave: int | None = slave
        self.path = os.ttyname(slave)
        self.link: PtyLink | None = None
        if link is not None:
            self.link = PtyLink.make(link, self.path, "--can-node")

    def read(self) -> bytes:
        """Records for the firmware from what this node's host wrote."""
        if self.master is None:
            return b""
        try:
            data = os.read(self.master, 65536)
        except BlockingIOError:
            return b""
        except OSError as exc:
            if exc.errno in (errno.EIO, errno.EBADF):
                return b""  # nobody has the node's port open
            raise
        return self.bus.from_node(self.index, data) if data else b""

    def pump(self) -> None:
        data = self.bus.take(self.index)
        if not data or self.master is None:
            return
        try:
            n = os.write(self.master, data)
        except BlockingIOError:
            n = 0
        except OSError:
            return  # closed: the bytes go
        if n < len(data):
            self.bus.put_back(self.index, data[n:])

    def close(self) -> None:
        if self.link is not None:  # before the pty closes, and only if still ours (PtyLink)
            with contextlib.suppress(OSError):
                self.link.remove()
            self.link = None
        for fd in (self.master, self.slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self.master = self.slave = None
