"""Unit tests of the deploy safety chain (rat_hil/deploy/safety.py) and the port diagnostics."""

from __future__ import annotations

import errno
import math
from pathlib import Path

import numpy as np
import pytest

from rat_hil.core.cluster import ClusterState
from rat_hil.core.exits import EXIT_PORT
from rat_hil.deploy.safety import (
    CLAMPED,
    NAN_REPLACED,
    RATE_LIMITED,
    REST_POSE,
    SERVO_SPEED_PER_S,
    WILD_REPLACED,
    FallDetector,
    SafetyConfig,
    SafetyFilter,
    engage,
    ramp,
)
from rat_hil.deploy.session import port_error, usb_latency_advice
from rat_hil.link.errors import LinkError
from rat_hil.robot.link.timing import TimedTransport  # the link's wire clock


def cluster(quat: np.ndarray) -> ClusterState:
    return ClusterState(
        cluster_id=1,
        vel=np.zeros(3, np.float32),
        gyro=np.zeros(3, np.float32),
        quat=np.asarray(quat, np.float32),
        contact=np.ones(4, bool),
        n_air=0,
        n_ticks=5,
    )


def tilted(deg: float) -> ClusterState:
    h = math.radians(deg) / 2  # rotation about x
    return cluster(np.array([math.cos(h), math.sin(h), 0.0, 0.0]))


# ---- config ---------------------------------------------------------------------------------
def test_per_tick_limit_becomes_a_per_cluster_limit() -> None:
    cfg = SafetyConfig.for_timing(5, 60.0)
    assert cfg.max_delta_per_cluster == pytest.approx(0.2 * 5)
    assert cfg.deadline_s == pytest.approx(1 / 60)  # one tick by default
    assert cfg.cluster_s == pytest.approx(5 / 60)
    assert SafetyConfig.for_timing(3, 60.0).max_delta_per_cluster == pytest.approx(0.6)
    assert cfg.seconds_to_clusters(0.5) == 6
    # the default change limit is about twice the hobby servo's speed (0.1 s / 60 deg)
    assert 1.5 < cfg.max_delta_per_cluster / cfg.cluster_s / SERVO_SPEED_PER_S < 2.5
    assert SafetyConfig.for_timing(5, 60.0, tilt_limit_deg=None).tilt_limit_deg == 45.0


@pytest.mark.parametrize(
    "kw",
    [
        {"low": (0.1,) * 8},  # neutral must stay reachable
        {"high": (1.5,) * 8},
        {"low": (-1.0,) * 7},
        {"max_delta_per_tick": 0.0},
        {"tilt_limit_deg": 80.0, "tilt_hard_deg": 70.0},
        {"nan_stop_after": 0},
        {"deadline_s": 0.0},
    ],
)
def test_bad_config_is_refused(kw: dict) -> None:
    with pytest.raises(ValueError):
        SafetyConfig(**kw)


# ---- filter ---------------------------------------------------------------------------------
def test_filter_passes_a_safe_action_unchanged() -> None:
    f = SafetyFilter(SafetyConfig())
    a = np.linspace(-0.4, 0.4, 8)
    r = f(a, np.zeros(8))
    assert np.array_equal(r.action, a) and not r.events and not r.nan_stop


def test_filter_clamps_to_servo_limits() -> None:
    cfg = SafetyConfig(low=(-0.5,) * 8, high=(0.3,) * 8, max_delta_per_tick=1.0)
    f = SafetyFilter(cfg)
    r = f(np.array([-0.9, 0.9, 0, 0, 0, 0, 0, 0.2]), np.zeros(8))
    assert r.events == {CLAMPED}
    assert r.action[0] == -0.5 and r.action[1] == 0.3 and r.action[7] == 0.2
    assert f.counts[CLAMPED] == 1


def test_filter_limits_the_change_per_cluster() -> None:
    cfg = SafetyConfig(max_delta_per_tick=0.1)  # 0.5 per 5-tick cluster
    f = SafetyFilter(cfg)
    last = np.zeros(8)
    r = f(np.full(8, 1.0), last)
    assert r.events == {RATE_LIMITED}
    np.testing.assert_allclose(r.action, 0.5)
    r = f(np.full(8, -1.0), r.action)  # the other way, from 0.5
    np.testing.assert_allclose(r.action, 0.0)
    r = f(np.full(8, 0.2), np.zeros(8))
    assert not r.events  # within the limit


def test_filter_replaces_nan_by_the_last_value_and_stops_after_a_streak() -> None:
    f = SafetyFilter(SafetyConfig(nan_stop_after=3))
    last = np.full(8, 0.25)
    bad = np.zeros(8)
    bad[2], bad[5] = np.nan, np.inf
    for k in range(1, 4):
        r = f(bad, last)
        assert NAN_REPLACED in r.events
        assert np.all(np.isfinite(r.action)) and r.action[2] == 0.25 and r.action[5] == 0.25
        assert r.nan_stop == (k == 3)
    f(np.zeros(8), last)
    assert f.nan_streak == 0  # one good output resets the streak
    assert f.counts[NAN_REPLACED] == 3


def test_filter_catches_inf_before_any_clipping_and_counts_clamps() -> None:
    """+inf must be held (the last value), never clipped to +1; finite values outside the
    limits are clamped and counted."""
    f = SafetyFilter(SafetyConfig(max_delta_per_tick=1.0))
    last = np.full(8, 0.1)
    raw = np.array([np.inf, -np.inf, 1.8, -1.8, 0.5, 0.0, 0.0, 0.0])
    r = f(raw, last)
    assert r.action[0] == 0.1 and r.action[1] == 0.1  # held, not +-1
    assert r.action[2] == 1.0 and r.action[3] == -1.0
    assert r.events == {NAN_REPLACED, CLAMPED}
    assert f.counts[CLAMPED] == 1 and f.counts[NAN_REPLACED] == 1
    f(np.full(8, 1.5), last)
    assert f.counts[CLAMPED] == 2


def test_soft_start_weight_blends_after_the_clamp() -> None:
    f = SafetyFilter(SafetyConfig(max_delta_per_tick=1.0))
    r = f(np.full(8, 1.5), np.zeros(8), weight=0.25)  # clamp to 1, then a quarter of it
    np.testing.assert_allclose(r.action, 0.25)
    assert CLAMPED in r.events


def test_filter_refuses_the_wrong_width() -> None:
    with pytest.raises(ValueError, match="8 values"):
        SafetyFilter(SafetyConfig())(np.zeros(7), np.zeros(8))


def test_filter_output_is_always_within_limits_and_rate() -> None:
    cfg = SafetyConfig(low=(-0.7,) * 8, high=(0.9,) * 8, max_delta_per_tick=0.05)
    f = SafetyFilter(cfg)
    rng = np.random.default_rng(0)
    last = np.zeros(8)
    for _ in range(300):
        raw = rng.normal(0, 2, 8)
        raw[rng.random(8) < 0.05] = np.nan
        a = f(raw, last).action
        assert np.all(a >= -0.7) and np.all(a <= 0.9)
        assert np.max(np.abs(a - last)) <= cfg.max_delta_per_cluster + 1e-12
        last = a


# ---- fall detector --------------------------------------------------------------------------
def test_fall_detector_debounces_the_soft_limit_and_stops_at_the_hard_one() -> None:
    cfg = SafetyConfig(tilt_limit_deg=45, tilt_clusters=2, tilt_hard_deg=75)
    fall = FallDetector(cfg)
    assert fall(tilted(0)) == "" and fall(tilted(30)) == ""
    assert fall(tilted(50)) == ""  # one cluster past the soft limit: not yet
    assert fall(tilted(40)) == ""  # back below: the streak resets
    assert fall(tilted(50)) == ""
    assert "tilt" in fall(tilted(55))  # two in a row
    assert fall.max_tilt_deg == pytest.approx(55, abs=0.01)
    assert "fall" in FallDetector(cfg)(tilted(100))  # at once
    assert "fall" in FallDetector(cfg)(tilted(180))  # upside down


def test_fall_detector_uses_the_cluster_mean_quaternion_unnormalised() -> None:
    fall = FallDetector(SafetyConfig())
    # the mean of unit quaternions is shorter than 1; tilt_deg normalises it first
    assert fall(cluster(np.array([0.5, 0.0, 0.0, 0.0]))) == ""
    assert "unknown" in FallDetector(SafetyConfig())(cluster(np.array([np.nan, 0, 0, 0])))
    assert "unknown" in FallDetector(SafetyConfig())(cluster(np.zeros(4)))


# ---- ramps ----------------------------------------------------------------------------------
def test_ramp_is_linear_ends_exactly_and_respects_the_change_limit() -> None:
    start = np.array([0.8, -0.6, 0, 0, 0, 0, 0, 1.0])
    steps = list(ramp(start, REST_POSE, 4))
    assert len(steps) == 4 and np.array_equal(steps[-1], REST_POSE)
    np.testing.assert_allclose(steps[0], start * 0.75)
    steps = list(ramp(start, REST_POSE, 2, max_delta_per_cluster=0.25))
    assert len(steps) == 4  # 1.0 / 0.25: the limit adds steps
    prev = start
    for s in steps:
        assert np.max(np.abs(s - prev)) <= 0.25 + 1e-12
        prev = s
    assert len(list(ramp(np.zeros(8), np.zeros(8), 3))) == 3  # holds the pose, still ends


def test_engage_blends_from_neutral_into_the_policy() -> None:
    raw = np.full(8, 0.6)
    np.testing.assert_allclose(engage(raw, 1, 4), 0.15)
    np.testing.assert_allclose(engage(raw, 2, 4), 0.3)
    np.testing.assert_allclose(engage(raw, 4, 4), 0.6)
    np.testing.assert_allclose(engage(raw, 9, 4), 0.6)
    np.testing.assert_allclose(engage(raw, 1, 0), 0.6)


# ---- port diagnostics -----------------------------------------------------------------------
def test_latency_advice_for_an_ftdi_adapter(tmp_path: Path) -> None:
    dev = tmp_path / "dev"
    dev.mkdir()
    port = dev / "ttyUSB0"
    port.touch()
    sysfs = tmp_path / "sys"
    (sysfs / "ttyUSB0").mkdir(parents=True)
    (sysfs / "ttyUSB0" / "latency_timer").write_text("16\n")
    text = usb_latency_advice(str(port), sysfs)
    assert "16 ms" in text and "1 ms" in text and "low_latency" in text
    (sysfs / "ttyUSB0" / "latency_timer").write_text("1\n")
    assert usb_latency_advice(str(port), sysfs) == ""
    link = tmp_path / "by-id"
    link.symlink_to(port)  # /dev/serial/by-id/... links resolve to the ttyUSB device
    (sysfs / "ttyUSB0" / "latency_timer").write_text("8\n")
    assert "8 ms" in usb_latency_advice(str(link), sysfs)
    assert usb_latency_advice("/dev/ttyACM0", sysfs) == ""  # CDC ACM: no latency timer
    assert usb_latency_advice("/dev/pts/3", sysfs) == ""


def _error(code: int, text: str) -> LinkError:
    err = LinkError(text)
    err.__cause__ = OSError(code, text)
    return err


def test_port_error_messages() -> None:
    e = port_error("/dev/ttyUSB7", _error(errno.ENOENT, "No such file or directory"))
    assert e.code == EXIT_PORT and "no such port" in str(e) and "ttyUSB" in str(e)
    e = port_error("/dev/ttyUSB7", _error(errno.EACCES, "Permission denied"))
    assert e.code == EXIT_PORT and "sudo usermod -aG dialout $USER" in str(e)
    assert "log out and in again" in str(e)
    e = port_error("/dev/ttyUSB7", _error(errno.EAGAIN, "Could not exclusively lock port"))
    assert e.code == EXIT_PORT and "busy" in str(e) and "lsof /dev/ttyUSB7" in str(e)
    e = port_error("/dev/ttyUSB7", _error(errno.EIO, "Input/output error"))
    assert e.code == EXIT_PORT and "cannot open" in str(e)


def test_timed_transport_marks_the_first_write_and_the_last_read() -> None:
    from rat_hil.link.transport import SerialTransport

    t = TimedTransport(SerialTransport("loop://"))
    t.open()
    t.mark()
    t.write(b"ab")
    first = t.first_tx
    t.write(b"cd")
    assert t.first_tx == first  # only the first write after mark() counts
    assert t.read(0.2) and t.last_rx >= first
    t.close()
    assert not t.is_open


def test_a_higher_tilt_limit_raises_the_hard_limit_with_it() -> None:
    cfg = SafetyConfig.for_timing(5, 60.0, tilt_limit_deg=120.0)
    assert cfg.tilt_limit_deg == cfg.tilt_hard_deg == 120.0
    assert SafetyConfig.for_timing(5, 60.0, tilt_limit_deg=10.0).tilt_hard_deg == 75.0


def test_port_error_for_a_file_that_is_not_a_tty() -> None:
    e = port_error("/dev/null", _error(errno.ENOTTY, "Inappropriate ioctl for device"))
    assert e.code == EXIT_PORT and "not a serial port" in str(e)


def test_filter_holds_actions_far_outside_the_range_and_stops_after_a_streak() -> None:
    """Issue 26: a policy output of 5 or 1e30 is a fault of the policy (held and counted, a
    streak stops the run), not an action to clamp to +-1 and run."""
    f = SafetyFilter(SafetyConfig(nan_stop_after=3, max_delta_per_tick=1.0))
    last = np.full(8, 0.2)
    for k, wild in enumerate((5.0, -1e30, 2.5), start=1):
        raw = np.zeros(8)
        raw[k] = wild
        r = f(raw, last)
        assert WILD_REPLACED in r.events and CLAMPED not in r.events
        assert r.action[k] == 0.2 and r.nan_stop == (k == 3)
    assert f.counts[WILD_REPLACED] == 3
    r = f(np.full(8, 1.9), last)  # just outside: clamped, as before
    assert r.events == {CLAMPED} and f.nan_streak == 0
