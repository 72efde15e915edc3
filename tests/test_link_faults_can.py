"""Faults a CAN bus adds to the link (`rat-hil sitl --can`, the host on slcan://), end to end:
lost segments, frames of other nodes and ranges, a repeated action, a foreign node flooding the
bus (python-can), a bus-off episode, spoofed host frames on a paired link. Each test asserts
counts, states and frames, never wall-clock durations (rat_hil.bench.fault_timing times them).

The reference for "nothing changed" is SimRobot with the SITL's servo chain, as in
tests/test_link_faults.py (the faults of both links).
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
from links import sitl_args

from rat_hil.link.can_codec import CanCodec
from rat_hil.link.can_record import Frame
from rat_hil.link.errors import LinkTimeout
from rat_hil.link.messages import Action
from rat_hil.robot.link import LinkRobot
from rat_hil.sim.sitl import SitlProcess

pytestmark = pytest.mark.timeout(90)


@pytest.fixture(scope="module")
def shared_sitl() -> Iterator[SitlProcess]:
    """One CAN SITL for the faults that leave it usable."""
    with SitlProcess("plane", *sitl_args("slcan")) as proc:
        yield proc


@pytest.fixture()
def own_sitl() -> Iterator[SitlProcess]:
    """A fresh CAN SITL for the faults that starve it."""
    with SitlProcess("plane", *sitl_args("slcan")) as proc:
        yield proc


@pytest.fixture(scope="module")
def reference() -> Reference:
    return reference_run()


def _records(frames: list[Frame]) -> bytes:
    return b"".join(f.record() for f in frames)


def test_can_lost_segments_and_foreign_frames_change_nothing(
    shared_sitl: SitlProcess, reference
) -> None:
    """Before every step: a host message that lost its tail (an action for the next cluster,
    full deflection: it must never run), a segment without its head, and frames of the other
    ranges, an extended and a remote frame. The firmware drops them all."""
    actions = CanCodec().frames  # the host's own layout (ids from the DBC)

    def inject(robot: LinkRobot, k: int) -> None:
        bad = actions(Action(cluster_id=k + 1, action=(0.9,) * 8))
        robot.transport.write(_records(bad[:2]))  # segments 0, 1; the rest lost
        robot.transport.write(_records([bad[3]]))  # a segment without its predecessor
        robot.transport.write(
            _records(
                [
                    Frame(0x050, b"\x01\x02"),
                    Frame(0x3FF, bytes(8)),
                    Frame(0x201, bytes(8)),
                    Frame(0x300, bytes(8)),
                    Frame(0x101, bytes(8), extended=True),
                    Frame(0x100, remote=True, dlc=5),
                ]
            )
        )

    robot, states, _ = run_with_injection(shared_sitl, reference, inject)
    status = robot.request_status()
    robot.close()
    assert all(same(s, r) for s, r in zip(states, reference[1], strict=True))
    assert status.rx_foreign >= 5 * N_STEPS  # other ranges and the extended identifier
    assert status.rx_errors >= N_STEPS  # the headless segments (and the lost tails)
    assert status.state in (1, 2)
    print(f"CAN junk: rx_foreign {status.rx_foreign}, rx_errors {status.rx_errors}")


def test_can_repeated_action_is_dropped(shared_sitl: SitlProcess) -> None:
    robot = LinkRobot(shared_sitl.port).connect()
    robot._command(7, "RESET_COUNTERS")
    robot.reset()
    write = robot.transport.write  # the unrecorded write
    sent = record_writes(robot)
    for k in range(1, 6):
        assert robot.step(np.zeros(8)).cluster_id == k
    write(sent[-1])  # the last action's frames again, after its cluster
    assert robot.request_status().repeated_actions == 1  # parsed (in order) and dropped
    robot.transport.write = lambda data: write(data + data)  # type: ignore[method-assign]
    assert robot.step(np.zeros(8)).cluster_id == 6  # its frames twice in a row
    robot.transport.write = write  # type: ignore[method-assign]
    assert robot.step(np.zeros(8)).cluster_id == 7
    assert robot.stale_clusters == 0
    status = robot.request_status()
    robot.close()
    assert (status.repeated_actions, status.rx_timeouts) in DOUBLED_ACTIONS_DROPPED, status


def test_can_a_foreign_node_on_the_bus_changes_nothing(tmp_path, reference) -> None:  # type: ignore[no-untyped-def]
    """A second slcan adapter on the SITL's bus (--can-node), driven by python-can: it floods
    identifiers of no rat-hil range and of the firmware's range at about 200 frames/s while
    the host steps, and it reads the bus: an independent python-can + cantools reader that
    decodes the firmware's cluster states with the DBC."""
    import threading

    import can

    from rat_hil.link.can_codec import load_dbc

    node = tmp_path / "node"
    db = load_dbc()
    state_0 = db.get_message_by_name("RAT_CLUSTER_STATE_0").frame_id
    with SitlProcess("plane", "--can", "--can-node", str(node)) as sitl:
        bus = can.Bus(interface="slcan", channel=str(node), bitrate=500_000, sleep_after_open=0)
        stop = threading.Event()
        seen: list[int] = []
        sent = [0]

        def flood() -> None:
            k = 0
            while not stop.is_set():
                ident = (0x3FF, 0x050, 0x201, 0x7FF)[k % 4]
                bus.send(
                    can.Message(
                        arbitration_id=ident, data=bytes([k & 0xFF] * 8), is_extended_id=False
                    )
                )
                sent[0] += 1
                k += 1
                msg = bus.recv(0.005)
                while msg is not None:
                    if msg.arbitration_id == state_0:
                        seen.append(db.decode_message(state_0, bytes(msg.data))["cluster_id"])
                    msg = bus.recv(0.0)

        run_start: list[int] = []

        def pace(robot: LinkRobot, k: int) -> None:
            """Step k waits for the node's k-th frame of the run, so that the flood spans the
            whole run however the threads are scheduled (unpaced, a loaded machine's flood
            sent as few as 17 frames, all before the run ended)."""
            if k == 0:
                run_start.append(sent[0])
            deadline = time.monotonic() + 5.0
            while sent[0] < run_start[0] + k and time.monotonic() < deadline:
                time.sleep(0.001)

        thread = threading.Thread(target=flood, daemon=True)
        thread.start()
        try:
            robot, states, _ = run_with_injection(sitl, reference, pace)
            status = robot.request_status()
            host_foreign = robot.codec.stats.foreign + robot.codec.stats.not_for_us
            robot.close()
            deadline = time.monotonic() + 5.0  # the reader may be behind the host
            while N_STEPS not in seen and time.monotonic() < deadline:
                time.sleep(0.02)
        finally:
            stop.set()
            thread.join(2)
            bus.shutdown()
    assert all(same(s, r) for s, r in zip(states, reference[1], strict=True))
    assert sent[0] - run_start[0] >= N_STEPS - 1 and status.rx_foreign >= N_STEPS // 2
    assert host_foreign >= 10  # the host's codec saw the node's frames and dropped them
    # the independent reader decoded every cluster state of this run, in order (a state the
    # host asked for again, RAT_CMD_RESEND_STATE, comes twice)
    assert list(dict.fromkeys(seen)) == list(range(N_STEPS + 1)), seen
    print(
        f"foreign node: {sent[0]} frames sent, firmware rx_foreign {status.rx_foreign}, "
        f"host dropped {host_foreign}, reader decoded {len(seen)} cluster states"
    )


def test_can_bus_off_disarms_and_the_link_recovers(own_sitl: SitlProcess) -> None:
    """SIGUSR2: a burst of error frames, then the bus off for a second
    (rat_hil.sim.sitl.can.BUS_OFF_S). The host sees silence and fails within its timeout, the
    firmware's watchdog disarms; once the bus is back a new connection runs."""
    import signal

    robot = LinkRobot(own_sitl.port, timeout_s=0.5).connect()
    robot.reset()
    for _ in range(5):
        robot.step(np.zeros(8))
    seen = len(own_sitl.events)
    own_sitl.signal(signal.SIGUSR2)
    off = own_sitl.wait_event(lambda e: e["event"] == "bus_off", 3.0, after=seen)
    t0 = time.monotonic()
    steps = 0
    with pytest.raises(LinkTimeout):
        for _ in range(100):
            robot.step(np.zeros(8))
            steps += 1
    assert steps == 0  # the first step into the silence fails (one link timeout), none runs on
    event = own_sitl.wait_event(
        lambda e: e["event"] == "state" and e["state"] == "DISARMED", 3.0, after=seen
    )
    assert event["watchdog_trips"] >= 1 and off["error_frames"] >= 16
    robot.close()
    # the SITL announces no end of the bus-off: wait out the duration it reported, which
    # started before t0 (a lower bound, not a race)
    time.sleep(max(0.0, off["seconds"] - (time.monotonic() - t0)) + 0.1)
    with LinkRobot(own_sitl.port) as again:  # the bus is back
        again.reset()
        assert again.step(np.zeros(8)).cluster_id == 1


def test_can_spoofed_host_frames_are_refused_when_paired(
    tmp_path,
    reference,  # type: ignore[no-untyped-def]
    monkeypatch,
) -> None:
    """CAN has no sender address: any node can send the host's identifiers. Paired (rat-hil
    pair over slcan://), the firmware acts only on host messages followed by a valid RAT_AUTH:
    a foreign node's full-deflection actions with the host's identifiers change nothing."""
    import can

    from rat_hil.link import keys
    from rat_hil.link.pairing import pair

    monkeypatch.setenv(keys.DATA_DIR_ENV, str(tmp_path / "data"))
    node = tmp_path / "node"
    spoof = CanCodec()  # the host's layout, unsigned: what an attacker on the bus can send
    with SitlProcess(
        "plane", "--can", "--key-file", str(tmp_path / "sitl.key"), "--can-node", str(node)
    ) as sitl:
        pair(sitl.port)
        bus = can.Bus(interface="slcan", channel=str(node), bitrate=500_000, sleep_after_open=0)
        try:

            def inject(robot: LinkRobot, k: int) -> None:
                for f in spoof.frames(Action(cluster_id=k + 1, action=(1.0, -1.0) * 4)):
                    bus.send(
                        can.Message(arbitration_id=f.can_id, data=f.data, is_extended_id=False)
                    )

            robot, states, _ = run_with_injection(sitl, reference, inject)
            assert robot.codec.signing
            status = robot.request_status()
            robot.close()
        finally:
            bus.shutdown()
    assert all(same(s, r) for s, r in zip(states, reference[1], strict=True))
    # The spoof reached the firmware: whole spoofed actions refused as unsigned (40 of 40 on an
    # idle machine), the rest broken where their segments interleaved on the bus with the
    # host's, which share their identifiers (a loaded full-suite run: 11 whole, 266 frame
    # errors). The state check above is the claim; these only show that the attack happened.
    assert status.rx_unsigned >= N_STEPS // 8
    assert status.rx_unsigned + status.rx_errors >= N_STEPS // 2
    print(f"spoofed host frames: rx_unsigned {status.rx_unsigned}, rx_errors {status.rx_errors}")
