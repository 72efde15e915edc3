"""LinkRobot's board-status part (rat_hil.robot.capabilities.BoardStatus): what a port with
the board drivers (firmware/drivers) says of its devices, heard without a session.

RAT_BOARD_STATUS is a MAVLink diagnostic of the port, not a logical link message (the CAN
schema leaves it out), so the listen reads the transport with the raw MAVLink codec and sends
nothing: a robot someone else is driving is not disturbed.
"""

from __future__ import annotations

import time

from rat_hil.link.codec import Codec
from rat_hil.link.errors import LinkError
from rat_hil.robot.capabilities import BoardMessages
from rat_hil.robot.link.connection import LinkConnection

#: the listen is complete once it heard these (RAT_STATUS comes with them when it comes)
_ENOUGH = ("RAT_BOARD_STATUS", "RAT_HEARTBEAT")


class LinkBoard(LinkConnection):
    """listen_board(): the board's, the firmware's heartbeat and status, newest of each."""

    def listen_board(self, timeout_s: float) -> BoardMessages:
        if self.codec.name != "mavlink":
            raise LinkError(
                f"{self.port!r} is a {self.codec.name} link: the board status "
                "(RAT_BOARD_STATUS) is MAVLink only; give the board's serial port"
            )
        if self._info is not None:  # the session's receive loop owns the bytes then
            raise RuntimeError(f"LinkRobot on {self.port!r}: listen_board() before connect()")
        if not self.transport.is_open:
            self.transport.open()
        raw = Codec()
        seen: BoardMessages = {}
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            left = max(0.0, deadline - time.monotonic())
            for msg in raw.feed(self.transport.read(min(0.1, left))):
                seen[msg.get_type()] = msg
            if all(name in seen for name in _ENOUGH):
                break
        return seen
