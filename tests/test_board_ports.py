"""Issue 28 items 3-5: the firmware with its real drivers against the device models fed by
the twin: `rat-hil sitl --devices` (the board layer through libratdrv.so in the SITL) and
`rat-hil hitl --board linux-aarch64` (the Linux port cross-compiled, under
qemu-aarch64-static; skipped without gcc-aarch64-linux-gnu / qemu-user-static), `rat-hil
doctor` against both, and the parity bound of --devices (rat_hil/sim/sitl/devices.py).

The real-time runs assert counts, states and frames, never wall-clock."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from sitl_parity import sim_robot_with_servo_chain

from rat_hil.devices import driver_lib
from rat_hil.devices.mpu6050 import GYRO_LSB_PER_DPS
from rat_hil.devices.pca9685 import OSC_HZ
from rat_hil.robot.link import LinkRobot
from rat_hil.sim.sitl import SitlProcess
from rat_hil.sim.sitl.devices import (
    DeviceBoard,
    device_servo_chain,
    full_off_outside_arm,
    read_pulse_trace,
)

pytestmark = pytest.mark.timeout(300)

ROOT = Path(__file__).resolve().parents[1]
POLICY = ROOT / "rat_hil" / "policies" / "deployable" / "plane.onnx"
#: the gyro's LSB at +-2000 deg/s (the driver's range): the device path's quantisation
GYRO_LSB = math.radians(1.0 / GYRO_LSB_PER_DPS[3])
#: float32 rounding of a cluster's mean on top of half an LSB (rad/s)
F32_SLACK = 2e-6
CLUSTERS = 100
SEED = 3
HAVE_AARCH64 = all(shutil.which(t) for t in ("aarch64-linux-gnu-gcc", "qemu-aarch64-static"))


#: deploy's exit code for a safety stop (tilt/fall): ramped to rest and disarmed (docs/deploy.md)
SAFETY_STOP = 7


def deploy(port: str) -> dict:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "rat_hil.cli.main",
            "deploy",
            str(POLICY),
            "--port",
            port,
            "--clusters",
            str(CLUSTERS),
            "--lockstep",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=240,
    )
    # Lockstep: free running in real time, the frames' timing entered the physics, and on a
    # loaded machine the chaotic walk of the randomised plane policy ended in a tilt stop
    # (fresh-clone CI runs fell after 1.8 m and after 14 clusters). In lockstep the run is
    # the seed's alone; the randomised policy falls on this seed (a fall stop), the
    # deployable set's plane policy (96 % in Table 2) walks all 100. A tilt stop is still
    # the safety chain at work, and the claims below (walks forward, full-off outside ARM)
    # hold for it too; any other exit is a failure.
    assert proc.returncode in (0, SAFETY_STOP), proc.stderr[-2000:]
    report = json.loads(proc.stdout)
    assert report["exit_code"] == proc.returncode
    return report


def doctor(port: str) -> tuple[int, dict]:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "rat_hil.cli.main",
            "doctor",
            "--port",
            port,
            "--json",
            "--timeout",
            "5",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    return proc.returncode, json.loads(proc.stdout)


def check_walk_and_trace(report: dict, trace_path: Path) -> dict:
    if report["exit_code"] == SAFETY_STOP:  # at least half the run, then ramped and disarmed
        assert report["clusters"] >= CLUSTERS // 2 and report["armed"], report
    else:
        assert report["clusters"] == CLUSTERS and report["armed"]
    assert report["forward_distance_m"] > 0.5  # walks forward (about 2 m in 100 clusters)
    shown = full_off_outside_arm(read_pulse_trace(str(trace_path)))
    assert shown["armed"] and shown["frames_before_arm"] > 0 and shown["frames_after_disarm"] > 0
    assert shown["full_off_before_arm"] and shown["full_off_after_disarm"]
    assert shown["frames_driven_while_armed"] > 5 * report["clusters"]
    lo, hi = shown["pulse_us_range_while_driven"]
    # the calibration's 700-2300 us, as the chip's 12-bit counts give them: the driver rounds a
    # pulse to the nearest count (4.08 us at the prescale it picks for 60 Hz), so a limit
    # pulse reads up to half a count beyond it (2301.1 us for 2300)
    prescale = driver_lib.load().ratdrv_pca9685_prescale(OSC_HZ, 60.0)
    half_count = (prescale + 1) / OSC_HZ * 1e6 / 2
    assert 700 - half_count <= lo < hi <= 2300 + half_count
    return shown


def check_doctor(code: int, rep: dict) -> None:
    assert code == 0, rep
    d = rep["board"]["devices"]
    assert (d["pca9685"]["address"], d["mpu6050"]["address"], d["feet"]["address"]) == (
        "0x40",
        "0x68",
        "0x48",
    )
    assert d["pca9685"]["up"] and d["mpu6050"]["up"] and d["feet"]["up"]
    assert d["mpu6050"]["who_am_i"] == "0x68" and d["mpu6050"]["sample_rate_hz"] == 500.0
    assert d["pca9685"]["prescale"] == 101 and abs(d["pca9685"]["pwm_hz"] - 59.838) < 0.01
    assert rep["board"]["imu_fifo"]["frames_last_tick"] in (8.0, 9.0)
    assert rep["board"]["imu_fifo"]["overflows"] == 0 and not rep["board"]["safe"]
    assert rep["board"]["problems"] == []


# ---- sitl --devices -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def devices_sitl(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SitlProcess]:
    trace = tmp_path_factory.mktemp("devices") / "pulses.jsonl"
    # seeded: the IMU model's noise (and so the estimator's states) is the same every run
    args = ("--devices", "--pulse-trace", str(trace), "--seed", str(SEED))
    with SitlProcess("plane", *args) as proc:
        proc.trace = trace  # type: ignore[attr-defined]
        yield proc


def test_devices_parity_with_simrobot_up_to_the_sensors_quantisation(
    devices_sitl: SitlProcess,
) -> None:
    """SimRobot with the PCA9685's counts in its servo chain and the --devices SITL: the same
    physics bit for bit (truth), velocity and orientation bitwise (no sensor: the twin's),
    the cluster gyro within half an LSB of the MPU-6050 at +-2000 deg/s, the same contacts."""
    rng = np.random.default_rng(28)
    seq = rng.uniform(-1, 1, (120, 8)).astype(np.float32).astype(np.float64)
    sim = sim_robot_with_servo_chain("plane", chain=device_servo_chain())
    with LinkRobot(devices_sitl.path) as link:
        pairs = [(sim.reset(), link.reset())]
        pairs += [(sim.step(a), link.step(a)) for a in seq]
    worst_gyro = 0.0
    for k, (s, c) in enumerate(pairs):
        assert s.cluster_id == c.cluster_id
        np.testing.assert_array_equal(s.vel, c.vel, err_msg=f"cluster {k}")
        np.testing.assert_array_equal(s.quat, c.quat, err_msg=f"cluster {k}")
        np.testing.assert_allclose(c.truth["position"], s.truth["position"], rtol=0, atol=0)
        assert np.array_equal(s.contact, c.contact) and s.n_air == c.n_air, f"cluster {k}"
        worst_gyro = max(worst_gyro, float(np.abs(s.gyro - c.gyro).max()))
    assert worst_gyro <= 0.5 * GYRO_LSB + F32_SLACK
    assert worst_gyro > 0.0  # the sensor path is really in the loop
    print(
        f"devices parity: {len(pairs)} clusters, worst |gyro| {worst_gyro:.3g} rad/s "
        f"(half an LSB {0.5 * GYRO_LSB:.3g})"
    )


def test_devices_sitl_deploys_the_plane_policy_full_off_outside_arm(
    devices_sitl: SitlProcess,
) -> None:
    trace = devices_sitl.trace  # type: ignore[attr-defined]
    shown = check_walk_and_trace(deploy(devices_sitl.path), trace)
    print(f"sitl --devices: {shown}")


def test_doctor_reports_the_devices_sitls_board(devices_sitl: SitlProcess) -> None:
    check_doctor(*doctor(devices_sitl.path))


def test_doctor_without_a_board_exits_3() -> None:
    with SitlProcess("plane") as ideal:  # the ideal SITL has no board layer
        code, rep = doctor(ideal.path)
    assert code == 3 and rep["board"] is None and rep["firmware_state"] == "DISARMED"


def test_a_wrong_who_am_i_leaves_the_board_safe_and_says_so() -> None:
    """The board layer in the SITL's process: an MPU-6500 (0x70) where a 0x68 was expected."""
    import rat_hil.sim.sitl.devices as sd

    class Wrong(sd.TwinMPU6050):
        def __init__(self) -> None:
            super().__init__()
            self.who_am_i = 0x70

    orig = sd.TwinMPU6050
    sd.TwinMPU6050 = Wrong  # type: ignore[misc]
    try:
        board = DeviceBoard(1 / 60, 0.05)
    finally:
        sd.TwinMPU6050 = orig  # type: ignore[misc]
    assert board.board.board.safe and board.board.board.reason == 2  # imu_init
    from rat_hil.cli.doctor import report
    from rat_hil.link.codec import Codec

    (msg,) = Codec().feed(board.status_frame(0))
    rep = report({"RAT_BOARD_STATUS": msg})["board"]
    assert rep["safe"] and not rep["devices"]["mpu6050"]["up"]
    assert rep["devices"]["mpu6050"]["who_am_i"] == "0x70"
    assert any("WHO_AM_I read 0x70" in p for p in rep["problems"])
    s = board.input((0, 0, 9.8), (0, 0, 0), (0, 0, 0, 0))
    assert math.isnan(s.acc[0])  # the core gets an invalid sample


# ---- hitl --board linux-aarch64 -------------------------------------------------------------
class LinuxHitlProcess(SitlProcess):
    verb = "hitl"


@pytest.mark.skipif(not HAVE_AARCH64, reason="needs gcc-aarch64-linux-gnu and qemu-user-static")
def test_linux_port_on_aarch64_deploys_the_plane_policy(tmp_path: Path) -> None:
    trace = tmp_path / "pulses.jsonl"
    with LinuxHitlProcess(
        "plane",
        "--board",
        "linux-aarch64",
        "--pulse-trace",
        str(trace),
        "--seed",
        str(SEED),
        start_timeout_s=240,
    ) as hitl:
        check_doctor(*doctor(hitl.path))
        shown = check_walk_and_trace(deploy(hitl.path), trace)
        with LinkRobot(hitl.path) as robot:  # the SITL's interface: capabilities, truth
            assert {"sitl", "sitl_truth"} <= robot.info.capabilities
            assert robot.info.obs_mode in ("mean", "last", "estimated")
    print(f"hitl --board linux-aarch64: {shown}")
