"""LinkRobot's pairing part (rat_hil.robot.capabilities.Pairing): the signing-key exchange of
rat_hil.link.pairing over this robot's transport, before a session (pairing opens and ends
sessions of its own to prove the key)."""

from __future__ import annotations

from rat_hil.link.pairing import PairResult, pair
from rat_hil.robot.link.connection import LinkConnection


class LinkPairing(LinkConnection):
    """pair(): a new key for the robot (or none: unpair)."""

    def pair(self, *, unpair: bool = False, timeout_s: float = 3.0) -> PairResult:
        if self._info is not None:  # our session would be replaced by pairing's own
            raise RuntimeError(f"LinkRobot on {self.port!r}: pair() before connect()")
        if not self.transport.is_open:
            self.transport.open()
        return pair(self.port, unpair=unpair, timeout_s=timeout_s, transport=self.transport)
