"""Byte transports of the link. The codec (codec.py) never sees which one carries its bytes.

SerialTransport covers USB-serial adapters, the SITL's pseudo-terminal and pyserial URLs
(loop://, socket://, rfc2217://); CanTransport (can_transport.py) carries CAN frames as
13-byte records over python-can (slcan://, socketcan://).

A port string picks its transport (transport_for): a bare path is serial, a URL's scheme
looks up BACKENDS (as python-can's interface names pick a bus class: module and class name,
imported when used). The transport names the codec that reads what it carries
(Transport.default_codec), so one table picks both.
"""

from __future__ import annotations

import abc
import contextlib
import errno
import importlib
import importlib.util
import time
from typing import Any

from rat_hil.link.errors import LinkClosed, LinkError, LinkTimeout

#: Baud rates the link is specified for (docs/protocol.md); others work but are untested.
DEFAULT_BAUD = 1_000_000


class Transport(abc.ABC):
    """A bidirectional byte stream with bounded waits."""

    name: str = "?"

    @abc.abstractmethod
    def open(self) -> None: ...

    @abc.abstractmethod
    def read(self, timeout_s: float) -> bytes:
        """Bytes available now, waiting at most timeout_s for the first one (b"" on timeout).

        Raises LinkClosed when the other end went away.
        """

    @abc.abstractmethod
    def write(self, data: bytes) -> None:
        """Write all of data. Raises LinkTimeout if the port stays blocked, LinkClosed if gone."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the port; idempotent."""

    @property
    @abc.abstractmethod
    def is_open(self) -> bool: ...

    @classmethod
    def from_port(cls, port: str, baud: int = DEFAULT_BAUD) -> Transport:
        """The (not yet opened) transport of a port string of this backend."""
        raise NotImplementedError(f"{cls.__name__} is not made from a port string")

    def default_codec(self) -> Any:
        """A new LinkCodec for what this transport carries (MAVLink bytes by default)."""
        from rat_hil.link.codec import MavlinkCodec  # (codec.py does not import transport)

        return MavlinkCodec()


class TransportWrapper(Transport):
    """Delegates to another transport (`inner`), for a wrapper that adds to some of its
    methods (a wire clock, injected faults): the rest pass through, and it carries what the
    inner one carries (its name, its codec)."""

    def __init__(self, inner: Transport) -> None:
        self.inner = inner
        self.name = inner.name

    def open(self) -> None:
        self.inner.open()

    def read(self, timeout_s: float) -> bytes:
        return self.inner.read(timeout_s)

    def write(self, data: bytes) -> None:
        self.inner.write(data)

    def close(self) -> None:
        self.inner.close()

    @property
    def is_open(self) -> bool:
        return self.inner.is_open

    def default_codec(self) -> Any:
        return codec_for(self.inner)


def _is_url(port: str) -> bool:
    return "://" in port


class SerialTransport(Transport):
    """pyserial over a device path (/dev/ttyUSB0), a pty path (/dev/pts/7) or a URL (loop://)."""

    #: pyserial's own read timeout; only bounds idle polls, a byte ends the wait at once.
    _POLL_S = 0.02

    def __init__(self, port: str, baud: int = DEFAULT_BAUD, *, write_timeout_s: float = 1.0):
        self.port = port
        self.baud = int(baud)
        self.write_timeout_s = float(write_timeout_s)
        self.name = port
        self._ser = None  # serial.Serial once open

    @classmethod
    def from_port(cls, port: str, baud: int = DEFAULT_BAUD) -> SerialTransport:
        return cls(port, baud)

    def open(self) -> None:
        import serial  # imported here: only the serial transport needs pyserial

        if self._ser is not None:
            return
        try:
            ser = serial.serial_for_url(
                self.port,
                baudrate=self.baud,
                timeout=self._POLL_S,
                write_timeout=self.write_timeout_s,
                do_not_open=True,
            )
            if not _is_url(self.port):
                ser.exclusive = True  # a second program on the same port is a fault
            ser.open()
        except (serial.SerialException, OSError, ValueError) as exc:
            raise self._open_error(exc) from exc
        with contextlib.suppress(serial.SerialException, OSError):
            ser.reset_input_buffer()  # frames queued before we came are stale
        self._ser = ser

    def _open_error(self, exc: BaseException) -> LinkError:
        code = getattr(exc, "errno", None)
        text = str(exc)
        port = self.port
        if code == errno.ENOENT or "No such file" in text:
            return LinkClosed(
                f"no such port {port!r} (is the robot plugged in? ls /dev/ttyUSB* /dev/ttyACM*;"
                " for the SITL use the path that `rat-hil sitl` printed)"
            )
        if code == errno.EACCES or "Permission denied" in text:
            return LinkError(
                f"permission denied on {port!r}: add yourself to the dialout group: "
                "sudo usermod -aG dialout $USER, then log in again"
            )
        if code in (errno.EBUSY, errno.EAGAIN) or "exclusively lock" in text or "busy" in text:
            return LinkError(
                f"port {port!r} is busy: another program holds it (a second rat-hil, a serial "
                f"console, ModemManager?); find it with `lsof {port}` and close it"
            )
        return LinkError(f"cannot open port {port!r}: {text}")

    @property
    def is_open(self) -> bool:
        return self._ser is not None

    def _require(self):  # type: ignore[no-untyped-def]
        if self._ser is None:
            raise LinkClosed(f"port {self.port!r} is not open")
        return self._ser

    def read(self, timeout_s: float) -> bytes:
        import serial

        ser = self._require()
        deadline = time.monotonic() + max(0.0, timeout_s)
        try:
            while True:
                first = ser.read(1)
                if first:
                    waiting = ser.in_waiting
                    return first + (ser.read(waiting) if waiting else b"")
                if time.monotonic() >= deadline:
                    return b""
        except (serial.SerialException, OSError) as exc:
            raise LinkClosed(
                f"link on {self.port!r} closed while reading ({exc}); the robot or SITL went "
                "away (cable, power, process exit)"
            ) from exc

    def write(self, data: bytes) -> None:
        import serial

        ser = self._require()
        try:
            ser.write(data)
        except serial.SerialTimeoutException as exc:
            raise LinkTimeout(
                f"write to {self.port!r} blocked for {self.write_timeout_s} s (flow control "
                "stuck or the other end stopped reading)"
            ) from exc
        except (serial.SerialException, OSError) as exc:
            raise LinkClosed(
                f"link on {self.port!r} closed while writing ({exc}); the robot or SITL went away"
            ) from exc

    def close(self) -> None:
        ser, self._ser = self._ser, None
        if ser is not None:
            with contextlib.suppress(Exception):  # closing must never raise
                ser.close()


#: --port help of every CLI that talks to a robot (one text, one table)
PORT_HELP = (
    "serial device (/dev/ttyUSB0), the SITL's pty path, or a URL: serial://PATH, loop://, "
    "socket://HOST:PORT, rfc2217://HOST:PORT; CAN: slcan://PATH[?bitrate=N] (a Lawicel "
    "adapter or `rat-hil sitl --can`; 500000 bit/s by default), socketcan://IFACE"
)
_SERIAL = ("rat_hil.link.transport", "SerialTransport")
_CAN = ("rat_hil.link.can_transport", "CanTransport")
#: URL scheme -> (module, transport class), as python-can's BACKENDS: imported when used, so
#: a serial link never imports python-can. pyserial's own URL handlers are serial too (a
#: socket or loopback carrying the same bytes).
BACKENDS: dict[str, tuple[str, str]] = {
    "serial": _SERIAL,  # serial:///dev/ttyUSB0, the same as the bare path
    "loop": _SERIAL,
    "socket": _SERIAL,
    "rfc2217": _SERIAL,
    "spy": _SERIAL,
    "slcan": _CAN,  # CAN over a Lawicel serial adapter (python-can's "slcan")
    "socketcan": _CAN,  # Linux SocketCAN interface, e.g. socketcan://can0
}
#: schemes whose path goes to the transport without the scheme (serial:///dev/x -> /dev/x)
_STRIP_SCHEME = {"serial"}
#: what a backend imports beyond the base install, and the extra that brings it
NEEDS: dict[tuple[str, str], tuple[tuple[str, ...], str]] = {
    _CAN: (("can", "cantools"), "can"),
}


def missing_libraries(backend_key: tuple[str, str]) -> str:
    """A message naming what the base install lacks for a backend ("" if nothing)."""
    modules, extra = NEEDS.get(backend_key, ((), ""))
    missing = [m for m in modules if importlib.util.find_spec(m) is None]
    if not missing:
        return ""
    names = {"can": "python-can", "cantools": "cantools"}
    from rat_hil.core.extras import install_command

    return (
        f"the CAN link needs {' and '.join(names.get(m, m) for m in missing)}, which "
        f"are not installed, the [{extra}] extra: {install_command(extra)}"
    )


def split_port(port: str) -> tuple[str, str]:
    """(scheme, rest) of a port string; a bare path (/dev/ttyUSB0, a pty, COM3) is serial."""
    if "://" not in port:
        return "serial", port
    scheme, rest = port.split("://", 1)
    return scheme.lower(), rest


def backend(scheme: str) -> type[Transport]:
    """The transport class of a URL scheme (KeyError if none; LinkError if the libraries
    it needs are not installed)."""
    module, name = BACKENDS[scheme]
    problem = missing_libraries((module, name))
    if problem:
        raise LinkError(f"{scheme}://: {problem}")
    return getattr(importlib.import_module(module), name)


def transport_for(port: str, baud: int = DEFAULT_BAUD) -> Transport:
    """The (not yet opened) transport a port string names; LinkError for a scheme that no
    transport implements, listing the ones that exist, or a malformed port string."""
    scheme, rest = split_port(port)
    if scheme not in BACKENDS:
        raise LinkError(
            f"unknown transport {scheme!r} in port {port!r}: give a serial device or pty path "
            f"(/dev/ttyUSB0), or a URL with one of {supported_schemes()}"
        )
    return backend(scheme).from_port(rest if scheme in _STRIP_SCHEME else port, baud)


def supported_schemes() -> str:
    return ", ".join(f"{k}://" for k in BACKENDS)


def codec_for(transport: Any) -> Any:
    """A new LinkCodec for what `transport` carries (its default_codec; MAVLink for a
    transport-like object without one, e.g. a test double)."""
    make = getattr(transport, "default_codec", None)
    return make() if callable(make) else Transport.default_codec(transport)


def open_transport(port: str, baud: int = DEFAULT_BAUD) -> Transport:
    """The transport for a port string (transport_for), opened."""
    transport = transport_for(port, baud)
    transport.open()
    return transport
