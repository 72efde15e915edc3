"""HITL: the firmware image on QEMU's netduinoplus2 (Cortex-M4F) against the twin.

- the board's instruction counter counts instructions (a 2000-instruction loop, at boot);
- SITL vs HITL parity: the same seeded episodes of the shipped plane policy (host side,
  lockstep) give bitwise the same cluster states, contacts, n_air, flags and ground truth.
  Expected bitwise and asserted so: the core does the cluster filter and the servo mapping in
  float32 without FMA contraction (-ffp-contract=off, both builds), IEEE single on both CPUs
  (the M4F's FPU without flush-to-zero), and the board feeds the host's bytes between the same
  frames as the SITL (RAT_HIL_CLOCK.host_bytes); the twin and the servo model are the same
  Python objects;
- the estimator's servo model uploaded to both: bitwise the same estimated cluster states;
- `rat-hil deploy` against `rat-hil hitl` (separate processes, the pty), and an on-board
  policy episode (the plane policy compiled into the image, autonomous mode);
- clear errors when QEMU or the cross compiler is missing.

Skipped, with the reason, where qemu-system-arm or arm-none-eabi-gcc is not installed.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from rat_hil.bench.hitl import policy_episode as bench_episode
from rat_hil.core.cluster import ClusterState
from rat_hil.policies import shipped_policy
from rat_hil.sim import hitl
from rat_hil.sim.sitl import SitlProcess


def _unavailable() -> str | None:
    try:
        hitl.check_tools()
    except hitl.HitlUnavailable as exc:
        return str(exc)
    return None


needs_hitl = pytest.mark.skipif(_unavailable() is not None, reason=str(_unavailable()))
pytestmark = pytest.mark.timeout(300)

PLANE = shipped_policy("plane")
SEEDS = (1, 2, 3)
PARITY_CLUSTERS = 30
RESET_NOISE = "0.02"


@pytest.fixture(scope="module")
def image() -> Path:
    if _unavailable() is not None:
        pytest.skip(str(_unavailable()))
    return hitl.build_image()  # before the processes start: they must not build on startup


@pytest.fixture(scope="module")
def hitl_proc(image: Path) -> Iterator[hitl.HitlProcess]:
    with hitl.HitlProcess("plane", "--reset-noise", RESET_NOISE) as proc:
        yield proc


def policy_episode(port: str, seed: int, clusters: int) -> list[ClusterState]:
    """The shipped plane policy on the host (lockstep), its cluster states."""
    assert PLANE is not None
    return bench_episode(port, PLANE, seed, clusters)


@needs_hitl
def test_the_instruction_counter_counts_instructions(image: Path) -> None:
    qemu = hitl.Qemu(image)
    try:
        boot = qemu.boot
    finally:
        qemu.close()
    # subs + bne, 1000 times, between two reads of TIM2 (QEMU -icount shift=0: 1 ns each)
    assert 2000 <= int(boot.insn_begin) <= 2004, boot
    assert int(boot.insn_end) <= 4  # two back-to-back reads


@needs_hitl
@pytest.mark.skipif(PLANE is None, reason="no shipped plane policy")
def test_onboard_policy_episode_in_hitl() -> None:
    """(Before the tests that keep a HITL process running: it would share the CPU.)"""
    from rat_hil.deploy.supervise import supervise_run
    from rat_hil.sim.sitl import policy_c_from_onnx

    assert PLANE is not None
    policy_c = policy_c_from_onnx(PLANE)  # firmware/build/policies/<its hash>: built once
    hitl.build_image(policy_c)
    steps: list = []
    with hitl.HitlProcess("plane", "--policy-c", policy_c) as proc:
        rep = supervise_run(proc.path, PLANE, clusters=24, steps=steps)
    assert rep.exit_code == 0, rep.message
    assert rep.clusters == 24 and [s.steps for s in steps] == list(range(1, 25))
    # the Cortex-M4F's float32 MLP against onnxruntime on the same states (SITL: 2.4e-7)
    assert rep.onboard_vs_onnxruntime is not None and rep.onboard_vs_onnxruntime <= 1e-5
    assert rep.forward_distance_m is not None and rep.forward_distance_m > 0.05
    costs = [e for e in proc.events if e["event"] == "costs"][-1]
    assert costs["policy_step"]["n"] >= 24
    assert 20_000 < costs["policy_step"]["mean"] < 100_000  # measured 45.4k instructions


@needs_hitl
def test_sitl_and_hitl_estimate_alike_with_the_uploaded_servo_model(image: Path) -> None:
    """The estimator's servo model uploaded over the link (RAT_EST_SERVO_SET) to the SITL's
    core and to the MCU's: bitwise the same estimated cluster states (float32 bit patterns),
    as SimRobot's (tests/test_est_servo_upload.py). (Before the tests that keep a HITL process
    running: it would share the CPU.)"""
    from rat_hil.robot.link import LinkRobot

    model = (8.7, 0.025, 1)  # unlike the default in every value
    seq = np.random.default_rng(32).uniform(-1, 1, (24, 8)).astype(np.float32).astype(float)
    runs = []
    for proc in (SitlProcess("plane"), hitl.HitlProcess("plane")):
        with proc, LinkRobot(proc.path, obs_mode="estimated") as robot:
            got = robot.set_servo_model(model)
            runs.append([robot.reset(seed=6)] + [robot.step(a) for a in seq])
        assert got[2] == 1
    for k, (a, b) in enumerate(zip(*runs, strict=True)):
        assert a.cluster_id == b.cluster_id and a.flags == b.flags, k
        for name in ("vel", "gyro", "quat"):
            assert np.array_equal(
                getattr(a, name).view(np.uint32), getattr(b, name).view(np.uint32)
            ), f"cluster {k}: {name}"
    assert max(float(np.abs(c.vel).max()) for c in runs[1]) > 1e-3  # an estimate, not zeros


@needs_hitl
@pytest.mark.skipif(PLANE is None, reason="no shipped plane policy")
def test_sitl_and_hitl_give_the_same_cluster_states(hitl_proc: hitl.HitlProcess) -> None:
    with SitlProcess("plane", "--reset-noise", RESET_NOISE) as sitl:
        ref = {s: policy_episode(sitl.path, s, PARITY_CLUSTERS) for s in SEEDS}
        sitl_seeds = [e["seed"] for e in sitl.events if e["event"] == "episode"]
    for seed in SEEDS:
        got = policy_episode(hitl_proc.path, seed, PARITY_CLUSTERS)
        assert len(got) == len(ref[seed]) >= 10, seed
        for k, (a, b) in enumerate(zip(ref[seed], got, strict=True)):
            what = f"seed {seed} cluster {k}"
            assert a.cluster_id == b.cluster_id and a.n_air == b.n_air, what
            assert a.flags == b.flags and a.n_ticks == b.n_ticks, what
            for name in ("vel", "gyro", "quat"):  # bitwise: float32 bit patterns
                assert np.array_equal(
                    getattr(a, name).view(np.uint32), getattr(b, name).view(np.uint32)
                ), f"{what}: {name}"
            assert np.array_equal(a.contact, b.contact), what
            assert np.array_equal(a.truth["position"], b.truth["position"]), what
    # the same start poses: the env's seeds reached both twins (RAT_CMD_SITL_RESET)
    episodes = [e for e in hitl_proc.events if e["event"] == "episode"]
    assert [e["seed"] for e in episodes[-len(SEEDS) :]] == sitl_seeds[-len(SEEDS) :]
    assert all(e["requested"] for e in episodes[-len(SEEDS) :])


@needs_hitl
def test_deploy_against_hitl(hitl_proc: hitl.HitlProcess) -> None:
    args = [str(PLANE)] if PLANE is not None else ["--gait"]
    cmd = [
        sys.executable,
        "-m",
        "rat_hil.cli.main",
        "deploy",
        *args,
        "--port",
        hitl_proc.path,
        "--clusters",
        "24",
        "--lockstep",
        "--json",
        "--quiet",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert report["termination"] == "clusters" and report["clusters"] == 24
    assert report["forward_distance_m"] > 0.03, report  # the twin's truth, through the relay
    hitl_proc.wait_event(lambda e: e["event"] == "state" and e["state"] == "DISARMED", 5.0)


@needs_hitl
def test_calibration_through_the_emulated_chip(hitl_proc: hitl.HitlProcess) -> None:
    """RAT_CALIB_GET 255 (eight RAT_CALIB in one burst, which once stalled the relay: QEMU
    writes the UART byte by byte and the unread socket filled) and RAT_CALIB_SET on the MCU."""
    from rat_hil.protocol import DEFAULT_SERVO_CALIBRATION, calibration_hash
    from rat_hil.robot.link import LinkRobot

    skewed = (1450.0, 480.0, -1.5, 1.5, 600, 2400, -1)
    with LinkRobot(hitl_proc.path) as robot:
        assert robot.calibration == (DEFAULT_SERVO_CALIBRATION,) * 8
        robot.set_calibration(3, skewed)
    try:
        with LinkRobot(hitl_proc.path) as robot:  # a new session reads it back
            assert robot.calibration[3] == skewed
            assert robot.info.calibration_hash == f"{calibration_hash(robot.calibration):08x}"
    finally:
        with LinkRobot(hitl_proc.path) as robot:  # the other tests expect the default table
            robot.set_calibration(3, DEFAULT_SERVO_CALIBRATION)
            assert robot.info.calibration_hash == "909f65bd"


def test_missing_tools_are_a_clear_error(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(hitl.shutil, "which", lambda name: None)
    with pytest.raises(hitl.HitlUnavailable, match="qemu-system-arm.*apt-get install"):
        hitl.check_tools()
    from rat_hil.cli.main import main

    assert main(["hitl"]) == 2
    err = capsys.readouterr().err
    assert "qemu-system-arm" in err and "arm-none-eabi-gcc" in err and "rat-hil sitl" in err


@needs_hitl
def test_servo_calibration_on_the_emulated_chip(tmp_path: Path) -> None:
    """`rat-hil calibrate --only servos` against the firmware image in QEMU with miscalibrated
    twin servos (the scripted operator looks at the HITL's twin): the same recovery as on the
    SITL (tests/test_calibrate_servos.py), through the MCU's servo mapping."""
    from calibration.file import load
    from rat_hil.bench.calibration.operator import ScriptedOperator, sitl_in_thread
    from rat_hil.cli import calibrate as cli
    from rat_hil.cli.main import build_parser
    from rat_hil.sim.sitl import ServoErrors

    seed, out = 3, tmp_path / "cal.toml"
    with sitl_in_thread(hitl.Hitl, miscalibrate=seed) as (bridge, path, _):
        op = ScriptedOperator(bridge.twin.servo_setpoints, sitl=bridge)
        # the zeros and directions only: the STOP poses and the tilt check run through the same
        # mapping and are tested on the SITL (test_calibrate_servo_range, test_servo_tilt_check)
        args = build_parser().parse_args(
            [
                "calibrate",
                "--port",
                path,
                "--robot-id",
                "0",
                "--out",
                str(out),
                "--no-range",
                "--no-tilt-check",
            ]
        )
        assert cli.main(args, operator=op) == cli.EXIT_OK
    errors, cal = ServoErrors.draw(seed), load(out)
    k0, centre = 800.0 / (np.pi / 2), 1500.0
    for k, s in enumerate(cal.servos):
        assert s.direction == errors.direction[k]
        zero = errors.direction[k] * errors.scale[k] * (s.neutral_us - centre) / k0
        assert abs(zero + errors.zero_rad[k]) <= 0.005, k
