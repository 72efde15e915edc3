"""The host side of the link: byte transports, the MAVLink codec, errors, SITL truth.

transport.py moves bytes (serial now, CAN later), codec.py turns them into the dialect's
messages and back; rat_hil.robot.link.LinkRobot builds the Robot interface on both.
"""

from rat_hil.link.errors import FirmwareRefused, LinkClosed, LinkError, LinkTimeout, VersionMismatch

__all__ = ["FirmwareRefused", "LinkClosed", "LinkError", "LinkTimeout", "VersionMismatch"]
