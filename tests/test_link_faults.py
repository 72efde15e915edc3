"""Faults on the link, end to end over the SITL's pty; each test asserts the outcome.

The outcomes are counts, states and frames (firmware counters, the SITL's frame numbers, cluster
ids, the host's stall and resend counts), never wall-clock durations: how long a watchdog trip,
a link loss or a recovery takes in real time is measured by rat_hil.bench.fault_timing
(docs/results/fault_timing.md).

Byte-level faults (garbage, bit flips, truncated frames, replayed or skipped sequence numbers)
are written raw into the pty between valid frames, so they hit the firmware's C receive path.
The reference for "nothing changed" is SimRobot with the SITL's servo chain, which agrees with
LinkRobot+SITL bitwise on a clean link (tests/test_sitl_link.py).
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest
from link_faults import (
    DOUBLED_ACTIONS_DROPPED,
    N_STEPS,
    Reference,
    record_writes,
    reference_run,
    run_with_injection,
    same,
)
from links import LINKS, serial_only, sitl_args

from rat_hil.bench.fault_timing import CorruptingReads
from rat_hil.link.errors import LinkClosed, LinkError
from rat_hil.link.messages import Action, Heartbeat
from rat_hil.link.transport import transport_for
from rat_hil.robot.link import LinkRobot
from rat_hil.sim.sitl import SitlProcess

pytestmark = pytest.mark.timeout(90)

FW_FLAG_SEQ_GAP = 1 << 8


@pytest.fixture(scope="module", params=LINKS)
def link(request: pytest.FixtureRequest) -> str:
    """The link every SITL test here runs on: serial (MAVLink) and slcan (CAN)."""
    return request.param


@pytest.fixture(scope="module")
def shared_sitl(link: str) -> Iterator[SitlProcess]:
    """One SITL for the faults that leave it usable."""
    with SitlProcess("plane", *sitl_args(link)) as proc:
        yield proc


@pytest.fixture()
def own_sitl(link: str) -> Iterator[SitlProcess]:
    """A fresh SITL for the faults that kill, unplug or starve it."""
    with SitlProcess("plane", *sitl_args(link)) as proc:
        yield proc


@pytest.fixture(scope="module")
def reference() -> Reference:
    return reference_run()


def disarm_events(sitl: SitlProcess, after: int) -> list[dict]:
    return [e for e in sitl.events[after:] if e["event"] == "state" and e["state"] == "DISARMED"]


def test_garbage_between_frames_changes_nothing(shared_sitl: SitlProcess, reference) -> None:
    serial_only(shared_sitl, "bytes between MAVLink frames (CAN: lost segments, foreign frames)")
    rng = np.random.default_rng(1)

    def inject(robot: LinkRobot, k: int) -> None:
        junk = bytearray(rng.integers(0, 256, int(rng.integers(1, 120)), dtype=np.uint8))
        if k % 4 == 0:  # a fake start marker with a long length: it swallows what follows
            junk[:3] = bytes([0xFD, 0xF0, 0x00])
        robot.transport.write(bytes(junk))

    robot, states, _ = run_with_injection(shared_sitl, reference, inject)
    status = robot.request_status()
    robot.close()
    assert all(same(s, r) for s, r in zip(states, reference[1], strict=True))
    assert status.rx_errors >= N_STEPS // 4  # the firmware saw and dropped the junk
    # a swallowed action was recovered by the firmware itself within a tick: its parser finds
    # the complete action inside the fake candidate at the next frame (or, if the action is
    # not complete yet, the partial-frame timeout drops the candidate), not by a host flush
    # (none is written) or a host timeout; no host stall either
    assert "rx_timeout" in robot.info.capabilities and robot.flushes == 0
    assert status.rx_timeouts <= 2 and robot.stalls == 0
    print(
        f"garbage: rx_errors {status.rx_errors}, rx_timeouts {status.rx_timeouts}, "
        f"host stalls {robot.stalls}"
    )
    assert status.state == 1 or status.state == 2


def test_bit_flips_are_dropped(shared_sitl: SitlProcess, reference) -> None:
    serial_only(shared_sitl, "CAN drops a corrupted frame by its CRC-15 (CAN: error frames)")
    rng = np.random.default_rng(2)

    def inject(robot: LinkRobot, k: int) -> None:
        frame = bytearray(robot.codec.encode(Action(cluster_id=k + 1, action=(0.9,) * 8)))
        bit = int(rng.integers(8, len(frame) * 8))  # any bit after the start marker
        frame[bit // 8] ^= 1 << (bit % 8)
        robot.transport.write(bytes(frame))  # a corrupted action that must never run

    robot, states, fw_flags = run_with_injection(shared_sitl, reference, inject)
    status = robot.request_status()
    robot.close()
    assert all(same(s, r) for s, r in zip(states, reference[1], strict=True))
    assert status.rx_errors >= N_STEPS  # every flipped frame failed its CRC (or framing)
    assert status.seq_skipped >= N_STEPS  # each lost frame shows as a sequence gap
    assert all(f & FW_FLAG_SEQ_GAP for f in fw_flags[1:])


def test_truncated_frames_are_dropped(shared_sitl: SitlProcess, reference) -> None:
    serial_only(shared_sitl, "CAN frames arrive whole (CAN: lost segments)")
    rng = np.random.default_rng(3)

    def inject(robot: LinkRobot, k: int) -> None:
        frame = robot.codec.encode(Action(cluster_id=k + 1, action=(-0.9,) * 8))
        robot.transport.write(frame[: int(rng.integers(1, len(frame) - 1))])

    robot, states, _ = run_with_injection(shared_sitl, reference, inject)
    status = robot.request_status()
    robot.close()
    assert all(same(s, r) for s, r in zip(states, reference[1], strict=True))
    assert status.rx_errors >= N_STEPS // 2


def test_skipped_sequence_numbers_are_flagged(shared_sitl: SitlProcess, reference) -> None:
    serial_only(shared_sitl, "MAVLink sequence numbers")

    def inject(robot: LinkRobot, k: int) -> None:
        if k % 5 == 0:
            mav = robot.codec.framer.mav  # MAVLink-specific: its sequence number
            mav.seq = (mav.seq + 7) % 256  # 7 frames "lost"

    robot, states, fw_flags = run_with_injection(shared_sitl, reference, inject)
    status = robot.request_status()
    robot.close()
    assert all(same(s, r) for s, r in zip(states, reference[1], strict=True))
    assert status.seq_skipped == 7 * (N_STEPS // 5)
    gaps = [k for k, f in enumerate(fw_flags) if f & FW_FLAG_SEQ_GAP]
    assert gaps == [k + 1 for k in range(0, N_STEPS, 5)]  # the cluster after each gap


def test_repeated_frames_are_counted_and_the_host_stays_in_step(shared_sitl: SitlProcess) -> None:
    serial_only(shared_sitl, "MAVLink sequence numbers (CAN: test_can_repeated_action_is_dropped)")
    robot = LinkRobot(shared_sitl.port).connect()
    robot._command(7, "RESET_COUNTERS")
    robot.reset()
    write = robot.transport.write  # the unrecorded write
    sent = record_writes(robot)
    heartbeat = robot.codec.encode(Heartbeat(tick=0, flags=0, node=1, state=0))
    for k in range(1, 11):
        write(heartbeat + heartbeat)  # the same frame (same sequence number) twice
        state = robot.step(np.zeros(8))
        assert state.cluster_id == k and robot.last_firmware_flags & FW_FLAG_SEQ_GAP
        heartbeat = robot.codec.encode(Heartbeat(tick=k, flags=0, node=1, state=0))
    # a replayed action (its frame sent again after its cluster, or twice in a row) is dropped
    # by the firmware (its cluster id is the last one taken): no second cluster runs
    write(sent[-1])
    # the answer comes after the firmware parsed the replay (one stream, in order): it landed
    # alone and was dropped
    assert robot.request_status().repeated_actions == 1
    robot.transport.write = lambda data: write(data + data)  # type: ignore[method-assign]
    assert robot.step(np.zeros(8)).cluster_id == 11  # its frame twice (one sequence number)
    robot.transport.write = write  # type: ignore[method-assign]
    assert robot.step(np.zeros(8)).cluster_id == 12
    assert robot.stale_clusters == 0  # no cluster with an old id came back
    status = robot.request_status()
    robot.close()
    assert status.seq_repeated >= 11
    assert (status.repeated_actions, status.rx_timeouts) in DOUBLED_ACTIONS_DROPPED, status


def test_silent_host_is_disarmed_by_the_watchdog(own_sitl: SitlProcess) -> None:
    robot = LinkRobot(own_sitl.port).connect()
    wd = robot.watchdog_ticks
    assert wd == 15  # 250 ms at 60 Hz, the firmware default
    robot.reset()
    for _ in range(5):
        robot.step(np.zeros(8))
    seen = len(own_sitl.events)  # the host goes silent now
    event = own_sitl.wait_event(
        lambda e: e["event"] == "state" and e["state"] == "DISARMED", 3.0, after=seen
    )
    assert event["watchdog_trips"] == 1
    assert event["watchdog_frames"] == wd  # exactly the stated watchdog, in firmware frames
    # lockstep: the rest of the last cluster (up to n_step - 1 ticks after the action) does
    # not count, the waiting frames do; the SITL's frames are all of them. (That the waiting
    # frames are paced at 60 Hz, so the trip comes wd / 60 s after the host: bench.fault_timing)
    n_step = robot.info.n_step
    assert wd <= event["frames_since_host"] <= wd + n_step - 1
    print(
        f"watchdog: {event['watchdog_frames']} counted frames, {event['frames_since_host']} "
        f"SITL frames after the last host frame"
    )
    with pytest.raises(LinkError, match="DISARMED.*watchdog"):
        robot.step(np.zeros(8))  # the host learns it at once, with the firmware's reason
    assert robot.reset().cluster_id == 0  # and recovers by re-arming
    robot.close()


def test_host_closing_the_link_mid_run_disarms_the_firmware(own_sitl: SitlProcess) -> None:
    robot = LinkRobot(own_sitl.port).connect()
    robot.reset()
    for _ in range(5):
        robot.step(np.zeros(8))
    seen = len(own_sitl.events)
    robot.transport.close()  # the port goes away without a disarm (host crash, unplug)
    event = own_sitl.wait_event(
        lambda e: e["event"] == "state" and e["state"] == "DISARMED", 3.0, after=seen
    )
    assert event["watchdog_trips"] == 1 and event["watchdog_frames"] == 15
    with pytest.raises(LinkClosed):
        robot.step(np.zeros(8))
    robot.close()
    robot.close()  # idempotent, also after the error


def test_link_closed_by_the_robot_side_raises_and_the_firmware_disarms(
    own_sitl: SitlProcess,
) -> None:
    robot = LinkRobot(own_sitl.port, timeout_s=1.0).connect()
    robot.reset()
    for _ in range(5):
        robot.step(np.zeros(8))
    seen = len(own_sitl.events)
    own_sitl.unplug()  # the cable is pulled at the robot
    own_sitl.wait_event(lambda e: e["event"] == "unplugged", 3.0, after=seen)
    stalls, steps = robot.stalls, 0
    with pytest.raises(LinkClosed, match="closed"):
        for _ in range(100):
            robot.step(np.zeros(8))
            steps += 1
    # the first step after the unplug fails, on the closed port itself: no step ran on into
    # the silence and no wait stalled towards the link timeout
    assert steps == 0 and robot.stalls == stalls
    event = own_sitl.wait_event(
        lambda e: e["event"] == "state" and e["state"] == "DISARMED", 3.0, after=seen
    )
    assert event["watchdog_trips"] == 1 and event["watchdog_frames"] == 15
    robot.close()


def test_sitl_killed_mid_run_raises_a_clear_error(own_sitl: SitlProcess) -> None:
    robot = LinkRobot(own_sitl.port, timeout_s=1.0).connect()
    robot.reset()
    robot.step(np.zeros(8))
    assert own_sitl.proc is not None
    own_sitl.proc.kill()
    own_sitl.proc.wait(5)
    stalls = robot.stalls
    with pytest.raises(LinkError) as err:
        robot.step(np.zeros(8))
    assert isinstance(err.value, LinkClosed) and "went away" in str(err.value)
    assert robot.stalls == stalls  # seen on the port at once, not after waiting for an answer
    robot.close()


def test_host_parser_recovers_every_good_frame_from_a_damaged_stream() -> None:
    """The other direction (firmware -> host), on the host's codec alone."""
    from rat_hil.link.codec import Codec

    rng = np.random.default_rng(9)
    fw = Codec(1, 1)
    good = [
        fw.pack(
            "rat_cluster_state",
            cluster_id=k,
            tick=5 * k,
            vel=[0.1, 0.2, 0.3],
            gyro=[1.0, 2.0, 3.0],
            quat=[1.0, 0.0, 0.0, 0.0],
            flags=0,
            n_air=k,
            contacts=k & 15,
            n_ticks=5,
        )
        for k in range(200)
    ]
    stream = bytearray()
    for k, frame in enumerate(good):
        kind = k % 4
        if kind == 1:  # garbage with a fake start marker and a long length
            stream += bytes([0xFD, 0xF0, 0]) + rng.integers(0, 256, 30, dtype=np.uint8).tobytes()
        elif kind == 2:  # a bit-flipped copy of the next frame
            bad = bytearray(frame)
            bit = int(rng.integers(8, len(bad) * 8))
            bad[bit // 8] ^= 1 << (bit % 8)
            stream += bad
        elif kind == 3:  # a truncated frame
            stream += frame[: int(rng.integers(1, len(frame) - 1))]
        stream += frame
    host = Codec()
    got = []
    for i in range(0, len(stream), 17):  # arbitrary chunking, as reads deliver it
        got += host.feed(bytes(stream[i : i + 17]))
    got += host.expire(0.0)
    ids = [m.cluster_id for m in got if m.get_type() == "RAT_CLUSTER_STATE"]
    assert ids == list(range(200))
    assert host.stats.crc_errors >= 100 and host.stats.seq_skipped == 0


def test_host_parser_rescans_a_burst_of_fake_start_bytes_at_once() -> None:
    """After k fake start bytes (each with a large length) the good frame behind them is
    decoded by the same feed() call: the parser rescans from the next start byte instead of
    waiting for each candidate to time out (k x 50 ms before)."""
    from rat_hil.link.codec import Codec

    fw = Codec(1, 1)
    good = [fw.pack("rat_heartbeat", tick=k, flags=0, node=2, state=0) for k in range(20)]
    host = Codec()
    got = []
    for k, frame in enumerate(good):
        junk = bytes([0xFE] * (50 + 10 * k)) if k % 2 else bytes([0xFD, 0xF0, 0x00] * 30)
        got += host.feed(junk + frame)  # no expire(): nothing may wait for a timeout
    assert [m.tick for m in got] == list(range(20))
    assert host.stats.crc_errors > 0


@pytest.mark.parametrize("seed", [11, pytest.param(12, marks=pytest.mark.extended)])
def test_lockstep_recovers_lost_cluster_states_without_timeouts(
    shared_sitl: SitlProcess, seed: int
) -> None:
    """5 % of the reads corrupted (serial) or missing a frame (CAN): every lost cluster state
    is asked for again (RAT_CMD_RESEND_STATE, the action resent) and the run never hits the
    link timeout."""
    # clean while connecting and reading the counters (a lost ack is not what this is about)
    transport = CorruptingReads(transport_for(shared_sitl.port), 0.0, seed)
    # the longest watchdog (0.5 s): this is about lost frames, not about a host starved of CPU
    robot = LinkRobot(
        transport,
        timeout_s=2.0,  # type: ignore[arg-type]
        watchdog_ticks=30,
    ).connect()
    try:
        assert "resend_state" in robot.info.capabilities
        robot._command(7, "RESET_COUNTERS")
        rng = np.random.default_rng(seed)
        robot.reset()
        transport.share = 0.05
        ids = [
            robot.step(rng.uniform(-0.3, 0.3, 8)).cluster_id  # raises on a link timeout
            for _ in range(600)
        ]
        transport.share = 0.0
        status = robot.request_status()
    finally:
        robot.close()
    # every step got its own cluster state (a step that waited out the 2 s link timeout would
    # have raised LinkTimeout): each loss was recovered by a resend
    assert ids == list(range(1, 601))
    assert transport.corrupted >= 10 and robot.resent_actions >= 1
    # only reads are damaged, so every resent action reached a firmware that already had it:
    # it dropped each one as repeated and ran no cluster twice (the time a recovery costs:
    # bench.fault_timing)
    assert status.repeated_actions == robot.resent_actions
    print(
        f"seed {seed}: {transport.corrupted} corrupted reads, {robot.resent_actions} "
        f"recoveries, {robot.stalls} stalls, firmware repeated_actions "
        f"{status.repeated_actions}"
    )


class FakeFirmware:
    """A transport that answers RAT_HELLO with a RAT_INFO carrying chosen values (a broken or
    foreign firmware); the rest of the handshake never starts if the values are refused."""

    name = "fake"

    def __init__(self, **info: object) -> None:
        from rat_hil.link.codec import Codec

        self.fw = Codec(1, 1)
        self.host = Codec(255, 190)  # parses what the host writes
        self.info = {
            "firmware_version": 0x000100,
            "robot_id": 0,
            "capabilities": 0,
            "calibration_hash": 0,
            "tick_hz": 60.0,
            "protocol_version": 1,
            "watchdog_ticks": 15,
            "servo_count": 8,
            "n_step": 5,
            "obs_mode": 0,
            "state": 0,
            "policy_id": b"",
            "flags": 0,
            **info,
        }
        self.out = b""
        self.opened = False

    def open(self) -> None:
        self.opened = True

    def read(self, timeout_s: float) -> bytes:
        out, self.out = self.out, b""
        if not out:
            time.sleep(min(timeout_s, 0.01))
        return out

    def write(self, data: bytes) -> None:
        for m in self.host.feed(data):
            if m.get_type() == "RAT_HELLO":
                self.out += self.fw.pack("rat_info", nonce=m.nonce, **self.info)

    def close(self) -> None:
        self.opened = False

    @property
    def is_open(self) -> bool:
        return self.opened


@pytest.mark.parametrize(
    ("info", "words"),
    [
        ({"tick_hz": float("nan")}, "tick_hz nan"),
        ({"obs_mode": 7}, "obs_mode 7"),
        ({"n_step": 0}, "n_step 0"),
        ({"tick_hz": 1e9}, "tick_hz"),
        ({"state": 9}, "state 9"),
    ],
)
def test_invalid_values_from_the_firmware_are_a_clear_handshake_error(
    info: dict, words: str
) -> None:
    with pytest.raises(LinkError, match="reported invalid values in Info") as err:
        LinkRobot(FakeFirmware(**info), connect_timeout_s=1.0).connect()  # type: ignore[arg-type]
    assert words in str(err.value)
