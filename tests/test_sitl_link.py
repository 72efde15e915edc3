"""LinkRobot over the SITL's pty: the env unchanged, SimRobot parity, handshake refusals.

The SITL runs as `python -m rat_hil.cli.main sitl --events` (the path a user takes).

Parity tolerance: the SITL drives the twin with the angle its servo makes of the firmware's
1 us pulse, so SimRobot is compared with the same servo chain on its twin's targets
(action -> float32 -> ratfw_servo_map -> pulse -> servo model); with that the two must agree to
PARITY_ATOL (measured: bitwise, 0.0) for a whole episode of 400 clusters, contacts, n_air and
the ground-truth position exactly. Without the chain the 1 us quantisation (up to 1.96 mrad
per servo) is a real difference and the contact-rich dynamics amplify it: only the neutral
reset cluster is asserted equal then.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from sitl_parity import sim_robot_with_servo_chain
from waits import events_before_mark

from rat_hil.core.cluster import ClusterState
from rat_hil.link.errors import (
    FirmwareRefused,
    LinkClosed,
    LinkError,
    LinkTimeout,
    VersionMismatch,
)
from rat_hil.robot.link import LinkRobot
from rat_hil.robot.sim import SimRobot
from rat_hil.sim.env import RatEnv
from rat_hil.sim.sitl import SitlProcess

pytestmark = pytest.mark.timeout(120)

#: absolute tolerance on vel, gyro, quat means of SimRobot (with the servo chain) vs SITL
PARITY_ATOL = 1e-6
PARITY_CLUSTERS = 400  # one default episode (2000 ticks)


@pytest.fixture(scope="module")
def sitl(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SitlProcess]:
    link = tmp_path_factory.mktemp("sitl") / "ratlink"
    with SitlProcess("plane", link=str(link)) as proc:
        proc.link = link  # type: ignore[attr-defined]
        yield proc


def actions(seed: int, n: int) -> np.ndarray:
    """A seeded action sequence, float32-representable (what goes over the wire)."""
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, (n, 8)).astype(np.float32).astype(np.float64)


def assert_same(a: ClusterState, b: ClusterState, atol: float, what: str) -> None:
    assert a.cluster_id == b.cluster_id, what
    for name in ("vel", "gyro", "quat"):
        np.testing.assert_allclose(
            getattr(a, name), getattr(b, name), rtol=0, atol=atol, err_msg=f"{what}: {name}"
        )
    assert np.array_equal(a.contact, b.contact), f"{what}: contacts"
    assert a.n_air == b.n_air and a.n_ticks == b.n_ticks, f"{what}: n_air/n_ticks"


def test_link_symlink_points_at_the_pty(sitl: SitlProcess) -> None:
    link: Path = sitl.link  # type: ignore[attr-defined]
    assert link.is_symlink() and os.readlink(link) == sitl.path
    with LinkRobot(str(link)) as robot:  # the symlink is a usable port name
        assert robot.info.backend == "link"


def test_env_runs_unchanged_on_link_robot(sitl: SitlProcess) -> None:
    robot = LinkRobot(sitl.path).connect()
    info = robot.info
    assert (info.n_servos, info.n_step, info.tick_hz, info.protocol_version) == (8, 5, 60.0, 1)
    assert info.version.startswith("ratfw/") and "lockstep" in info.capabilities
    # RAT_INFO/RAT_CONFIG mirrored: the SITL, configured for lockstep
    assert {"sitl", "sitl_truth", "lockstep_active", "rx_timeout"} <= info.capabilities
    env = RatEnv(robot=robot)
    obs, info0 = env.reset(seed=3)
    assert obs.shape == (23,) and obs.dtype == np.float32 and info0["cluster_id"] == 0
    env.action_space.seed(3)
    for k in range(1, 31):
        obs, reward, terminated, truncated, step_info = env.step(env.action_space.sample())
        assert obs.shape == (23,) and np.all(np.isfinite(obs)) and np.isfinite(reward)
        assert step_info["cluster_id"] == k
        assert "forward_distance_m" in step_info  # SITL ground truth reached the env
        assert robot.truth_missing == 0
        if terminated or truncated:
            env.reset()
            break
    env.close()  # closes the robot: disarm
    sitl.wait_event(lambda e: e["event"] == "state" and e["state"] == "DISARMED", 5.0)
    env.close()  # idempotent


def test_sim_and_sitl_agree_cluster_for_cluster(sitl: SitlProcess) -> None:
    seq = actions(11, PARITY_CLUSTERS)
    sim = sim_robot_with_servo_chain("plane")  # q = a pi/2 -> a -> firmware -> pulse -> q
    with LinkRobot(sitl.path) as link:
        pairs = [(sim.reset(), link.reset())]
        pairs += [(sim.step(a), link.step(a)) for a in seq]
    worst = 0.0
    for k, (s, c) in enumerate(pairs):
        assert_same(s, c, PARITY_ATOL, f"cluster {k}")
        np.testing.assert_allclose(c.truth["position"], s.truth["position"], rtol=0, atol=1e-12)
        assert float(c.truth["forward_distance"]) == pytest.approx(
            float(s.truth["forward_distance"]), abs=1e-12
        )
        worst = max(
            worst,
            *(float(np.abs(getattr(s, n) - getattr(c, n)).max()) for n in ("vel", "gyro", "quat")),
        )
        assert c.flags == s.flags == 0
    # plain SimRobot: only the neutral reset cluster is free of the pulse quantisation
    plain = SimRobot("plane")
    assert_same(plain.reset(), pairs[0][1], PARITY_ATOL, "reset cluster, plain SimRobot")
    print(f"parity: {len(pairs)} clusters, worst |sim - sitl| = {worst:g}")


def test_reset_seed_draws_the_twins_start_pose_as_simrobot() -> None:
    """LinkRobot.reset(seed) -> RAT_CMD_SITL_RESET: the SITL's episode starts from the pose
    drawn with that seed, so the gym env's seeding works over the link as on SimRobot."""
    with SitlProcess("plane", "--reset-noise", "0.02") as proc:
        robot = LinkRobot(proc.path).connect()
        assert {"sitl", "sitl_truth"} <= robot.info.capabilities and robot.is_sitl
        a, b, a2 = robot.reset(seed=7), robot.reset(seed=8), robot.reset(seed=7)
        assert_same(a, a2, 0.0, "same seed")
        assert not np.array_equal(a.quat, b.quat)  # another start pose
        sim = SimRobot("plane", reset_noise=0.02)
        assert_same(sim.reset(seed=7), a, PARITY_ATOL, "SimRobot, seed 7")
        episodes = [e for e in proc.events if e["event"] == "episode"]
        assert [(e["seed"], e["requested"]) for e in episodes] == [(7, True), (8, True), (7, True)]
        # the env: the same seed gives the same first observation as on SimRobot
        obs_link, _ = RatEnv(robot=robot).reset(seed=3)
        obs_sim, _ = RatEnv("plane", reset_noise=0.02).reset(seed=3)
        np.testing.assert_allclose(obs_link, obs_sim, rtol=0, atol=PARITY_ATOL)
        robot.close()


def test_version_mismatch_is_refused(sitl: SitlProcess, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(LinkRobot, "protocol_version", 99)
    seen = len(sitl.events)
    with pytest.raises(VersionMismatch) as err:
        LinkRobot(sitl.path).connect()
    text = str(err.value)
    assert "v99" in text and "v1" in text and "firmware" in text
    monkeypatch.undo()  # (the marker's session speaks the real version)
    # nothing moved: the firmware never left DISARMED before the marker's session armed it
    assert not [e for e in events_before_mark(sitl, seen) if e["event"] == "state"]


def test_missing_port_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(LinkClosed, match="no such port.*ttyUSB"):
        LinkRobot(str(tmp_path / "ttyUSB9")).connect()


def test_silent_port_times_out_within_bound(tmp_path: Path) -> None:
    from rat_hil.link.codec import Codec

    master, slave = os.openpty()  # a pty nobody answers on
    try:
        with pytest.raises(LinkTimeout, match=r"RAT_HELLO on .* within 0\.5 s"):
            LinkRobot(os.ttyname(slave), connect_timeout_s=0.5).connect()
        os.set_blocking(master, False)
        frames = Codec().feed(os.read(master, 4096))
    finally:
        os.close(master)
        os.close(slave)
    # the bound, as frames: a HELLO resent every 0.3 s until 0.5 s are gone is at most two
    # (a slow machine sends fewer, never more); between them only the stalled wait's
    # heartbeats (nothing that arms or configures)
    hellos = [m for m in frames if m.get_type() == "RAT_HELLO"]
    assert 1 <= len(hellos) <= 2, [m.get_type() for m in frames]
    assert {m.get_type() for m in frames} <= {"RAT_HELLO", "RAT_HEARTBEAT"}


def test_realtime_free_running_paces_and_flags_late_actions() -> None:
    with SitlProcess("plane", "--realtime") as proc:
        robot = LinkRobot(proc.path, lockstep=False).connect()
        assert "lockstep_active" not in robot.info.capabilities
        robot.reset()
        for k in range(1, 13):
            state = robot.step(np.zeros(8))
            assert state.cluster_id == k and state.flags == 0  # on time: none held
        assert robot.late_clusters == 0
        # (the pace itself, the firmware's clock as wall time, is a benchmark's to time, not a
        # test's.) The scenario: the host late by 1.5 clusters, 7.5 ticks (125 ms at 60 Hz):
        # a sleep only overshoots, and the watchdog (15 ticks) leaves 7.5 ticks for that
        info = robot.info
        assert 1.5 * info.n_step <= robot.watchdog_ticks / 2
        time.sleep(1.5 * info.n_step / info.tick_hz)
        assert robot.step(np.zeros(8)).cluster_id == 13
        assert robot.late_clusters >= 1  # the held cluster was flagged LATE and skipped
        robot.close()


def test_busy_port_is_a_clear_error(sitl: SitlProcess) -> None:
    with LinkRobot(sitl.path), pytest.raises(LinkError, match="busy"):
        LinkRobot(sitl.path).connect()


def test_transport_accepts_a_pyserial_url() -> None:
    from rat_hil.link.codec import Codec
    from rat_hil.link.transport import SerialTransport

    port = SerialTransport("loop://")
    port.open()
    frame = Codec().pack("rat_heartbeat", tick=1, flags=0, node=1, state=0)
    port.write(frame)
    got = port.read(0.5)
    port.close()
    port.close()
    assert got == frame and not port.is_open


def test_sigterm_exits_cleanly_and_removes_the_symlink(tmp_path: Path) -> None:
    link = tmp_path / "rat"
    proc = SitlProcess("plane", link=str(link))
    proc.start()
    assert link.is_symlink()
    assert proc.stop() == 0
    assert not link.exists() and not link.is_symlink()


def test_tick_telemetry_fills_ticks_and_matches_the_cluster(sitl: SitlProcess) -> None:
    with LinkRobot(sitl.path, telemetry=True) as robot:
        robot.reset()
        states = [robot.step(a) for a in actions(4, 6)]
        robot.keepalive()
        robot._poll(0.05)  # the last tick's telemetry follows its cluster state
        ticks = robot.ticks()
    for state in states:
        mine = [t for t in ticks if t.cluster_id == state.cluster_id]
        assert len(mine) == 5
        np.testing.assert_allclose(np.mean([t.vel for t in mine], axis=0), state.vel, atol=1e-6)
        assert np.array_equal(np.any([t.contact for t in mine], axis=0), state.contact)


def skewed_calibration(servo: int) -> tuple[float, float, float, float, int, int, int]:
    """A valid, clearly non-default calibration: other centre, scale and direction."""
    return (
        1400.0 + 25.0 * servo,
        420.0 + 10.0 * servo,
        -np.pi / 2,
        np.pi / 2,
        400,
        2600,
        -1 if servo % 2 else 1,
    )


def test_tick_telemetry_decodes_the_commanded_action_with_the_uploaded_calibration() -> None:
    """servo_targets are the angles the firmware commanded: with a non-default calibration
    uploaded (RAT_CALIB_SET), they must equal the executed action * pi/2 to half a
    microsecond; the default decode would be off by up to 0.7 rad here."""
    from sitl_parity import FirmwareActionLimit

    from rat_hil.protocol import DEFAULT_SERVO_CALIBRATION, calibration_hash

    with SitlProcess("plane") as proc:
        with LinkRobot(proc.path) as robot:
            assert robot.calibration == (DEFAULT_SERVO_CALIBRATION,) * 8
            for k in range(8):
                robot.set_calibration(k, skewed_calibration(k))
            table = robot.calibration
            assert robot.info.calibration_hash == f"{calibration_hash(table):08x}" != "909f65bd"
        with LinkRobot(proc.path, telemetry=True) as robot:  # a new session reads it back
            assert robot.calibration == table
            assert robot.info.calibration_hash == f"{calibration_hash(table):08x}"
            limit = FirmwareActionLimit(robot.info.n_step)
            robot.reset()
            sent = actions(5, 8)
            executed = {0: np.zeros(8)}  # the reset cluster is neutral
            for a in sent:
                executed[robot.step(a).cluster_id] = limit(a).astype(np.float64)
            robot.keepalive()
            robot._poll(0.05)  # the last tick's telemetry follows its cluster state
            ticks = robot.ticks()
            with pytest.raises(FirmwareRefused, match="DENIED.*only while DISARMED"):
                robot.set_calibration(0, DEFAULT_SERVO_CALIBRATION)  # armed: refused
            assert robot.calibration == table
    half_us = np.array([0.5 / c[1] for c in table]) + 1e-6  # pulses are whole microseconds
    default_off = 0.0
    for cid, a in executed.items():
        mine = [t for t in ticks if t.cluster_id == cid]
        assert len(mine) == 5, cid
        for t in mine:
            np.testing.assert_array_less(np.abs(t.servo_targets - a * np.pi / 2), half_us)
            # the pulses back from the targets, decoded as the old code did (default table)
            us = [c[0] + c[6] * c[1] * q for c, q in zip(table, t.servo_targets, strict=True)]
            centre, per_rad = DEFAULT_SERVO_CALIBRATION[:2]
            old = (np.array(us) - centre) / per_rad
            default_off = max(default_off, float(np.abs(old - a * np.pi / 2).max()))
    assert default_off > 0.5  # the test discriminates: the old decode fails it


def test_idle_keeps_an_armed_robot_armed_past_the_watchdog(sitl: SitlProcess) -> None:
    """LinkRobot.idle (a human at the keyboard during calibration): heartbeats feed the
    watchdog; without them the firmware disarms within its watchdog period."""
    with LinkRobot(sitl.path) as robot:
        robot.reset()
        wd_s = robot.watchdog_ticks / robot.info.tick_hz
        seen = len(sitl.events)
        robot.idle(4 * wd_s)
        assert robot.fw_state in (1, 2)
        assert robot.step(np.zeros(8)).cluster_id == 1  # the same episode goes on
        assert not [e for e in sitl.events[seen:] if e["event"] == "state"]
        # silent (no sleep needed: the firmware counts its own ticks): the watchdog disarms
        disarm = sitl.wait_event(
            lambda e: e["event"] == "state" and e["state"] == "DISARMED", 4 * wd_s + 5.0, after=seen
        )
        assert disarm["watchdog_trips"] >= 1 and disarm["previous"] in ("ARMED", "RUNNING")


def test_sim_and_sitl_agree_over_can() -> None:
    """The same parity over the CAN link (rat-hil sitl --can, python-can's slcan, the DBC):
    the frames carry float32 fields and the truth's float64 exactly, so nothing changes."""
    seq = actions(12, 100)
    sim = sim_robot_with_servo_chain("plane")
    with SitlProcess("plane", "--can") as can_sitl, LinkRobot(can_sitl.port) as link:
        assert link.codec.name == "can" and link.transport.name.startswith("slcan://")
        pairs = [(sim.reset(), link.reset())]
        pairs += [(sim.step(a), link.step(a)) for a in seq]
        assert link.truth_missing == 0 and link.sitl_scene == "plane"
    for k, (s, c) in enumerate(pairs):
        assert_same(s, c, PARITY_ATOL, f"cluster {k} over CAN")
        np.testing.assert_allclose(c.truth["position"], s.truth["position"], rtol=0, atol=1e-12)
