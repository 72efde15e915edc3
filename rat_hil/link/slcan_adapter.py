"""The adapter side of the Lawicel (slcan) serial protocol, as the SITL exposes it on a pty.

A host uses python-can's real "slcan" interface (rat_hil.link.can_transport) on the pty; this
answers what that interface sends, as a USB-CAN adapter (CANable, CANUSB, CAN232) does:

    Sn / sxxyy   bit rate (S0..S8 = 10k..1M, S9 = 83.3k; BTR registers), channel closed only
    O / L / C    open (L: listen only) and close the channel
    t/T/r/R      transmit a standard/extended data/remote frame (open, not listen only):
                 "z\\r" / "Z\\r", the frame goes onto the bus
    F            status flags "Fxx\\r" (read clears them)
    V / N        version "Vhhss\\r" / serial number "Nxxxx\\r"
    Zn           timestamps off/on: received frames end with 4 hex digits of milliseconds
    Mxxxxxxxx / mxxxxxxxx  acceptance code / mask: acknowledged, everything is received
    anything else, or a command in the wrong channel state: BEL (0x07)

Bus side: frames are 13-byte records (rat_hil.link.can_record), what the firmware core's CAN
link reads and writes. Frames from the bus reach the host only while the channel is open. An
error frame on the bus cannot be sent over slcan: it sets the bus-error status flag (F), as on
a real adapter, and is counted. bus_off (fault injection) stops all traffic both ways.
"""

from __future__ import annotations

import struct
import time
from dataclasses import dataclass, field

from rat_hil.link.can_record import (
    FLAG_ERROR,
    FLAG_EXTENDED,
    FLAG_REMOTE,
    RECORD_LEN,
    STD_ID_MASK,
    Frame,
    frame_of,
)

OK = b"\r"
ERROR = b"\x07"
#: S0..S9 -> bit/s (the Lawicel table; S9 is the 83.3 kbit/s extension python-can sends)
BITRATES = {
    0: 10_000,
    1: 20_000,
    2: 50_000,
    3: 100_000,
    4: 125_000,
    5: 250_000,
    6: 500_000,
    7: 750_000,
    8: 1_000_000,
    9: 83_300,
}
#: status flag bits of the F command (SJA1000-based adapters)
STATUS_RX_FULL = 0x01
STATUS_TX_FULL = 0x02
STATUS_ERROR_WARNING = 0x04
STATUS_OVERRUN = 0x08
STATUS_ERROR_PASSIVE = 0x20
STATUS_ARBITRATION_LOST = 0x40
STATUS_BUS_ERROR = 0x80
_RECORD = struct.Struct("<IB8s")
#: record identifier bits that make a frame other than a standard data frame
_NOT_PLAIN = (FLAG_ERROR | FLAG_EXTENDED | FLAG_REMOTE) | ~STD_ID_MASK & 0xFFFFFFFF
#: longest command line a Lawicel adapter takes (T + 8 id + 1 dlc + 16 data, with margin)
_MAX_LINE = 64


@dataclass
class AdapterStats:
    to_bus: int = 0  # frames the host transmitted
    to_host: int = 0  # frames from the bus passed to the host
    dropped_closed: int = 0  # bus frames while the channel was closed (or bus off)
    error_frames: int = 0  # error frames seen on the bus (status flag, not forwarded)
    bad_commands: int = 0  # lines answered with BEL
    commands: dict[str, int] = field(default_factory=dict)


class SlcanAdapter:
    """One Lawicel adapter: host bytes in -> (replies, records onto the bus); records from the
    bus -> ASCII lines to the host. No I/O: the SITL moves the bytes."""

    def __init__(
        self, *, serial_number: str = "RATS", hw_version: int = 1, sw_version: int = 1
    ) -> None:
        self.serial_number = serial_number
        self.version = f"{hw_version:02d}{sw_version:02d}"
        self.is_open = False
        self.listen_only = False
        self.bitrate: int | None = None  # None until S/s (a real adapter's default varies)
        self.btr: str | None = None
        self.timestamps = False
        self.bus_off = False
        self.status = 0
        self.stats = AdapterStats()
        self._line = bytearray()
        self._t0 = time.monotonic()

    # -- host -> adapter ------------------------------------------------------------------
    def from_host(self, data: bytes) -> tuple[bytes, bytes]:
        """Feed host bytes; returns (reply bytes for the host, records for the bus)."""
        replies = bytearray()
        records = bytearray()
        for byte in data:
            if byte == 0x0D:  # CR ends a command
                line, self._line = bytes(self._line), bytearray()
                reply, record = self._command(line)
                replies += reply
                records += record
            elif byte == 0x0A:  # LF after CR from a terminal: ignored
                continue
            else:
                self._line.append(byte)
                if len(self._line) > _MAX_LINE:  # runaway line: drop it, as a UART buffer would
                    self._line.clear()
                    self.stats.bad_commands += 1
                    replies += ERROR
        return bytes(replies), bytes(records)

    def _command(self, line: bytes) -> tuple[bytes, bytes]:
        try:
            text = line.decode("ascii")
        except UnicodeDecodeError:
            return self._bad(), b""
        if not text:
            return OK, b""  # an empty command (python-can sends one for "no data bitrate")
        cmd, arg = text[0], text[1:]
        self.stats.commands[cmd] = self.stats.commands.get(cmd, 0) + 1
        if cmd in "tTrR":
            return self._transmit(cmd, arg)
        if cmd == "S":
            if self.is_open or len(arg) != 1 or not arg.isdigit() or int(arg) not in BITRATES:
                return self._bad(), b""
            self.bitrate, self.btr = BITRATES[int(arg)], None
            return OK, b""
        if cmd == "s":
            if self.is_open or len(arg) != 4 or not _is_hex(arg):
                return self._bad(), b""
            self.btr, self.bitrate = arg.upper(), None
            return OK, b""
        if cmd in "OL":
            if self.is_open or arg:
                return self._bad(), b""
            self.is_open, self.listen_only = True, cmd == "L"
            return OK, b""
        if cmd == "C":
            if not self.is_open or arg:
                return self._bad(), b""
            self.is_open = False
            return OK, b""
        if cmd == "F":
            if not self.is_open:
                return self._bad(), b""
            flags, self.status = self.status, 0
            return f"F{flags:02X}\r".encode(), b""
        if cmd == "V" and not arg:
            return f"V{self.version}\r".encode(), b""
        if cmd == "N" and not arg:
            return f"N{self.serial_number}\r".encode(), b""
        if cmd == "Z":
            if self.is_open or arg not in ("0", "1"):
                return self._bad(), b""
            self.timestamps = arg == "1"
            return OK, b""
        if cmd in "Mm":
            if self.is_open or len(arg) != 8 or not _is_hex(arg):
                return self._bad(), b""
            return OK, b""
        return self._bad(), b""

    def _bad(self) -> bytes:
        self.stats.bad_commands += 1
        return ERROR

    def _transmit(self, cmd: str, arg: str) -> tuple[bytes, bytes]:
        extended = cmd in "TR"
        n_id = 8 if extended else 3
        if not self.is_open or self.listen_only or len(arg) < n_id + 1:
            return self._bad(), b""
        ident, dlc_text, data_hex = arg[:n_id], arg[n_id], arg[n_id + 1 :]
        if not _is_hex(ident) or not dlc_text.isdigit() or int(dlc_text) > 8:
            return self._bad(), b""
        can_id, dlc = int(ident, 16), int(dlc_text)
        remote = cmd in "rR"
        if (remote and data_hex) or (
            not remote and (len(data_hex) != 2 * dlc or (data_hex and not _is_hex(data_hex)))
        ):
            return self._bad(), b""
        try:
            frame = Frame(
                can_id,
                b"" if remote else bytes.fromhex(data_hex),
                extended=extended,
                remote=remote,
                dlc=dlc,
            )
            record = frame.record()
        except ValueError:  # an identifier out of range
            return self._bad(), b""
        ack = b"Z\r" if extended else b"z\r"
        if self.bus_off:
            self.status |= STATUS_BUS_ERROR | STATUS_TX_FULL
            return ack, b""  # queued in the adapter, never on the bus
        self.stats.to_bus += 1
        return ack, record

    # -- bus -> host ----------------------------------------------------------------------
    def to_host(self, records: bytes) -> bytes:
        """ASCII lines for the whole records in `records` (the caller keeps records whole)."""
        if len(records) % RECORD_LEN:
            raise ValueError(f"to_host got {len(records)} bytes: not whole 13-byte records")
        out = bytearray()
        plain = self.is_open and not self.bus_off and not self.timestamps
        for word, dlc, data in _RECORD.iter_unpack(records):
            if plain and not word & _NOT_PLAIN and dlc <= 8:  # the common case, fast
                out += b"t%03X%d%s\r" % (word, dlc, data[:dlc].hex().upper().encode())
                self.stats.to_host += 1
            else:
                out += self.frame_line(frame_of(_RECORD.pack(word, dlc, data)))
        return bytes(out)

    def frame_line(self, f: Frame) -> bytes:
        """The line the host receives for one bus frame (b"" if it does not get it)."""
        if f.error:
            self.stats.error_frames += 1
            self.status |= STATUS_BUS_ERROR
            return b""
        if not self.is_open or self.bus_off:
            self.stats.dropped_closed += 1
            return b""
        if f.extended:
            head = f"{'R' if f.remote else 'T'}{f.can_id:08X}{f.length:d}"
        else:
            head = f"{'r' if f.remote else 't'}{f.can_id:03X}{f.length:d}"
        body = "" if f.remote else f.data.hex().upper()
        stamp = (
            f"{int((time.monotonic() - self._t0) * 1000) % 60000:04X}" if self.timestamps else ""
        )
        self.stats.to_host += 1
        return f"{head}{body}{stamp}\r".encode()


def _is_hex(text: str) -> bool:
    return all(c in "0123456789abcdefABCDEF" for c in text)
