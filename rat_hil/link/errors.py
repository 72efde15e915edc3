"""Errors of the host link. Each message says what happened and what to do about it."""

from __future__ import annotations


class LinkError(RuntimeError):
    """Any failure of the link to the firmware (transport, protocol, firmware refusal)."""


class LinkTimeout(LinkError):
    """The firmware did not answer within the bounded wait (silent link, hung firmware)."""


class LinkClosed(LinkError):
    """The byte transport went away (cable pulled, SITL exited, port closed)."""


class VersionMismatch(LinkError):
    """The firmware speaks a protocol version this host does not."""

    def __init__(self, host_version: int, firmware_version: int, firmware: str = "") -> None:
        self.host_version = host_version
        self.firmware_version = firmware_version
        what = f" (firmware {firmware})" if firmware else ""
        super().__init__(
            f"protocol version mismatch: this host speaks rat-hil protocol "
            f"v{host_version}, the firmware{what} speaks v{firmware_version}; "
            "flash a firmware built from the same revision as this rat-hil, or install "
            f"the rat-hil release that matches protocol v{firmware_version}"
        )


class FirmwareRefused(LinkError):
    """The firmware answered a command with a result other than ACCEPTED."""
