"""Issue 26, "Trust 2": replay after a power cycle, lockout by one frame, key rotation that
cannot lose the robot.

The attacker is tests/security_peer.py (serial: a second process on the SITL's pty writing
frames made with pymavlink's generated dialect) or a python-can slcan node on the SITL's CAN
bus (--can-node) sending frames encoded from the DBC; a power cut is SIGKILL of the SITL. The
counters are the firmware's own (RAT_STATUS); docs/results/security.md has the table.
"""

from __future__ import annotations

import contextlib
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from rat_hil.link import keys
from rat_hil.link.can_record import RECORD_LEN, frame_of
from rat_hil.link.codec import Codec
from rat_hil.link.errors import LinkTimeout
from rat_hil.link.pairing import pair
from rat_hil.link.transport import SerialTransport, transport_for
from rat_hil.robot.link import LinkRobot
from rat_hil.sitl import SitlProcess

sys.path.insert(0, str(Path(__file__).parent))
from test_security import (  # noqa: E402 - the attacker helpers of the first trust suite
    RecordingTransport,
    forge,
    moves_or_configures,
    peer,
    states,
    status,
)

pytestmark = pytest.mark.timeout(180)
DEPLOY = [sys.executable, "-m", "rat_hil.cli.main", "deploy"]
DAY = 86400 * 100_000  # a day in MAVLink signing units (10 us)


@pytest.fixture()
def data_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    d = tmp_path / "data"
    monkeypatch.setenv("RAT_HIL_DATA_DIR", str(d))
    return d


def deploy(port: str, clusters: int = 20) -> tuple[int, dict, str]:
    out = subprocess.run([*DEPLOY, "--gait", "--port", port, "--clusters", str(clusters),
                          "--json", "--quiet"], capture_output=True, text=True,
                         timeout=120)  # fmt: skip
    return out.returncode, json.loads(out.stdout) if out.stdout.strip() else {}, out.stderr


def signed(key: bytes, timestamp: int, name: str, **fields) -> bytes:
    """A frame signed with the owner's key at a chosen timestamp (pymavlink's signing): what
    a host whose clock jumped sends."""
    c = Codec(255, 190)
    sig = c.mav.signing
    sig.secret_key = bytearray(key)
    sig.link_id = 0
    sig.timestamp = int(timestamp)
    sig.sign_outgoing = True
    return c.pack(name, **fields)


def kill(sitl: SitlProcess) -> None:
    """A power cut: SIGKILL, no clean exit (the SITL writes nothing more)."""
    assert sitl.proc is not None
    sitl.proc.send_signal(signal.SIGKILL)
    sitl.proc.wait(timeout=10)
    sitl.stop()


# ---- 1. replay after a power cycle -----------------------------------------------------------
def test_replay_after_a_power_cycle_is_refused(tmp_path: Path, data_dir: Path) -> None:
    """Record an owner's signed session, SIGKILL the SITL, restart it with the same key file,
    write the recorded frames back: never ARMED, no session, every frame refused and counted."""
    key_file = str(tmp_path / "sitl.key")
    sitl = SitlProcess("plane", "--key-file", key_file)
    sitl.start()
    try:
        pair(sitl.path)
        transport = RecordingTransport(sitl.path)
        robot = LinkRobot(transport).connect()
        robot.reset()
        for _ in range(5):
            robot.step(np.full(8, 0.3))
        # (no close: the power goes while the robot runs)
        recorded = [f for f in transport.written if len(f) > 2 and f[2] & 1]
    finally:
        kill(sitl)
        with contextlib.suppress(Exception):
            transport.close()
    refusable = [f for f in recorded if moves_or_configures(f)]
    assert len(refusable) >= 8
    with SitlProcess("plane", "--key-file", key_file) as again:
        peer(again.path, recorded)
        time.sleep(0.3)
        st = status(again.path)
        assert "ARMED" not in states(again) and "RUNNING" not in states(again)
        assert st.sessions == 0 and st.state == 0
        # the hello: a stale challenge (or an old timestamp); the rest: no session or replayed
        assert st.rx_replayed >= 1
        assert st.rx_replayed + st.no_session == len(refusable)
        # the owner is not locked out
        rc, report, err = deploy(again.path)
        assert rc == 0, err
    print(f"replay after SIGKILL: {len(refusable)} frames refused (rx_replayed "
          f"{st.rx_replayed}, no_session {st.no_session}), sessions 0")


def test_replay_after_a_power_cycle_is_refused_on_can(tmp_path: Path, data_dir: Path) -> None:
    """The same on CAN: the frames replayed by a foreign slcan node after the SITL's SIGKILL."""
    import can

    key_file = str(tmp_path / "sitl.key")
    sitl = SitlProcess("plane", "--can", "--key-file", key_file)
    sitl.start()
    try:
        pair(sitl.port)
        transport = transport_for(sitl.port, 1_000_000)
        written: list[bytes] = []
        send = transport.write
        transport.write = lambda data: (written.append(bytes(data)), send(data))[1]  # type: ignore[method-assign]
        robot = LinkRobot(transport).connect()
        robot.reset()
        for _ in range(5):
            robot.step(np.full(8, 0.3))
        records = b"".join(written)
    finally:
        kill(sitl)
        with contextlib.suppress(Exception):  # the bus died with the SITL
            transport.close()
    frames = [frame_of(records[i:i + RECORD_LEN]) for i in range(0, len(records), RECORD_LEN)]
    node = tmp_path / "node"
    with SitlProcess("plane", "--can", "--key-file", key_file, "--can-node", str(node)) as again:
        bus = can.Bus(interface="slcan", channel=str(node), bitrate=500_000, sleep_after_open=0)
        try:
            for f in frames:
                bus.send(can.Message(arbitration_id=f.can_id, data=f.data, is_extended_id=False))
                time.sleep(0.002)
        finally:
            bus.shutdown()
        time.sleep(0.3)
        robot = LinkRobot(again.port).connect()  # the owner, afterwards
        st = robot.request_status()
        robot.close()
        armed = [e for e in again.events if e["event"] == "state" and e["state"] == "ARMED"]
        assert not armed  # the owner only connected (no reset): nothing armed at all
        assert st.sessions == 1  # the owner's; the replayed hello opened none
        assert st.rx_replayed >= 1 and st.rx_replayed + st.no_session >= 8
    print(f"CAN replay after SIGKILL: rx_replayed {st.rx_replayed}, no_session {st.no_session}")


# ---- 2. an unsigned FAULT latches nothing ------------------------------------------------------
def test_owner_deploys_after_a_strangers_unsigned_fault(tmp_path: Path, data_dir: Path) -> None:
    with SitlProcess("plane", "--key-file", str(tmp_path / "sitl.key")) as sitl:
        pair(sitl.path)
        robot = LinkRobot(sitl.path).connect()
        robot.reset()
        robot.step(np.zeros(8))
        seen = len(sitl.events)
        peer(sitl.path, [forge("rat_command", sysid=42, command=4, param=0)])  # FAULT, 13 B
        sitl.wait_event(lambda e: e["event"] == "state" and e["state"] == "DISARMED",
                        after=seen)  # fmt: skip
        robot.transport.close()  # (the owner's process went away)
        st = status(sitl.path)
        assert st.state == 0 and st.fault == 0 and st.unsigned_stops == 1  # safe, not latched
        assert "FAULT" not in states(sitl, seen)
        rc, report, err = deploy(sitl.path)
        assert rc == 0, err
        # the session's own host still latches FAULT; its next session clears it
        robot = LinkRobot(sitl.path).connect()
        robot._command(4, "FAULT")
        robot.transport.close()
        again = LinkRobot(sitl.path, clear_fault=True).connect()
        assert again.cleared_fault
        again.reset()
        again.step(np.zeros(8))
        again.close()


# ---- 3. a timestamp far ahead ----------------------------------------------------------------
def test_owner_deploys_after_one_future_timestamp_frame(tmp_path: Path, data_dir: Path) -> None:
    with SitlProcess("plane", "--key-file", str(tmp_path / "sitl.key")) as sitl:
        pair(sitl.path)
        key = keys.load_key(0)
        assert key is not None
        before = status(sitl.path)
        ahead = keys.signing_timestamp_now() + DAY  # a host whose clock jumped a day ahead
        peer(sitl.path, [signed(key, ahead, "rat_hello", nonce=5, protocol_version=1),
                         signed(key, ahead + 1, "rat_command", command=1, param=0)])
        time.sleep(0.3)
        st = status(sitl.path)
        assert st.rx_future == 2 and st.sessions == before.sessions and st.state == 0
        rc, report, err = deploy(sitl.path)
        assert rc == 0, err


def test_a_host_whose_clock_was_ahead_has_a_keyed_way_back(tmp_path: Path,
                                                           data_dir: Path) -> None:  # fmt: skip
    """A whole session from a host a day ahead (its hello carried the challenge: adopted); the
    clock is then put right. The robot refuses the hello as too old, says where it is, and
    the host signs from there with its key: deploy works, no re-pair, no re-flash."""
    with SitlProcess("plane", "--key-file", str(tmp_path / "sitl.key")) as sitl:
        pair(sitl.path)
        key = keys.load_key(0)
        assert key is not None
        t = SerialTransport(sitl.path)
        t.open()
        try:
            c = Codec(250, 1)
            t.write(c.pack("rat_hello", nonce=9, protocol_version=1))
            deadline = time.monotonic() + 3
            info = None
            while info is None and time.monotonic() < deadline:
                info = next((m for m in c.feed(t.read(0.05)) if m.get_type() == "RAT_INFO"),
                            None)  # fmt: skip
            assert info is not None
            ahead = keys.signing_timestamp_now() + DAY
            t.write(signed(key, ahead, "rat_hello", nonce=info.challenge, protocol_version=1))
            time.sleep(0.3)
        finally:
            t.close()
        st = status(sitl.path)
        assert st.rx_future == 0 and st.rx_replayed == 0  # fresh by the challenge: adopted
        texts: list[str] = []
        robot = LinkRobot(sitl.path, on_text=texts.append).connect()
        assert robot.clock_resyncs == 1
        assert any("too old, robot at" in x for x in texts), texts
        robot.reset()
        robot.step(np.zeros(8))
        robot.close()


# ---- 4. key rotation as a transaction ----------------------------------------------------------
class Lossy(SerialTransport):
    """The host's transport, losing the RAT_SETUP_SIGNING frame (drop_frame) or everything the
    firmware sends for a second after it (drop_ack: the acknowledgement is lost)."""

    def __init__(self, port: str, drop: str) -> None:
        super().__init__(port)
        self.drop = drop
        self.deaf_until = 0.0
        self.dropped = 0

    def write(self, data: bytes) -> None:
        kinds = [m.get_type() for m in Codec(1, 1).feed(data)]
        if "RAT_SETUP_SIGNING" in kinds and self.dropped == 0:
            self.dropped += 1
            if self.drop == "frame":
                return
            self.deaf_until = time.monotonic() + 1.0
        super().write(data)

    def read(self, timeout_s: float) -> bytes:
        data = super().read(timeout_s)
        return b"" if time.monotonic() < self.deaf_until else data


@pytest.mark.parametrize("drop", ["frame", "ack"])
@pytest.mark.parametrize("first", [True, False])
def test_a_lost_pairing_frame_or_ack_recovers(tmp_path: Path, data_dir: Path, drop: str,
                                              first: bool) -> None:  # fmt: skip
    """The pairing frame, or its acknowledgement, is lost (first pairing and re-keying): pair
    fails, the host still holds a key the robot has, and the next pair and deploy work."""
    with SitlProcess("plane", "--key-file", str(tmp_path / "sitl.key")) as sitl:
        if not first:
            pair(sitl.path)
        before = keys.load_key(0)
        lossy = Lossy(sitl.path, drop)
        lossy.open()
        with pytest.raises(LinkTimeout):
            pair(sitl.path, transport=lossy, timeout_s=0.8)
        lossy.close()
        assert lossy.dropped == 1
        assert keys.load_key(0) == before  # the current key was never moved aside
        assert keys.load_pending_key(0) is not None
        # deploy recovers by itself (it tries the pending key when the current one fails)
        rc, report, err = deploy(sitl.path)
        assert rc == 0, err
        # and pair resolves what is left and works
        res = pair(sitl.path)
        assert keys.load_pending_key(0) is None and keys.load_key(0) is not None
        assert res.key_path
        rc, report, err = deploy(sitl.path)
        assert rc == 0, err
