"""`rat-hil pair`: give a robot (or the SITL) a new signing key and keep it here (MAVLink 2
signing on serial, RAT_AUTH on CAN: the transport's codec).

    1. RAT_HELLO, unsigned: the firmware identifies itself (RAT_INFO: robot id, PAIRED flag)
       whether or not it is paired; an unsigned hello opens no session on a paired robot.
    2. A paired robot takes a new key only in a frame signed with its current key, so this
       host must hold that key (rat_hil.link.keys); an unpaired one takes the first it gets.
    3. The new key is written to ``signing.key.new`` first, sent in RAT_SETUP_SIGNING, and
       renamed to ``signing.key`` once the firmware acknowledged it: a lost acknowledgement
       never leaves the robot with a key no host has.
    4. A signed RAT_HELLO with the new key must open a session (then DISARM closes it).

Pair on a link nobody else listens to: the key crosses it in the clear, once.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rat_hil.link import keys
from rat_hil.link import messages as lm
from rat_hil.link.errors import FirmwareRefused, LinkError, LinkTimeout
from rat_hil.link.transport import DEFAULT_BAUD, Transport, codec_for, open_transport
from rat_hil.protocol import (
    CAP_SIGNING,
    CMD_DISARM,
    CMD_SETUP_SIGNING,
    FLAG_HANDSHAKE,
    FLAG_PAIRED,
    PROTOCOL_VERSION,
)
from rat_hil.protocol import RESULT_NAMES as RESULTS


@dataclass(frozen=True)
class PairResult:
    robot_id: int
    key_path: str
    was_paired: bool
    unpaired: bool = False


class _Peer:
    """Bounded request/answer over a transport with our own codec (no session needed): the
    codec of what the transport carries (MAVLink, CAN frames)."""

    def __init__(self, transport: Transport, port: str) -> None:
        self.transport, self.port = transport, port
        self.codec = codec_for(transport)

    def send(self, msg: lm.Message) -> None:
        self.transport.write(self.codec.encode(msg))

    def wait(self, accept: Callable[[Any], bool], what: str, timeout_s: float) -> Any:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for m in self.codec.feed(self.transport.read(0.05)):
                if accept(m):
                    return m
        raise LinkTimeout(f"no {what} from the firmware on {self.port!r} within {timeout_s:g} s")

    def hello(self, timeout_s: float) -> Any:
        deadline = time.monotonic() + timeout_s
        while True:
            nonce = int(time.monotonic_ns() & 0xFFFFFFFF)
            self.send(lm.Hello(nonce=nonce, protocol_version=PROTOCOL_VERSION))
            left = min(0.3, max(0.05, deadline - time.monotonic()))
            try:
                return self.wait(lambda m, n=nonce: isinstance(m, lm.Info) and m.nonce == n,
                                 "RAT_INFO", left)  # fmt: skip
            except LinkTimeout:
                if time.monotonic() >= deadline:
                    raise

    def setup_signing(self, key: bytes, timeout_s: float) -> int:
        self.send(lm.SetupSigning(initial_timestamp=self.codec.initial_freshness(),
                                  secret_key=tuple(key)))  # fmt: skip
        ack = self.wait(lambda m: isinstance(m, lm.CommandAck)
                        and int(m.command) == CMD_SETUP_SIGNING,
                        "RAT_COMMAND_ACK for RAT_SETUP_SIGNING", timeout_s)  # fmt: skip
        return int(ack.result)


def pair(port: str, *, baud: int = DEFAULT_BAUD, unpair: bool = False,
         timeout_s: float = 3.0, transport: Transport | None = None) -> PairResult:  # fmt: skip
    """Pair the robot on `port` with a new key (or unpair it); returns where the key is."""
    t = transport or open_transport(port, baud)
    try:
        peer = _Peer(t, port)
        info = peer.hello(timeout_s)
        robot = int(info.robot_id)
        if not int(info.capabilities) & CAP_SIGNING:
            raise FirmwareRefused(f"firmware on {port!r} has no MAVLink signing "
                                  "(RAT_CAP_SIGNING): flash a current firmware")  # fmt: skip
        was_paired = bool(int(info.flags) & FLAG_PAIRED)
        if was_paired:
            old = keys.load_key(robot)
            if old is None:
                raise FirmwareRefused(
                    f"robot {robot:08x} on {port!r} is paired with a key this host does not "
                    f"have ({keys.key_path(robot)}): pair from the host that has it, or clear "
                    "the robot's key where it is stored (SITL: delete its --key-file; robot: "
                    "the board's key erase)"
                )
            peer.codec.setup_signing(old)
        if unpair:
            if not was_paired:
                return PairResult(robot, "", was_paired=False, unpaired=True)
            result = peer.setup_signing(bytes(keys.KEY_LEN), timeout_s)
            if result != 0:
                raise FirmwareRefused(f"firmware refused to unpair: {RESULTS.get(result, result)}"
                                      " (it must be DISARMED)")  # fmt: skip
            keys.key_path(robot).unlink(missing_ok=True)
            return PairResult(robot, "", was_paired=True, unpaired=True)
        new = keys.new_key()
        final = keys.key_path(robot)
        pending = keys.save_key(robot, new)  # written under the final name's directory ...
        os.replace(pending, final.with_name("signing.key.new"))  # ... as the pending key
        result = peer.setup_signing(new, timeout_s)
        if result != 0:
            final.with_name("signing.key.new").unlink(missing_ok=True)
            if was_paired:  # keep the old key: it is still the robot's
                keys.save_key(robot, old)  # type: ignore[arg-type]
            raise FirmwareRefused(
                f"firmware refused the new key: {RESULTS.get(result, result)} (it must be "
                "DISARMED; a paired robot needs the current key)"
            )
        os.replace(final.with_name("signing.key.new"), final)
        # prove it: a hello signed with the new key opens a session
        check = _Peer(t, port)
        check.codec.setup_signing(new)
        info = check.hello(timeout_s)
        if not (int(info.flags) & FLAG_HANDSHAKE and int(info.session_nonce) == int(info.nonce)):
            raise LinkError(f"robot {robot:08x} took the key but refused a hello signed with it")
        check.send(lm.Command(command=CMD_DISARM, param=0))  # close that session
        return PairResult(robot, str(final), was_paired=was_paired)
    finally:
        if transport is None:
            t.close()
