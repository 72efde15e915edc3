"""CanTransport: the link's Transport over a python-can bus (issue 13, docs/can.md).

The bytes it reads and writes are 13-byte frame records (rat_hil.link.can_record): one per CAN
frame, so the CAN codec (can_codec.py) sits on the same byte interface as the MAVLink one.
python-can does the bus: its "slcan" interface (a Lawicel serial adapter, or the SITL's on a
pty) and "socketcan" (Linux can0, vcan0). Error frames the bus reports become records with
the error bit (counted here; the codec counts and drops them).

Port strings (rat_hil.link.transport.BACKENDS):
    slcan:///dev/ttyACM0                  500 kbit/s (docs/can.md's default)
    slcan:///dev/ttyACM0?bitrate=1000000  any of python-can's slcan bitrates
    socketcan://can0                      the interface's own bitrate (ip link set can0 ...)
"""

from __future__ import annotations

import contextlib
import os
import struct
from typing import Any
from urllib.parse import parse_qs

from rat_hil.link.can_record import (
    FLAG_ERROR,
    FLAG_EXTENDED,
    FLAG_REMOTE,
    ID_MASK,
    RecordBuffer,
    frame_of,
)
from rat_hil.link.errors import LinkClosed, LinkError, LinkTimeout
from rat_hil.link.transport import Transport

#: docs/can.md: classic CAN at 500 kbit/s unless the port says otherwise
DEFAULT_BITRATE = 500_000
#: frames taken from the bus per read() after the first (bounds one read's work)
_DRAIN = 256
#: query parameters a CAN port string may carry
_QUERY = {"bitrate"}
_RECORD = struct.Struct("<IB8s")  # can_record's layout (struct pads data to 8 bytes)


def parse_can_port(port: str) -> tuple[str, str, int | None]:
    """(python-can interface, channel, bitrate) of slcan://PATH[?bitrate=N] or
    socketcan://IFACE; LinkError for a malformed one."""
    scheme, _, rest = port.partition("://")
    scheme = scheme.lower()
    channel, _, query = rest.partition("?")
    params = {k: v[-1] for k, v in parse_qs(query, keep_blank_values=True).items()}
    unknown = set(params) - _QUERY
    if unknown:
        raise LinkError(
            f"{port!r}: unknown option {', '.join(sorted(unknown))} "
            f"(a CAN port takes {', '.join(sorted(_QUERY))})"
        )
    if not channel:
        what = (
            "the adapter's serial device (slcan:///dev/ttyACM0)"
            if scheme == "slcan"
            else "the interface name (socketcan://can0)"
        )
        raise LinkError(f"{port!r} names no CAN channel: give {what}")
    bitrate: int | None = None
    if "bitrate" in params:
        try:
            bitrate = int(params["bitrate"])
        except ValueError:
            raise LinkError(f"{port!r}: bitrate {params['bitrate']!r} is not a number") from None
    if scheme == "slcan":
        return "slcan", channel, DEFAULT_BITRATE if bitrate is None else bitrate
    if scheme == "socketcan":
        return "socketcan", channel, bitrate
    raise LinkError(f"{port!r} is not a CAN port (slcan://, socketcan://)")


def slcan_bitrates() -> list[int]:
    """The bitrates python-can's slcan interface can set (its S0..S9 table)."""
    from can.interfaces.slcan import slcanBus

    return sorted(slcanBus._BITRATES)


class CanTransport(Transport):
    """Frame records over a python-can BusABC (made at open(), shut down at close())."""

    def __init__(
        self,
        interface: str,
        channel: str,
        bitrate: int | None = None,
        *,
        name: str | None = None,
        write_timeout_s: float = 1.0,
        **bus_kwargs: Any,
    ) -> None:
        self.interface = interface
        self.channel = channel
        self.bitrate = bitrate
        self.name = name or f"{interface}://{channel}"
        self.write_timeout_s = float(write_timeout_s)
        self.bus_kwargs = bus_kwargs
        self._bus: Any = None  # can.BusABC once open
        self._out = RecordBuffer()  # a write may end inside a record
        self.frames_in = 0
        self.frames_out = 0
        self.error_frames = 0  # error frames the bus reported
        self.error_frames_refused = 0  # error-frame records given to write(): not sendable

    @classmethod
    def from_port(cls, port: str, baud: int = 0) -> CanTransport:
        """The transport of a CAN port string (baud: the serial one, unused by CAN)."""
        interface, channel, bitrate = parse_can_port(port)
        if interface == "slcan" and bitrate not in slcan_bitrates():
            raise LinkError(
                f"{port!r}: an slcan adapter runs at one of "
                f"{', '.join(map(str, slcan_bitrates()))} bit/s, not {bitrate}"
            )
        return cls(interface, channel, bitrate, name=port)

    def default_codec(self) -> Any:
        from rat_hil.link.can_codec import CanCodec

        return CanCodec()

    # -- open / close ---------------------------------------------------------------------
    def open(self) -> None:
        import can

        if self._bus is not None:
            return
        self._check_channel()
        kwargs: dict[str, Any] = dict(self.bus_kwargs)
        if self.bitrate is not None:
            kwargs["bitrate"] = self.bitrate
        if self.interface == "slcan":
            # python-can waits 2 s after opening for an adapter that resets on open (an
            # Arduino's DTR); a pty (the SITL) has no board to reset
            kwargs.setdefault("sleep_after_open", 0.0 if _is_pty(self.channel) else 2.0)
        try:
            if self.interface == "slcan":
                self._bus = _slcan_bus_class()(channel=self.channel, **kwargs)
            else:
                self._bus = can.Bus(interface=self.interface, channel=self.channel, **kwargs)
        except (can.CanError, OSError, ValueError) as exc:
            raise self._open_error(exc) from exc
        self._out.clear()

    def _check_channel(self) -> None:
        """Clear errors for what python-can reports vaguely: a missing adapter or interface."""
        if self.interface == "slcan" and "://" not in self.channel:
            path = self.channel.split("@", 1)[0]
            if not os.path.exists(path):
                raise LinkClosed(
                    f"no such port {path!r} for {self.name!r}: is the slcan adapter plugged in? "
                    "ls /dev/ttyACM* /dev/ttyUSB*; for the SITL use the path that "
                    "`rat-hil sitl --can` printed"
                )
        if self.interface == "socketcan" and not os.path.exists(f"/sys/class/net/{self.channel}"):
            raise LinkClosed(
                f"no such CAN interface {self.channel!r} for {self.name!r} (ip -details link "
                "show lists them); bring one up with `sudo ip link set can0 up type can bitrate "
                "500000`, or a virtual one: `sudo modprobe vcan && sudo ip link add dev vcan0 "
                "type vcan && sudo ip link set up vcan0`"
            )

    def _open_error(self, exc: BaseException) -> LinkError:
        text = f"{exc} {exc.__cause__ or ''}"
        if "Permission denied" in text:
            return LinkError(
                f"permission denied on {self.name!r}: add yourself to the dialout "
                "group: sudo usermod -aG dialout $USER, then log in again"
            )
        if "No such" in text:
            return LinkClosed(f"no such port or interface for {self.name!r}: {exc}")
        return LinkError(f"cannot open CAN bus {self.name!r}: {exc}")

    def close(self) -> None:
        bus, self._bus = self._bus, None
        if bus is not None:
            with contextlib.suppress(Exception):  # closing must never raise
                bus.shutdown()
            port = getattr(bus, "serialPortOrig", None)  # slcan: shutdown's "C" may fail first
            if port is not None:
                with contextlib.suppress(Exception):
                    port.close()

    @property
    def is_open(self) -> bool:
        return self._bus is not None

    def _require(self) -> Any:
        if self._bus is None:
            raise LinkClosed(f"CAN bus {self.name!r} is not open")
        return self._bus

    # -- frames <-> records ---------------------------------------------------------------
    def _record(self, msg: Any) -> bytes:
        # (packed here, not through can_record.Frame: this runs for every received frame)
        word = int(msg.arbitration_id) & ID_MASK
        if msg.is_extended_id:
            word |= FLAG_EXTENDED
        if msg.is_error_frame:
            word |= FLAG_ERROR
            self.error_frames += 1
        if msg.is_remote_frame:
            word |= FLAG_REMOTE
            data = b""
        else:
            data = bytes(msg.data)[:8]
        self.frames_in += 1
        return _RECORD.pack(word, min(int(msg.dlc), 8), data)

    def read(self, timeout_s: float) -> bytes:
        import can

        bus = self._require()
        try:
            first = bus.recv(max(0.0, timeout_s))
            if first is None:
                return b""
            out = [self._record(first)]
            for _ in range(_DRAIN):
                msg = bus.recv(0.0)
                if msg is None:
                    break
                out.append(self._record(msg))
        except (can.CanError, OSError) as exc:
            raise LinkClosed(
                f"CAN bus {self.name!r} closed while reading ({exc}); the adapter, the robot or "
                "the SITL went away (cable, power, process exit)"
            ) from exc
        return b"".join(out)

    def write(self, data: bytes) -> None:
        import can

        bus = self._require()
        for record in self._out.feed(data):
            f = frame_of(record)
            if f.error:  # only a controller signals one (python-can would send a data frame)
                self.error_frames_refused += 1
                continue
            msg = can.Message(
                arbitration_id=f.can_id,
                is_extended_id=f.extended,
                is_remote_frame=f.remote,
                is_error_frame=f.error,
                dlc=f.length,
                data=None if f.remote else f.data,
            )
            try:
                bus.send(msg, timeout=self.write_timeout_s)
            except can.CanOperationError as exc:
                cause = exc.__cause__
                if "timeout" in str(exc).lower() or "Timeout" in type(cause).__name__:
                    raise LinkTimeout(
                        f"write to CAN bus {self.name!r} blocked for "
                        f"{self.write_timeout_s} s (bus-off, or nobody "
                        "acknowledges frames?)"
                    ) from exc
                raise LinkClosed(
                    f"CAN bus {self.name!r} closed while writing ({exc}); the "
                    "adapter, the robot or the SITL went away"
                ) from exc
            except (can.CanError, OSError) as exc:
                raise LinkClosed(f"CAN bus {self.name!r} failed while writing ({exc})") from exc
            self.frames_out += 1


_SLCAN_BUS: Any = None


def _slcan_bus_class() -> Any:
    """python-can's slcan Bus, reading what is waiting in one call.

    python-can 4.6's slcanBus._read takes its serial port one byte per read (two system calls
    a byte, about 30 a frame): at the tick telemetry's 780 frames/s that alone starves a
    loaded host; and it drains the port after every frame it sends. This subclass keeps all
    of python-can's slcan (open, bit rate, the frame parser and format) and only reads the
    waiting bytes at once (the same lines) and writes without the drain.
    """
    global _SLCAN_BUS
    if _SLCAN_BUS is None:
        import serial
        from can.exceptions import error_check
        from can.interfaces.slcan import slcanBus

        class BufferedSlcanBus(slcanBus):  # type: ignore[misc, valid-type]
            def _write(self, string: str) -> None:
                # python-can drains the port (tcdrain) after every command: on a pty that
                # waits for the reader to be scheduled, five times per action; the kernel
                # keeps the order without it
                with error_check("Could not write to serial device"):
                    self.serialPortOrig.write(string.encode() + self.LINE_TERMINATOR)

            def _read(self, timeout: float | None) -> str | None:
                deadline = serial.Timeout(timeout)
                buf = self._buffer
                with error_check("Could not read from serial device"):
                    while True:
                        ends = [i for i in (buf.find(self._OK), buf.find(self._ERROR)) if i >= 0]
                        if ends:
                            end = min(ends) + 1
                            line = buf[:end].decode()
                            del buf[:end]
                            return line
                        port = self.serialPortOrig
                        data = port.read(max(1, port.in_waiting))
                        if data:
                            buf.extend(data)
                        elif deadline.expired():
                            return None

        _SLCAN_BUS = BufferedSlcanBus
    return _SLCAN_BUS


def _is_pty(path: str) -> bool:
    real = os.path.realpath(path.split("@", 1)[0])
    return real.startswith("/dev/pts/") or real == "/dev/ptmx"
