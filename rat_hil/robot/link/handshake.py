"""LinkRobot's handshake part: connect() and the session it opens (HELLO -> INFO, the
protocol version checked; signed once the robot is paired, with the freshness resync and an
interrupted pairing's pending key), then the configuration and the calibration read."""

from __future__ import annotations

import re
import time

from rat_hil.core.config import N_SERVOS
from rat_hil.link import messages as lm
from rat_hil.link.errors import (
    LinkClosed,
    LinkError,
    LinkTimeout,
    VersionMismatch,
)
from rat_hil.protocol import (
    CAP_POLICY,
    CAP_SESSION,
    CAP_SITL,
    CAP_SITL_TRUTH,
    FLAG_HANDSHAKE,
    FLAG_PAIRED,
    calibration_hash,
)
from rat_hil.robot.link.connection import (
    LinkConnection,
    _version_text,
    check_reported,
)


class LinkHandshake(LinkConnection):
    """connect() and every session's HELLO (rat_hil.robot.capabilities.FirmwareSession)."""

    def connect(self) -> LinkHandshake:
        """Open the transport, handshake, configure and read the calibration; returns self.

        Idempotent while connected. On failure the transport is closed again and the robot
        cannot be reused (make a new one)."""
        if self._closed:
            raise LinkClosed(f"LinkRobot on {self.port!r} is closed: make a new one")
        if self._info is not None:
            return self
        try:
            self.transport.open()
            self._open_session()
            info = self._fw_info
            assert info is not None
            self._fw_caps = int(info.capabilities)
            self.is_sitl = bool(self._fw_caps & CAP_SITL)
            self._truth = bool(self._fw_caps & CAP_SITL_TRUTH)
            if self._fw_caps & CAP_POLICY:
                self.policy_id = info.policy_id
            self._sync_calibration()
        except BaseException:
            self.transport.close()
            self._closed = True
            raise
        self._info = self._make_info()
        return self

    def __enter__(self) -> LinkHandshake:
        return self.connect()

    # -- connect ----------------------------------------------------------------------------
    def _open_session(self) -> None:
        """HELLO (signed if the firmware is paired) and the configuration: a new session.

        The firmware ends a session on every disarm, so reset() opens a new one each time;
        nothing of an earlier session (configuration, watchdog) carries over.
        """
        # signing already (a later session): the challenge the last RAT_INFO gave us
        self._fw_info = self._handshake(self._challenge if self.codec.signing else None)
        if int(self._fw_info.capabilities) & CAP_SESSION and not self._session_opened(
            self._fw_info
        ):
            self._fw_info = self._signed_handshake(self._fw_info)
        if int(self._fw_info.capabilities) & CAP_SESSION and not self._session_opened(
            self._fw_info
        ):
            raise LinkError(f"firmware on {self.port!r} opened no session for our RAT_HELLO")
        self._challenge = int(self._fw_info.challenge)  # what the next session's hello carries
        self._config = self._configure(*self._want)
        self._session_fresh = True
        if self._cal_table and calibration_hash(self._cal_table) != int(
            self._fw_info.calibration_hash
        ):
            self._sync_calibration()  # someone changed it between our sessions

    @staticmethod
    def _session_opened(info: lm.Info) -> bool:
        """Did this very hello open the session (not someone's earlier one)?"""
        return bool(info.flags & FLAG_HANDSHAKE) and info.session_nonce == info.nonce

    def _signed_handshake(self, info: lm.Info) -> lm.Info:
        """The firmware is paired (it identified itself but opened no session): sign."""
        from rat_hil.link.keys import commit_pending_key, key_path, load_key, load_pending_key

        robot = int(info.robot_id)
        if not int(info.flags) & FLAG_PAIRED:
            raise LinkError(
                f"firmware on {self.port!r} opened no session for our RAT_HELLO "
                f"(flags {int(info.flags):#06x})"
            )
        pending = load_pending_key(robot) if self._signing_key is None else None
        if not self.codec.signing:
            key = self._signing_key if self._signing_key is not None else load_key(robot)
            if key is None and pending is not None:  # a first pairing whose ack was lost
                key, pending = pending, None
                self._pending_key = key
            if key is None:
                raise LinkError(
                    f"firmware on {self.port!r} (robot {robot:08x}) is paired: it only obeys "
                    f"signed frames, and this host has no key for it ({key_path(robot)} is "
                    f"missing): run `rat-hil pair --port {self.port}` on the host that holds "
                    "the key, or copy that key here"
                )
            self.codec.setup_signing(key)
        # the hello carries the firmware's challenge (a recorded hello never opens a session);
        # a refusal for the freshness says where the robot is: sign from there, once
        for _ in range(4):
            self._stale_hello = None
            info = self._handshake(int(info.challenge))
            if self._session_opened(info):
                if self._pending_key is not None:  # the robot proved the pending key
                    commit_pending_key(robot)
                    self._pending_key = None
                    if self.on_text is not None:
                        self.on_text(
                            f"host: robot {robot:08x} had the new key of an interrupted "
                            f"`rat-hil pair`; it is now {key_path(robot)}"
                        )
                return info
            if self._stale_hello is not None and self._resync(robot, self._stale_hello):
                continue
            if pending is None:
                break
            # an interrupted re-keying: the robot may have the new key already
            self.codec.setup_signing(pending)
            self._pending_key, pending = pending, None
        raise LinkError(
            f"firmware on {self.port!r} (robot {robot:08x}) refused our signed RAT_HELLO: "
            f"it is paired with another key than {key_path(robot)}; pair it again "
            f"(`rat-hil pair --port {self.port}`, needs the current key or an unpaired "
            "robot)" + (f"; last text: {self.texts[-1]!r}" if self.texts else "")
        )

    #: how far ahead of this host's clock a robot's refusal may move our signing freshness
    #: (an unsigned text could lie; moving ahead is harmless, but bounded)
    MAX_RESYNC_S = 30 * 86400

    def _resync(self, robot: int, text: str) -> bool:
        """The firmware refused our hello as older than its newest (our clock is behind it:
        it jumped back, or another host's was ahead): sign from there. False if the claim is
        beyond MAX_RESYNC_S (then the error says so)."""
        from rat_hil.link.keys import signing_timestamp_now

        m = re.search(r"robot at (\d+)", text)
        if m is None:
            return False
        newest = int(m.group(1))
        if self.codec.name == "mavlink" and newest - signing_timestamp_now() // 100_000 > (
            self.MAX_RESYNC_S
        ):
            raise LinkError(
                f"robot {robot:08x} on {self.port!r} has accepted signing timestamps up to "
                f"{newest} s since 2015, more than {self.MAX_RESYNC_S // 86400} days ahead of "
                "this host's clock: is this host's clock right? (the robot refuses frames older "
                "than it has seen; re-pair it with `rat-hil pair` from a host whose clock is "
                "right, or clear its key at the robot)"
            )
        moved = self.codec.sign_above(newest)
        if moved and self.on_text is not None:
            self.on_text(
                f"host: the robot's signing clock is ahead of ours ({text!r}); signing from there"
            )
        self.clock_resyncs += 1
        return moved > 0

    def _handshake(self, nonce: int | None = None) -> lm.Info:
        if nonce is None:
            nonce = int(time.monotonic_ns() & 0xFFFFFFFF)
        deadline = time.monotonic() + self.connect_timeout_s
        while True:  # resend: the first HELLO may meet a parser still in someone's garbage
            self._send(lm.Hello(nonce=nonce, protocol_version=self.protocol_version))
            try:
                info = self._wait(
                    lambda m: isinstance(m, lm.Info) and m.nonce == nonce,
                    "RAT_INFO",
                    min(0.3, max(0.01, deadline - time.monotonic())),
                )
                break
            except LinkTimeout:
                if time.monotonic() >= deadline:
                    raise LinkTimeout(
                        f"no answer to RAT_HELLO on {self.port!r} within "
                        f"{self.connect_timeout_s:g} s: is the firmware running (for the SITL: "
                        "is `rat-hil sitl` still up?) and at the same baud rate?"
                    ) from None
        if int(info.protocol_version) != self.protocol_version:
            raise VersionMismatch(
                self.protocol_version,
                int(info.protocol_version),
                _version_text(int(info.firmware_version)),
            )
        if int(info.servo_count) != N_SERVOS:
            raise LinkError(
                f"firmware reports {info.servo_count} servos; this host drives {N_SERVOS}"
            )
        check_reported(info, self.port)
        return info
