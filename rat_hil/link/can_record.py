"""The 13-byte CAN frame record (docs/can.md, "Frame record").

Between a CAN transport and the CAN codec (host), and between the firmware core's byte rings
and its CAN port (or the SITL's slcan adapter), one CAN frame is one record: identifier u32
little-endian (bit 31 extended identifier, bit 30 error frame, bit 29 remote frame), dlc u8,
data[8] zero padded. So both links keep byte-based interfaces (Transport, LinkCodec, ratfw_rx).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

RECORD_LEN = 13
FLAG_EXTENDED = 1 << 31
FLAG_ERROR = 1 << 30
FLAG_REMOTE = 1 << 29
#: the identifier bits (29 for an extended identifier, 11 for a standard one)
ID_MASK = (1 << 29) - 1
STD_ID_MASK = (1 << 11) - 1
_FMT = struct.Struct("<IB8s")


@dataclass(frozen=True)
class Frame:
    """One classic CAN frame as the link sees it."""

    can_id: int
    data: bytes = b""
    extended: bool = False
    error: bool = False
    remote: bool = False
    dlc: int | None = None  # None: len(data) (a remote frame has a dlc and no data)

    @property
    def length(self) -> int:
        return len(self.data) if self.dlc is None else int(self.dlc)

    def record(self) -> bytes:
        """The 13-byte record of this frame."""
        if len(self.data) > 8 or not 0 <= self.length <= 8:
            raise ValueError(f"a classic CAN frame carries 0..8 bytes, got {self.length}")
        # an error frame's identifier is its error class (socketcan's CAN_ERR_* bits)
        limit = ID_MASK if self.extended or self.error else STD_ID_MASK
        if not 0 <= self.can_id <= limit:
            raise ValueError(
                f"CAN identifier {self.can_id:#x} does not fit "
                f"{'29' if self.extended else '11'} bits"
            )
        word = (
            self.can_id
            | (FLAG_EXTENDED if self.extended else 0)
            | (FLAG_ERROR if self.error else 0)
            | (FLAG_REMOTE if self.remote else 0)
        )
        return _FMT.pack(word, self.length, bytes(self.data).ljust(8, b"\0"))


def frame_of(record: bytes | memoryview) -> Frame:
    """The frame of one 13-byte record (ValueError if its dlc is not 0..8)."""
    word, dlc, data = _FMT.unpack(bytes(record))
    if dlc > 8:
        raise ValueError(f"CAN frame record with dlc {dlc}")
    remote = bool(word & FLAG_REMOTE)
    return Frame(
        can_id=word & ID_MASK,
        data=b"" if remote else data[:dlc],
        extended=bool(word & FLAG_EXTENDED),
        error=bool(word & FLAG_ERROR),
        remote=remote,
        dlc=dlc,
    )


class RecordBuffer:
    """Splits a byte stream into records (a read may end inside one)."""

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[bytes]:
        self._buf += data
        n = len(self._buf) - len(self._buf) % RECORD_LEN
        out = [bytes(self._buf[i : i + RECORD_LEN]) for i in range(0, n, RECORD_LEN)]
        del self._buf[:n]
        return out

    def pending(self) -> int:
        return len(self._buf)

    def clear(self) -> None:
        self._buf.clear()
