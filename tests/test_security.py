"""The robot obeys only its host: attacks from a second process on the SITL's pty.

The attacker is tests/security_peer.py, a separate process that opens the same pseudo-terminal
and writes frames made with pymavlink's generated rat_hil dialect (it has the port, not the
key). The SITL is paired (`rat-hil pair`, key in a --key-file; the host's copy in a temporary
RAT_HIL_DATA_DIR). Each test asserts the attack had no effect and that the firmware counter
that shows the refusal moved (docs/results/security.md has the table).

No sleeps for synchronisation: the attacker has written and exited before the counters are
read, and the GET_STATUS that reads them is parsed after its frames (one pty, in order); the
firmware's state in that answer is the state after the attack. Wall-clock timings (the
watchdog's trip in seconds) are rat_hil.bench.fault_timing's.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from rat_hil.deploy.telemetry import read_log
from rat_hil.link.codec import Codec
from rat_hil.link.errors import FirmwareRefused
from rat_hil.link.pairing import pair
from rat_hil.link.transport import SerialTransport
from rat_hil.robot.link import LinkRobot
from rat_hil.sim.sitl import SitlProcess

pytestmark = pytest.mark.timeout(120)
PEER = [sys.executable, str(Path(__file__).with_name("security_peer.py"))]
DEPLOY = [sys.executable, "-m", "rat_hil.cli.main", "deploy"]
DEFAULT_CAL_HASH = "909f65bd"


# ---- helpers --------------------------------------------------------------------------------
def peer(
    path: str, frames: list[bytes], interval: float = 0.0, repeat: int = 1, wait: bool = True
) -> subprocess.Popen:
    """Run the attacker process: it writes `frames` into the pty."""
    proc = subprocess.Popen(
        [*PEER, path, str(interval), str(repeat)], stdin=subprocess.PIPE, text=True
    )
    assert proc.stdin is not None
    proc.stdin.write("".join(f.hex() + "\n" for f in frames))
    proc.stdin.close()
    if wait:
        assert proc.wait(timeout=60) == 0
    return proc


def forge(name: str, sysid: int = 255, compid: int = 190, **fields) -> bytes:
    """An unsigned frame as the attacker makes it (the host's own ids: impersonation)."""
    return Codec(sysid, compid).pack(name, **fields)


def states(sitl: SitlProcess, after: int = 0) -> list[str]:
    return [e["state"] for e in sitl.events[after:] if e["event"] == "state"]


def status(path: str):  # noqa: ANN201 - a RAT_STATUS
    """The firmware's counters, read with an unsigned GET_STATUS (read-only: anyone may)."""
    t = SerialTransport(path)
    t.open()
    try:
        codec = Codec(250, 1)
        t.write(codec.pack("rat_command", command=6, param=0))
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            for m in codec.feed(t.read(0.05)):
                if m.get_type() == "RAT_STATUS":
                    return m
        raise AssertionError("no RAT_STATUS")
    finally:
        t.close()


class RecordingTransport(SerialTransport):
    """The host's own transport, keeping every frame it wrote (what an eavesdropper records)."""

    def __init__(self, port: str) -> None:
        super().__init__(port)
        self.written: list[bytes] = []

    def write(self, data: bytes) -> None:
        self.written.append(bytes(data))
        super().write(data)


def moves_or_configures(frame: bytes) -> bool:
    """A frame the firmware accepts only from its session's host: not a read-only request and
    not a stop (DISARM/FAULT: obeyed from anyone), which are never refused."""
    (m,) = Codec(1, 1).feed(frame)
    return not (m.get_type() == "RAT_COMMAND" and int(m.command) in (2, 4, 5, 6, 11)) and (
        m.get_type() != "RAT_CALIB_GET"
    )


def kinds(frames: list[bytes]) -> list[str]:
    codec = Codec(1, 1)
    out = []
    for f in frames:
        out += [m.get_type() for m in codec.feed(f)]
    return out


@pytest.fixture()
def data_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    d = tmp_path / "data"
    monkeypatch.setenv("RAT_HIL_DATA_DIR", str(d))  # the host's key store (and deploy's)
    return d


@pytest.fixture()
def paired(tmp_path: Path, data_dir: Path) -> Iterator[SitlProcess]:
    with SitlProcess("plane", "--key-file", str(tmp_path / "sitl.key")) as sitl:
        result = pair(sitl.path)
        assert Path(result.key_path).is_file() and (tmp_path / "sitl.key").is_file()
        yield sitl


# ---- pairing ----------------------------------------------------------------------------------
def test_pairing_makes_the_host_sign_and_the_firmware_refuse_unsigned(
    paired: SitlProcess, data_dir: Path
) -> None:
    robot = LinkRobot(paired.path).connect()
    assert robot.codec.signing and "signing" in robot.info.capabilities
    robot.reset()
    for _ in range(5):
        robot.step(np.zeros(8))
    st = robot.request_status()
    robot.close()
    # only our own unsigned hellos (identify, read the challenge): pair's proof, our connect
    assert st.rx_unsigned == 2
    assert st.rx_bad_signature == st.rx_replayed == st.rx_foreign == 0
    # another host without the key cannot even open a session
    (data_dir / "robots" / "00000000" / "signing.key").rename(data_dir / "stolen.key")
    with pytest.raises(Exception, match="is paired"):
        LinkRobot(paired.path).connect()
    # nor with a wrong key
    with pytest.raises(Exception, match="another key"):
        LinkRobot(paired.path, signing_key=bytes(range(32))).connect()
    assert status(paired.path).rx_bad_signature >= 1


# ---- the attacks --------------------------------------------------------------------------------
def test_attack_arm_without_a_session(paired: SitlProcess) -> None:
    """After a normal session ended, another process arms: hello + arm, unsigned."""
    robot = LinkRobot(paired.path).connect()
    robot.reset()
    robot.step(np.zeros(8))
    robot.close()  # disarm: the session ends
    seen = len(paired.events)
    before = status(paired.path)
    peer(
        paired.path,
        [
            forge("rat_command", command=1, param=0),  # ARM alone
            forge("rat_hello", nonce=7, protocol_version=1),
            forge("rat_command", command=1, param=0),
        ],
    )
    after = status(paired.path)
    assert "ARMED" not in states(paired, seen)
    assert after.state == 0 and after.rx_unsigned - before.rx_unsigned == 3
    assert after.sessions == before.sessions  # no session was opened


def test_attack_arm_without_a_session_unpaired(tmp_path: Path) -> None:
    """Even without signing, the handshake of an earlier session does not survive."""
    with SitlProcess("plane") as sitl:
        robot = LinkRobot(sitl.path).connect()
        robot.reset()
        robot.step(np.zeros(8))
        robot.close()
        seen = len(sitl.events)
        before = status(sitl.path)
        peer(sitl.path, [forge("rat_command", command=1, param=0)])
        after = status(sitl.path)
    assert "ARMED" not in states(sitl, seen)
    assert after.state == 0 and after.no_session - before.no_session == 1


def test_attack_replayed_signed_hello_and_arm(paired: SitlProcess, tmp_path: Path) -> None:
    """Everything the host signed, recorded and written again: after its session, and after a
    restart of the SITL (the newest timestamp survives in the key file)."""
    transport = RecordingTransport(paired.path)
    robot = LinkRobot(transport).connect()
    robot.reset()
    for _ in range(3):
        robot.step(np.full(8, 0.3))
    robot.close()
    signed = [f for f in transport.written if len(f) > 2 and f[2] & 1]  # incompat: signed
    assert {"RAT_HELLO", "RAT_COMMAND", "RAT_CONFIG_SET", "RAT_ACTION"} <= set(kinds(signed))
    seen = len(paired.events)
    before = status(paired.path)
    peer(paired.path, signed)
    after = status(paired.path)
    assert "ARMED" not in states(paired, seen) and after.state == 0
    refusable = [f for f in signed if moves_or_configures(f)]
    assert after.rx_replayed - before.rx_replayed == len(refusable) >= 5
    assert after.sessions == before.sessions  # no session was opened
    # a restart: the firmware has forgotten the streams, not the newest timestamp
    paired.stop()
    with SitlProcess("plane", "--key-file", str(tmp_path / "sitl.key")) as again:
        peer(again.path, signed)
        st = status(again.path)
        assert "ARMED" not in states(again) and st.state == 0
        assert st.rx_replayed == len(refusable)
        assert st.sessions == 0


def test_attack_inject_actions_into_a_running_deploy(paired: SitlProcess, tmp_path: Path) -> None:
    """Full-deflection actions (unsigned, and with the host's ids) and replayed signed actions
    of an earlier session, 20 per second into a running `rat-hil deploy`."""
    transport = RecordingTransport(paired.path)
    old = LinkRobot(transport).connect()
    old.reset()
    for _ in range(5):
        old.step(np.full(8, 0.9))
    old.close()
    replays = [f for f in transport.written if f[2] & 1 and kinds([f]) == ["RAT_ACTION"]]
    forged = [forge("rat_action", cluster_id=k, action=[1.0, -1.0] * 4) for k in range(1, 60)]
    log = tmp_path / "deploy.mcap"
    dep = subprocess.Popen(
        [
            *DEPLOY,
            "--gait",
            "--port",
            paired.path,
            "--clusters",
            "150",
            "--log",
            str(log),
            "--json",
            "--quiet",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        paired.wait_event(lambda e: e["event"] == "state" and e["state"] == "RUNNING", 30)
        attack = peer(paired.path, forged + replays * 4, interval=0.05, wait=False)
        out, err = dep.communicate(timeout=60)
        attack.wait(timeout=30)
    finally:
        if dep.poll() is None:
            dep.kill()
    report = json.loads(out)
    assert dep.returncode == 0, err
    fw = report["firmware"]
    # the share of the attack that fell into the run (the attacker starts a little late)
    assert fw["rx_unsigned"] >= 10 and fw["rx_replayed"] >= 1
    assert fw["no_session"] == fw["rx_foreign"] == 0
    # no servo ever went to the attacker's full deflection (+-pi/2): the gait stays inside
    # +-0.8 of the range (the firmware's servo angles, from its pulses, in the tick log)
    q = np.array([m["servo_targets"] for m in read_log(log)["/tick"]], float)
    assert len(q) > 100 and np.abs(q).max() < 0.8 * np.pi / 2


def test_attack_rewrite_calibration(paired: SitlProcess) -> None:
    """Reverse servo 3 (direction -1) while the host is connected (disarmed, in its session)."""
    robot = LinkRobot(paired.path).connect()
    reverse = forge(
        "rat_calib_set",
        centre_us=1500.0,
        us_per_rad=509.3,
        min_rad=-1.5,
        max_rad=1.5,
        min_us=700,
        max_us=2300,
        servo=3,
        direction=-1,
    )
    peer(paired.path, [reverse])
    st = robot.request_status()  # parsed after the forged frame (written first, one pty)
    robot.close()
    assert st.rx_unsigned >= 2  # our first hello and the forged calibration
    check = LinkRobot(paired.path).connect()
    assert check.info.calibration_hash == DEFAULT_CAL_HASH
    check.close()


@pytest.mark.parametrize("with_key", [True, pytest.param(False, marks=pytest.mark.extended)])
def test_attack_keep_the_watchdog_alive_after_the_host_died(
    tmp_path: Path, data_dir: Path, with_key: bool
) -> None:
    """The host stops mid-run; another process sends heartbeats at 20 Hz (unsigned with the
    host's ids and replayed signed ones; unpaired: with its own ids). The watchdog trips."""
    args = ["--key-file", str(tmp_path / "sitl.key")] if with_key else []
    with SitlProcess("plane", "--realtime", *args) as sitl:
        if with_key:
            pair(sitl.path)
        transport = RecordingTransport(sitl.path)
        robot = LinkRobot(transport, lockstep=False).connect()
        robot.reset()
        for _ in range(10):
            robot.step(np.zeros(8))
            robot.keepalive()
        beats = [f for f in transport.written if kinds([f]) == ["RAT_HEARTBEAT"]]
        sysid = 255 if with_key else 254  # paired: impersonate the host; else its own ids
        fake = forge("rat_heartbeat", sysid=sysid, tick=0, flags=0, node=1, state=0)

        def refused(st) -> int:  # noqa: ANN001 - a RAT_STATUS
            return st.rx_unsigned + st.rx_replayed + st.rx_foreign

        before = refused(robot.request_status())
        # unpaired, the host's own beats replayed are the host's (nothing tells them apart:
        # that is what pairing is for), so only the foreign sender's are sent there
        frames = [fake, *beats[-3:]] if with_key else [fake] * 4
        attack = peer(sitl.path, frames, interval=0.05, repeat=15, wait=False)
        # the host lives until the firmware has refused the attacker's first frame (its
        # status requests feed the watchdog as its heartbeats do); hang guard: 10 s
        deadline = time.monotonic() + 10
        while True:
            st = robot.request_status()
            if refused(st) > before:
                break
            assert time.monotonic() < deadline, f"the attacker's frames never arrived: {st}"
            robot.idle(0.05)  # heartbeats while waiting
        seen = len(sitl.events)
        # the host is dead from here: nothing more from it (its port stays open)
        event = sitl.wait_event(
            lambda e: e["event"] == "state" and e["state"] == "DISARMED", 5, after=seen
        )
        attacking = attack.poll() is None  # 15 x 4 frames 50 ms apart: 3 s of them
        attack.wait(timeout=30)
        transport.close()
        st = status(sitl.path)
    assert attacking  # the attacker's heartbeats were still coming when the watchdog tripped
    assert event["watchdog_trips"] == 1
    # 250 ms at 60 Hz, free running: the frames since the host's last one, all counted; none
    # of the attacker's restarted the count (its trip in seconds: bench.fault_timing)
    assert event["watchdog_frames"] == event["frames_since_host"] == 15, event
    if with_key:
        assert st.rx_unsigned >= 10 and st.rx_replayed >= 3
    else:  # from another sender: ignored while the session lasts, refused after it
        assert st.rx_foreign >= 3 and st.rx_foreign + st.no_session >= 10
    print(
        f"watchdog trip {'(paired)' if with_key else '(unpaired)'}: "
        f"{event['watchdog_frames']} frames after the host's last frame"
    )


def test_attack_disable_the_watchdog(paired: SitlProcess) -> None:
    """An unsigned RAT_CONFIG_SET watchdog 0; and the host itself asking for 0 or 70000."""
    peer(
        paired.path,
        [
            forge(
                "rat_config_set",
                watchdog_ticks=0,
                n_step=5,
                obs_mode=0,
                lockstep=0,
                telemetry=0,
                hil=0,
                arm_slew_us=0,
            )
        ],
    )
    assert status(paired.path).rx_unsigned >= 1
    for ticks in (0, 1, 31, 65535):  # signed and in its session: still refused
        with pytest.raises(FirmwareRefused, match="INVALID"):
            LinkRobot(paired.path, watchdog_ticks=ticks).connect()
    robot = LinkRobot(paired.path).connect()
    assert robot.watchdog_ticks == 15  # each session sets it explicitly
    robot.close()
    cmd = [*DEPLOY, "--gait", "--port", paired.path, "--watchdog-ticks", "0", "--json", "--quiet"]
    rc = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert rc.returncode == 4 and "INVALID" in json.loads(rc.stdout)["message"]


def test_an_unsigned_stop_is_obeyed(paired: SitlProcess) -> None:
    """The decision: DISARM and FAULT are obeyed from anyone (they fail safe), and counted."""
    robot = LinkRobot(paired.path).connect()
    robot.reset()
    robot.step(np.zeros(8))
    seen = len(paired.events)
    peer(paired.path, [forge("rat_command", sysid=42, command=2, param=0)])
    paired.wait_event(lambda e: e["event"] == "state" and e["state"] == "DISARMED", 3, after=seen)
    assert robot.request_status().unsigned_stops == 1  # (GET_STATUS: read-only, allowed)
    robot.close()


# ---- standard MAVLink interoperability -----------------------------------------------------------
def test_generic_mavlink_tools_see_the_robot(tmp_path: Path) -> None:
    """pymavlink's mavutil with the standard `common` dialect (not ours) finds the robot by its
    standard HEARTBEAT and takes it for a vehicle (target system 1); the state is in
    custom_mode and SAFETY_ARMED in base_mode."""
    script = (
        "import os, sys, json\n"
        "os.environ['MAVLINK20'] = '1'\n"
        "from pymavlink import mavutil\n"
        "mavutil.set_dialect('common')\n"
        "m = mavutil.mavlink_connection(sys.argv[1], baud=1000000)\n"
        "hb = m.wait_heartbeat(timeout=5)\n"
        "print(json.dumps({'type': hb.type, 'autopilot': hb.autopilot, 'base_mode': hb.base_mode,"
        " 'custom_mode': hb.custom_mode, 'target': [m.target_system, m.target_component]}))\n"
    )
    with SitlProcess("plane") as sitl:
        out = subprocess.run(
            [sys.executable, "-c", script, sitl.path], capture_output=True, text=True, timeout=60
        )
    assert out.returncode == 0, out.stderr
    hb = json.loads(out.stdout)
    assert hb["target"][0] == 1 and hb["type"] == 0 and hb["custom_mode"] == 0  # DISARMED
    assert not hb["base_mode"] & 128  # MAV_MODE_FLAG_SAFETY_ARMED: not armed


def test_pair_cli_rekeys_and_unpairs(
    paired: SitlProcess, data_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from rat_hil.cli.main import main as cli_main

    key_file = data_dir / "robots" / "00000000" / "signing.key"
    first = key_file.read_bytes()
    assert cli_main(["pair", "--port", paired.path]) == 0
    assert "re-keyed" in capsys.readouterr().out and key_file.read_bytes() != first
    LinkRobot(paired.path).connect().close()  # the new key works
    with pytest.raises(Exception, match="another key"):  # a host with the old key is refused
        LinkRobot(paired.path, signing_key=first).connect()
    assert cli_main(["pair", "--port", paired.path, "--unpair"]) == 0
    assert "unpaired" in capsys.readouterr().out and not key_file.exists()
    robot = LinkRobot(paired.path).connect()  # unpaired: unsigned frames work again
    assert not robot.codec.signing
    robot.close()
    # an unpaired robot can be paired by anyone (the bench); a paired one only with its key
    key_file.parent.mkdir(parents=True, exist_ok=True)
    assert cli_main(["pair", "--port", paired.path]) == 0
    key_file.unlink()
    assert cli_main(["pair", "--port", paired.path]) == 4
    assert "does not have" in capsys.readouterr().err
