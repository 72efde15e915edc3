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
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rat_hil.link import keys
from rat_hil.link.can_record import RECORD_LEN, frame_of
from rat_hil.link.codec import Codec
from rat_hil.link.errors import LinkTimeout
from rat_hil.link.pairing import pair
from rat_hil.link.transport import SerialTransport, transport_for
from rat_hil.robot.link import LinkRobot
from rat_hil.sim.sitl import SitlProcess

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
    out = subprocess.run(
        [*DEPLOY, "--gait", "--port", port, "--clusters", str(clusters), "--json", "--quiet"],
        capture_output=True,
        text=True,
        timeout=120,
    )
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


def status_when(path: str, done: Callable[[Any], bool], timeout_s: float = 20.0) -> Any:
    """The firmware's counters (status()) once `done` holds of them: the frames written to it
    before were all taken. At the bound, the last ones read (the assertions say what differs)."""
    deadline = time.monotonic() + timeout_s
    while True:
        st = status(path)
        if done(st) or time.monotonic() > deadline:
            return st
        time.sleep(0.05)  # (the poll's pace)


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
        st = status_when(again.path, lambda st: st.rx_replayed + st.no_session >= len(refusable))
        assert "ARMED" not in states(again) and "RUNNING" not in states(again)
        assert st.sessions == 0 and st.state == 0
        # the hello: a stale challenge (or an old timestamp); the rest: no session or replayed
        assert st.rx_replayed >= 1
        assert st.rx_replayed + st.no_session == len(refusable)
        # the owner is not locked out
        rc, report, err = deploy(again.path)
        assert rc == 0, err
    print(
        f"replay after SIGKILL: {len(refusable)} frames refused (rx_replayed "
        f"{st.rx_replayed}, no_session {st.no_session}), sessions 0"
    )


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
    frames = [frame_of(records[i : i + RECORD_LEN]) for i in range(0, len(records), RECORD_LEN)]
    node = tmp_path / "node"
    with SitlProcess("plane", "--can", "--key-file", key_file, "--can-node", str(node)) as again:
        bus = can.Bus(interface="slcan", channel=str(node), bitrate=500_000, sleep_after_open=0)
        try:
            for f in frames:
                bus.send(can.Message(arbitration_id=f.can_id, data=f.data, is_extended_id=False))
        finally:
            bus.shutdown()
        robot = LinkRobot(again.port).connect()  # the owner, afterwards
        # (the foreign node's frames and ours cross two ptys: wait until its are all taken)
        deadline = time.monotonic() + 20.0
        st = robot.request_status()
        while st.rx_replayed + st.no_session < 8 and time.monotonic() < deadline:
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
        sitl.wait_event(lambda e: e["event"] == "state" and e["state"] == "DISARMED", after=seen)
        robot.transport.close()  # (the owner's process went away)
        st = status(sitl.path)
        assert st.state == 0 and st.fault == 0 and st.unsigned_stops == 1  # safe, not latched
        assert "FAULT" not in states(sitl, seen)
        rc, report, err = deploy(sitl.path)
        assert rc == 0, err
        assert "1 stop(s) (DISARM/FAULT) from outside a session" in err  # deploy says so
        # the session's own host still latches FAULT; deploy refuses it, or clears it when
        # asked, and says what it cleared
        robot = LinkRobot(sitl.path).connect()
        robot._command(4, "FAULT")
        robot.transport.close()
        rc, report, err = deploy(sitl.path)
        assert rc == 4 and "FAULT" in report["message"] and "--clear-fault" in report["message"]
        out = subprocess.run(
            [
                *DEPLOY,
                "--gait",
                "--port",
                sitl.path,
                "--clusters",
                "10",
                "--json",
                "--quiet",
                "--clear-fault",
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert out.returncode == 0, out.stderr
        assert any("RAT_FAULT_HOST" in w for w in json.loads(out.stdout)["warnings"])


def test_owner_deploys_after_a_strangers_unsigned_fault_on_can(
    tmp_path: Path, data_dir: Path
) -> None:
    """The same on CAN: a foreign slcan node sends one unsigned RAT_COMMAND FAULT frame (made
    with cantools from the DBC, not by the host's codec) during the owner's paired session."""
    import can
    import cantools

    db = cantools.database.load_file(
        str(Path(__file__).resolve().parents[1] / "firmware" / "protocol" / "rat_hil.dbc")
    )
    fault = db.get_message_by_name("RAT_COMMAND_0")
    node = tmp_path / "node"
    with SitlProcess(
        "plane", "--can", "--key-file", str(tmp_path / "sitl.key"), "--can-node", str(node)
    ) as sitl:
        pair(sitl.port)
        robot = LinkRobot(sitl.port).connect()
        robot.reset()
        robot.step(np.zeros(8))
        seen = len(sitl.events)
        bus = can.Bus(interface="slcan", channel=str(node), bitrate=500_000, sleep_after_open=0)
        try:
            bus.send(
                can.Message(
                    arbitration_id=fault.frame_id,
                    is_extended_id=False,
                    data=fault.encode({"command": 4, "param": 0}),
                )
            )  # FAULT
        finally:
            bus.shutdown()
        sitl.wait_event(lambda e: e["event"] == "state" and e["state"] == "DISARMED", after=seen)
        robot.transport.close()  # (the owner's process went away; close() would send a stop)
        robot = LinkRobot(sitl.port).connect()
        st = robot.request_status()
        robot.transport.close()
        assert st.state == 0 and st.fault == 0 and st.unsigned_stops == 1  # safe, not latched
        assert "FAULT" not in states(sitl, seen)
        rc, report, err = deploy(sitl.port)
        assert rc == 0, err
        assert "1 stop(s) (DISARM/FAULT) from outside a session" in err


def test_deploy_warns_loudly_on_an_unpaired_robot() -> None:
    with SitlProcess("plane") as sitl:
        rc, report, err = deploy(sitl.path, clusters=5)
    assert rc == 0, err
    assert "NOT PAIRED" in err and any("NOT PAIRED" in w for w in report["warnings"])


# ---- 3. a timestamp far ahead ----------------------------------------------------------------
def test_owner_deploys_after_one_future_timestamp_frame(tmp_path: Path, data_dir: Path) -> None:
    with SitlProcess("plane", "--key-file", str(tmp_path / "sitl.key")) as sitl:
        pair(sitl.path)
        key = keys.load_key(0)
        assert key is not None
        before = status(sitl.path)
        ahead = keys.signing_timestamp_now() + DAY  # a host whose clock jumped a day ahead
        peer(
            sitl.path,
            [
                signed(key, ahead, "rat_hello", nonce=5, protocol_version=1),
                signed(key, ahead + 1, "rat_command", command=1, param=0),
            ],
        )
        st = status_when(sitl.path, lambda st: st.rx_future >= 2)
        assert st.rx_future == 2 and st.sessions == before.sessions and st.state == 0
        rc, report, err = deploy(sitl.path)
        assert rc == 0, err


def test_a_host_whose_clock_was_ahead_has_a_keyed_way_back(tmp_path: Path, data_dir: Path) -> None:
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
                info = next((m for m in c.feed(t.read(0.05)) if m.get_type() == "RAT_INFO"), None)
            assert info is not None
            ahead = keys.signing_timestamp_now() + DAY
            t.write(signed(key, ahead, "rat_hello", nonce=info.challenge, protocol_version=1))
            # its answer: the firmware took the hello (and the timestamp with it)
            answer, deadline = None, time.monotonic() + 3
            while answer is None and time.monotonic() < deadline:
                answer = next(
                    (
                        m
                        for m in c.feed(t.read(0.05))
                        if m.get_type() == "RAT_INFO" and m.nonce == info.challenge
                    ),
                    None,
                )
            assert answer is not None and answer.session_nonce == info.challenge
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


# each loss once in the default run (8 s a case), the other two cases in the extended tier
@pytest.mark.parametrize(
    ("first", "drop"),
    [
        (True, "frame"),
        (False, "ack"),
        pytest.param(True, "ack", marks=pytest.mark.extended),
        pytest.param(False, "frame", marks=pytest.mark.extended),
    ],
)
def test_a_lost_pairing_frame_or_ack_recovers(
    tmp_path: Path, data_dir: Path, drop: str, first: bool
) -> None:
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


# ---- 6. smaller items ----------------------------------------------------------------------------
class LyingFirmware:
    """A transport that acknowledges the host's configuration and then reports another
    watchdog in RAT_CONFIG (a broken or hostile firmware)."""

    name = "lying"

    def __init__(self, reported_watchdog: int) -> None:
        self.fw, self.host = Codec(1, 1), Codec(255, 190)
        self.watchdog = reported_watchdog
        self.out = b""
        self.is_open = False

    def open(self) -> None:
        self.is_open = True

    def close(self) -> None:
        self.is_open = False

    def read(self, timeout_s: float) -> bytes:
        out, self.out = self.out, b""
        if not out:  # a read waits (briefly) when nothing came: Transport.read's contract
            time.sleep(min(timeout_s, 0.01))
        return out

    def write(self, data: bytes) -> None:
        for m in self.host.feed(data):
            if m.get_type() == "RAT_HELLO":
                self.out += self.fw.pack(
                    "rat_info",
                    nonce=m.nonce,
                    firmware_version=0x100,
                    robot_id=0,
                    capabilities=0,
                    calibration_hash=0,
                    tick_hz=60.0,
                    protocol_version=1,
                    watchdog_ticks=15,
                    servo_count=8,
                    n_step=5,
                    obs_mode=0,
                    state=0,
                    policy_id=b"",
                    flags=0,
                    session_nonce=0,
                    challenge=0,
                )
            elif m.get_type() == "RAT_CONFIG_SET":
                self.out += self.fw.pack(
                    "rat_command_ack", tick=0, flags=0, command=0, result=0, state=0
                )
                self.out += self.fw.pack(
                    "rat_config",
                    tick_hz=60.0,
                    watchdog_ticks=self.watchdog,
                    n_step=m.n_step,
                    obs_mode=m.obs_mode,
                    lockstep=m.lockstep,
                    telemetry=m.telemetry,
                    hil=0,
                    arm_slew_us=0,
                )


@pytest.mark.parametrize("reported", [0, 65535, 14])
def test_a_robot_reporting_another_watchdog_is_not_armed(reported: int) -> None:
    from rat_hil.link.errors import FirmwareRefused

    with pytest.raises(FirmwareRefused, match="watchdog or timing"):
        LinkRobot(LyingFirmware(reported), connect_timeout_s=1.0).connect()  # type: ignore[arg-type]


def test_free_running_steps_do_not_resend_every_action() -> None:
    """Free running, a cluster's state comes a whole cluster after its action: waiting for it
    is not a stall that re-sends the action (it was 132 of 132), and a re-send is encoded
    anew (the same unsigned frame after a heartbeat counted 255 skipped sequence numbers)."""
    with SitlProcess("plane", "--realtime") as sitl:
        robot = LinkRobot(sitl.path, lockstep=False).connect()
        robot.reset()
        for _ in range(60):
            robot.step(np.zeros(8))
        st = robot.request_status()
        resent = robot.resent_actions
        robot.close()
    assert resent <= 6, resent  # 0 on an idle machine; a loaded one may lose a few
    assert st.seq_skipped <= resent  # not 255 per re-send
    print(f"free running, 60 clusters: {resent} actions re-sent, seq_skipped {st.seq_skipped}")


# ---- 5. robot-to-host authentication on CAN ------------------------------------------------------
def wait_on_bus(bus: Any, frames: list[tuple[int, bytes]], timeout_s: float = 20.0) -> None:
    """Read a bus node until each of `frames` (id, data) went by."""
    pending = list(frames)
    deadline = time.monotonic() + timeout_s
    while pending:
        left = deadline - time.monotonic()
        assert left > 0, f"{len(pending)} of {len(frames)} frames never came by on the bus"
        m = bus.recv(timeout=min(left, 0.5))
        if m is not None and (m.arbitration_id, bytes(m.data)) in pending:
            pending.remove((m.arbitration_id, bytes(m.data)))


def test_forged_can_cluster_states_are_refused_and_counted(tmp_path: Path, data_dir: Path) -> None:
    """A foreign slcan node sends the firmware's RAT_CLUSTER_STATE with a 90 degree roll right
    before each of the host's actions (so it arrives first), without RAT_FW_AUTH, and with one
    of a made-up MAC: a paired host takes neither (counted as forged); the states it takes are
    the firmware's (upright), and the run goes on."""
    import can

    from rat_hil.link import messages as lm
    from rat_hil.link.can_codec import FIRMWARE, CanCodec

    forger = CanCodec(FIRMWARE)  # the firmware's layout, as any node can send it
    roll = (0.7071, 0.7071, 0.0, 0.0)
    node, watch_node = tmp_path / "node", tmp_path / "watch"
    with SitlProcess(
        "plane",
        "--can",
        "--key-file",
        str(tmp_path / "sitl.key"),
        "--can-node",
        str(node),
        "--can-node",
        str(watch_node),  # a reader: it sees the forgery on the bus, as the host's adapter does
    ) as sitl:
        pair(sitl.port)
        bus = can.Bus(interface="slcan", channel=str(node), bitrate=500_000, sleep_after_open=0)
        watch = can.Bus(
            interface="slcan", channel=str(watch_node), bitrate=500_000, sleep_after_open=0
        )
        try:
            robot = LinkRobot(sitl.port).connect()
            robot.reset()
            quats = []
            for k in range(20):
                fake = lm.ClusterReport(
                    cluster_id=robot._cluster_id,
                    tick=0,
                    vel=(0.0,) * 3,
                    gyro=(0.0,) * 3,
                    quat=roll,
                    flags=0,
                    n_air=0,
                    contacts=15,
                    n_ticks=5,
                )
                frames = forger.frames(fake)
                if k % 2:  # with a RAT_FW_AUTH of a made-up MAC
                    frames.append(type(frames[0])(0x2FF, bytes(range(8))))
                for f in frames:
                    bus.send(
                        can.Message(arbitration_id=f.can_id, data=f.data, is_extended_id=False)
                    )
                # the forgery is on the bus first: the SITL relays a node's frames to every
                # other node at once, so once the reader has them the host's adapter has too
                wait_on_bus(watch, [(f.can_id, bytes(f.data)) for f in frames])
                quats.append(robot.step(np.zeros(8)).quat)
            forged = robot.codec.stats.forged
            ok = robot.codec.stats.fw_auth_ok
            robot.close()
        finally:
            bus.shutdown()
            watch.shutdown()
    q = np.array(quats)
    assert np.all(np.abs(q[:, 0]) > 0.95), q  # upright: the firmware's states, not the roll
    assert forged >= 20 and ok >= 20
    print(f"forged CAN cluster states: {forged} refused, {ok} firmware messages verified")
