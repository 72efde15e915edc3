"""Autonomous mode: the shipped plane policy's C built into the firmware, end to end.

- the firmware's C test of autonomous mode (firmware/policy/tests/test_auto_mode.c) in a
  firmware built with -DRATFW_WITH_POLICY=ON and the plane policy's generated C;
- `rat-hil sitl --policy-c DIR` and a supervise-only host (rat_hil.deploy.supervise): the twin
  walks forward on the firmware's actions alone, and every on-board action equals
  onnxruntime's on the firmware's own state to 1e-5, every on-board state the host's
  make_state + reward to 1e-5;
- refusals: lockstep, another policy file, a firmware without a policy.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from rat_hil.deploy.supervise import (
    file_policy_id,
    supervise_report,
    supervise_run,
    supervise_session,
)
from rat_hil.link.errors import FirmwareRefused
from rat_hil.native.build import FIRMWARE_DIR, cmake_build, ensure_built
from rat_hil.policies import shipped_policy
from rat_hil.robot.link import LinkRobot
from rat_hil.sim.sitl import SitlProcess

pytestmark = pytest.mark.timeout(300)

PLANE = shipped_policy("plane")
CLUSTERS = 60  # 5 s of on-board control at 60 Hz and N_step 5
#: on-board action vs onnxruntime on the same state; on-board state vs the host's
TOL = 1e-5


@pytest.fixture(scope="module")
def plane_c(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if PLANE is None:
        pytest.skip("no shipped plane policy")
    from rat_hil.policy.to_c import onnx_to_c

    out = tmp_path_factory.mktemp("plane_c")
    onnx_to_c(PLANE, out)
    ensure_built(policy_dir=out)  # before the SITL starts: it must not build on startup
    return out


def test_firmware_c_test_of_autonomous_mode(plane_c: Path) -> None:
    build = cmake_build(
        FIRMWARE_DIR / "build" / "pytest-policy",
        build_type="Debug",
        targets=("test_auto_mode",),
        extra=("-DRATFW_WITH_POLICY=ON", f"-DRATFW_POLICY_DIR={plane_c}"),
    )
    proc = subprocess.run(
        [str(build / "policy" / "test_auto_mode")], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert " 0 failures" in proc.stdout


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None, reason="needs arm-none-eabi-gcc")
def test_cortex_m_image_with_the_policy(plane_c: Path) -> None:
    import onnx
    from onnx import numpy_helper

    from rat_hil.bench.firmware_footprint import build, elf_sizes

    elf = build(FIRMWARE_DIR / "build" / "pytest-cortex-m4-policy", plane_c)
    sizes = elf_sizes(elf)
    # The image is the both-links core and port (test_firmware_core holds them under 48 KiB)
    # plus the policy: its float32 constants, 4 bytes each, and a few KiB of code (the layers'
    # loops, tanh, the on-board state and reward); the weights are most of the policy
    weights = sum(
        numpy_helper.to_array(init).size * 4 for init in onnx.load(str(PLANE)).graph.initializer
    )
    assert weights > 20_000
    assert weights < sizes["flash"] < 48 * 1024 + weights + 4 * 1024, (sizes, weights)
    syms = subprocess.run(
        ["arm-none-eabi-nm", str(elf)], capture_output=True, text=True, check=True
    ).stdout
    assert " ratfw_policy_run\n" in syms and " ratfw_auto_step\n" in syms


def test_onboard_policy_walks_and_matches_onnxruntime(plane_c: Path) -> None:
    steps: list = []
    with SitlProcess("plane", "--policy-c", str(plane_c)) as sitl:
        rep = supervise_run(sitl.path, PLANE, clusters=CLUSTERS, steps=steps)
        sitl.wait_event(lambda e: e["event"] == "state" and e["state"] == "DISARMED", 5.0)
    assert rep.exit_code == 0, rep.message
    assert rep.policy_id == file_policy_id(PLANE) == rep.policy_file_id
    assert rep.clusters == CLUSTERS and rep.ramp_clusters == 6
    ids = [s.cluster.cluster_id for s in steps]
    assert ids == list(range(ids[0], ids[0] + CLUSTERS))  # one on-board step per cluster
    assert [s.steps for s in steps] == list(range(1, CLUSTERS + 1))
    assert not steps[0].state[:9].any()  # the reset cluster: a = 0, r = 0
    assert all(s.flags == 0 for s in steps)
    assert rep.onboard_vs_onnxruntime is not None and rep.onboard_vs_onnxruntime <= TOL
    assert rep.state_vs_host is not None and rep.state_vs_host <= TOL
    assert rep.forward_distance_m is not None and rep.forward_distance_m > 0.1  # it walked
    assert rep.firmware["watchdog_trips"] == 0 and rep.firmware["late_clusters"] <= 2
    moving = np.array([s.action for s in steps[1:]])
    assert np.ptp(moving, axis=0).max() > 0.5  # a gait, not a pose
    print(
        f"on-board: {rep.forward_distance_m:.3f} m in {CLUSTERS} clusters, "
        f"|a - ort| {rep.onboard_vs_onnxruntime:.2g}, |s - host| {rep.state_vs_host:.2g}"
    )


def test_supervise_runs_the_deploy_session(plane_c: Path, tmp_path: Path) -> None:
    """Supervise is deploy's session with the on-board pilot: the same soft start, exit ramp,
    firmware counters, timing, events and telemetry log as `rat-hil deploy`."""
    from rat_hil.deploy.telemetry import read_log

    log = tmp_path / "onboard.mcap"
    with SitlProcess("plane", "--policy-c", str(plane_c)) as sitl:
        rep = supervise_session(sitl.path, PLANE, clusters=24, log=log)
        sitl.wait_event(lambda e: e["event"] == "state" and e["state"] == "DISARMED", 5.0)
    assert rep.exit_code == 0 and rep.termination == "clusters", rep.message
    assert rep.armed and rep.soft_start_clusters == 6 and rep.ramp_clusters == 6
    assert rep.clusters == 24 and rep.policy.startswith("onboard")
    # the firmware's counters over the whole run, as deploy reports them
    assert rep.firmware["rx_frames"] > 24 and rep.firmware["watchdog_trips"] == 0
    assert rep.timing["state_to_action"]["n"] == 24 + 6 and not rep.timing["lockstep"]
    for kind in ("arming", "armed", "exit_ramp", "disarmed"):
        assert rep.events.get(kind) == 1, rep.events
    assert rep.onboard["state_vs_host"] is not None and rep.onboard["state_vs_host"] <= TOL
    got = read_log(log)
    assert got.complete, got.truncation
    assert [m["cluster"] for m in got["/cluster"]] == list(range(1, 24 + 6 + 1))
    sup = supervise_report(rep)  # the module's JSON: the same numbers
    assert (sup.clusters, sup.ramp_clusters, sup.exit_code) == (24, 6, 0)
    assert sup.firmware["watchdog_trips"] == 0 and sup.policy_id == file_policy_id(PLANE)


def test_autonomous_mode_refusals(plane_c: Path) -> None:
    other = shipped_policy("uphill")
    with SitlProcess("plane", "--policy-c", str(plane_c)) as sitl:
        with LinkRobot(sitl.path) as robot:  # lockstep (the default): refused
            assert "policy" in robot.info.capabilities and robot.policy_id
            robot.reset()
            with pytest.raises(FirmwareRefused, match="INVALID.*needs free running"):
                robot.enter_autonomous()
            assert robot.step(np.zeros(8)).cluster_id == 1  # host actions still work
        if other is not None and file_policy_id(other) != file_policy_id(PLANE):
            seen = len(sitl.events)
            rep = supervise_run(sitl.path, other, clusters=5)
            assert rep.exit_code == 5 and "not the same policy" in rep.message
            assert not [
                e for e in sitl.events[seen:] if e["event"] == "state" and e["state"] == "ARMED"
            ]
    with SitlProcess("plane") as sitl, LinkRobot(sitl.path, lockstep=False) as robot:
        assert "policy" not in robot.info.capabilities and robot.policy_id == ""
        robot.reset()
        with pytest.raises(FirmwareRefused, match="no on-board policy"):
            robot.enter_autonomous()


def test_onboard_policy_path_uses_the_uploaded_calibration(plane_c: Path, tmp_path: Path) -> None:
    """The on-board policy's actions go through the firmware's servo table: on a SITL with
    known servo errors (--miscalibrate) it only walks once the matching table is uploaded."""
    from calibration.upload import upload
    from rat_hil.bench.calibration.in_sitl import ideal_servos
    from rat_hil.sim.sitl import ServoErrors

    seed = 2  # the plane policy does not walk with these errors (docs/results/calibration.md)
    cal = ideal_servos(seed)
    for row, ideal in zip(cal.servos, ServoErrors.draw(seed).ideal_calibration(), strict=True):
        assert row.min_us <= ideal["neutral_us"] <= row.max_us
    with SitlProcess(
        "plane",
        "--policy-c",
        str(plane_c),
        "--miscalibrate",
        str(seed),
        "--miscalibration-file",
        str(tmp_path / "errors.json"),
    ) as sitl:
        before = supervise_run(sitl.path, PLANE, clusters=CLUSTERS)
        with LinkRobot(sitl.path) as robot:
            upload(robot, cal)
        after = supervise_run(sitl.path, PLANE, clusters=CLUSTERS)
    assert after.exit_code == 0, after.message
    assert after.forward_distance_m is not None and after.forward_distance_m > 0.1
    walked_before = before.forward_distance_m or 0.0
    assert before.exit_code != 0 or walked_before < 0.5 * after.forward_distance_m, before
    print(
        f"on-board, seed {seed}: {walked_before:.3f} m (exit {before.exit_code}) on the "
        f"default table, {after.forward_distance_m:.3f} m calibrated"
    )
