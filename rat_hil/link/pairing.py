"""`rat-hil pair`: give a robot (or the SITL) a new signing key and keep it here (MAVLink 2
signing on serial, RAT_AUTH on CAN: the transport's codec).

    1. RAT_HELLO, unsigned: the firmware identifies itself (RAT_INFO: robot id, PAIRED flag,
       the challenge a signed hello must carry) whether or not it is paired; an unsigned hello
       opens no session on a paired robot.
    2. A paired robot takes a new key only in a frame signed with its current key, so this
       host must hold that key (rat_hil.link.keys); an unpaired one takes the first it gets.
    3. Key rotation is a transaction: the new key is written to ``signing.key.new`` while
       ``signing.key`` stays the current one; RAT_SETUP_SIGNING carries it; once the firmware
       acknowledged it, a hello signed with the new key must open a session (the robot proves
       it has it), and only then is ``signing.key.new`` renamed to ``signing.key``.
    4. Every loss point leaves both files: the next `pair` (or deploy: LinkRobot) finds out
       which key the robot has by a signed hello with each, keeps that one and drops the other.

Pair on a link nobody else listens to: the key crosses it in the clear, once.
"""

from __future__ import annotations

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
    #: an interrupted pairing was resolved: the robot had this key already (nothing sent)
    recovered: bool = False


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

    def hello(self, timeout_s: float, nonce: int | None = None) -> Any:
        deadline = time.monotonic() + timeout_s
        while True:
            if nonce is None:
                nonce = int(time.monotonic_ns() & 0xFFFFFFFF)
            self.send(lm.Hello(nonce=nonce, protocol_version=PROTOCOL_VERSION))
            left = min(0.3, max(0.05, deadline - time.monotonic()))
            try:
                return self.wait(
                    lambda m, n=nonce: isinstance(m, lm.Info) and m.nonce == n, "RAT_INFO", left
                )
            except LinkTimeout:
                if time.monotonic() >= deadline:
                    raise

    def session(self, key: bytes, challenge: int, timeout_s: float) -> bool:
        """Does a hello signed with `key` (and the robot's challenge) open a session? Closes
        it again (DISARM). The proof that the robot holds this key."""
        self.codec.setup_signing(key)
        for _ in range(2):  # a stale challenge (someone's session opened meanwhile): once more
            info = self.hello(timeout_s, nonce=challenge)
            if int(info.flags) & FLAG_HANDSHAKE and int(info.session_nonce) == int(info.nonce):
                self.send(lm.Command(command=CMD_DISARM, param=0))
                return True
            if int(info.challenge) == challenge:
                return False
            challenge = int(info.challenge)
        return False

    def setup_signing(self, key: bytes, timeout_s: float) -> int:
        self.send(
            lm.SetupSigning(initial_timestamp=self.codec.initial_freshness(), secret_key=tuple(key))
        )
        ack = self.wait(
            lambda m: isinstance(m, lm.CommandAck) and int(m.command) == CMD_SETUP_SIGNING,
            "RAT_COMMAND_ACK for RAT_SETUP_SIGNING",
            timeout_s,
        )
        return int(ack.result)


def pair(
    port: str,
    *,
    baud: int = DEFAULT_BAUD,
    unpair: bool = False,
    timeout_s: float = 3.0,
    transport: Transport | None = None,
) -> PairResult:
    """Pair the robot on `port` with a new key (or unpair it); returns where the key is."""
    t = transport or open_transport(port, baud)
    try:
        peer = _Peer(t, port)
        info = peer.hello(timeout_s)
        robot = int(info.robot_id)
        if not int(info.capabilities) & CAP_SIGNING:
            raise FirmwareRefused(
                f"firmware on {port!r} has no MAVLink signing "
                "(RAT_CAP_SIGNING): flash a current firmware"
            )
        was_paired = bool(int(info.flags) & FLAG_PAIRED)
        old: bytes | None = None
        if was_paired:
            old, recovered = resolve_key(t, port, robot, int(info.challenge), timeout_s)
            if old is None:
                raise FirmwareRefused(
                    f"robot {robot:08x} on {port!r} is paired with a key this host does not "
                    f"have ({keys.key_path(robot)}): pair from the host that has it, or clear "
                    "the robot's key where it is stored (SITL: delete its --key-file; robot: "
                    "the board's key erase)"
                )
            if recovered and not unpair:  # the interrupted pairing's key: the robot has it
                return PairResult(robot, str(keys.key_path(robot)), was_paired=True, recovered=True)
            peer.codec.setup_signing(old)
        else:
            keys.drop_pending_key(robot)  # a pairing frame that never arrived
        if unpair:
            if was_paired:
                result = peer.setup_signing(bytes(keys.KEY_LEN), timeout_s)
                if result != 0:
                    raise FirmwareRefused(
                        f"firmware refused to unpair: "
                        f"{RESULTS.get(result, result)} (it must be DISARMED)"
                    )
            keys.key_path(robot).unlink(missing_ok=True)  # (also after a lost acknowledgement)
            return PairResult(robot, "", was_paired=was_paired, unpaired=True)
        new = keys.new_key()
        keys.save_pending_key(robot, new)  # signing.key (if any) stays the current key
        result = peer.setup_signing(new, timeout_s)  # (a timeout leaves both: next pair)
        if result != 0:
            keys.drop_pending_key(robot)
            raise FirmwareRefused(
                f"firmware refused the new key: {RESULTS.get(result, result)} (it must be "
                "DISARMED; a paired robot needs the current key)"
            )
        # prove it: a hello signed with the new key opens a session; then commit
        check = _Peer(t, port)
        info = check.hello(timeout_s)
        if not check.session(new, int(info.challenge), timeout_s):
            raise LinkError(
                f"robot {robot:08x} acknowledged the new key but refused a hello "
                "signed with it; `rat-hil pair` again resolves which key it has"
            )
        final = keys.commit_pending_key(robot)
        return PairResult(robot, str(final), was_paired=was_paired)
    finally:
        if transport is None:
            t.close()


def resolve_key(
    transport: Transport, port: str, robot: int, challenge: int, timeout_s: float
) -> tuple[bytes | None, bool]:
    """The key a paired robot has, of this host's current and pending ones (an interrupted
    pairing leaves both), by a signed hello with each: (key, recovered). The other one is
    dropped; recovered: the pending key was the robot's and is now the current one. (None,
    False): neither opens a session."""
    current, pending = keys.load_key(robot), keys.load_pending_key(robot)
    if pending is None:
        return current, False
    for key in (current, pending):
        if key is None:
            continue
        peer = _Peer(transport, port)
        if peer.session(key, challenge, timeout_s):
            if key == pending:
                keys.commit_pending_key(robot)
                return key, True
            keys.drop_pending_key(robot)
            return key, False
    return None, False
