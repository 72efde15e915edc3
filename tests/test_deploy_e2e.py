"""`rat-hil deploy` against `rat-hil sitl`, end to end, as separate processes over the pty.

The SITL reports the twin's ground truth (rat_hil/link/truth.py), so "moves forward" is the
trunk's x displacement in the twin, not an estimate. Every deploy here runs with a bounded
subprocess timeout and every SITL is stopped by its context manager.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from links import LINKS, sitl_args

import mujoco_twin
from rat_hil.deploy.telemetry import read_log
from rat_hil.policies import estimated_policy, randomized_policy, shipped_policy
from rat_hil.sim.sitl import SitlProcess

pytestmark = pytest.mark.timeout(180)

CLUSTERS = 120  # 10 s of robot time at 60 Hz and N_step 5
#: forward progress (m) that counts as "moves forward" in CLUSTERS clusters; the paper's
#: slowest scene (uphill, 1.62 cm/s) makes about 0.16 m in 10 s
MIN_FORWARD_M = 0.03


def run_deploy(*args: str, timeout: float = 120.0) -> tuple[int, dict, str]:
    cmd = [sys.executable, "-m", "rat_hil.cli.main", "deploy", *args, "--json", "--quiet"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    report = json.loads(proc.stdout) if proc.stdout.strip() else {}
    return proc.returncode, report, proc.stderr


def armed_events(sitl: SitlProcess) -> list[dict]:
    return [e for e in sitl.events if e["event"] == "state" and e["state"] == "ARMED"]


def assert_log_holds_every_cluster(path: Path, report: dict) -> None:
    log = read_log(path)
    assert log.complete, log.truncation
    total = report["clusters"] + report["ramp_clusters"]
    clusters = [m["cluster"] for m in log["/cluster"]]
    assert clusters == list(range(1, total + 1))
    assert log.count("/action") == total and log.count("/timing") == total
    # per-tick telemetry of every cluster; free running adds the ticks of held (late) clusters.
    # In lockstep the firmware may also run a tick while armed before its first action arrives
    # (it depends on scheduling: seen on a loaded machine); that tick is real and logged too.
    ticks = log.count("/tick")
    if report["timing"]["lockstep"]:
        assert 5 * total <= ticks <= 5 * total + 5, (ticks, total)
    else:
        assert ticks >= 5 * total, (ticks, total)
    kinds = [e["kind"] for e in log["/event"]]
    for kind in ("deploy_start", "armed", "exit_ramp", "disarmed", "deploy_end"):
        assert kind in kinds, kinds
    end = log.events("deploy_end")[-1]["data"]["summary"]
    assert end["clusters"] == report["clusters"] and end["exit_code"] == 0
    # the cluster states the log holds are the ground truth the SITL reported
    x = [m["forward_distance_m"] for m in log["/cluster"]]
    assert all(v is not None for v in x)
    last_policy = log["/cluster"][report["clusters"] - 1]["forward_distance_m"]
    assert np.isfinite(last_policy)


def check_walk(sitl: SitlProcess, tmp_path: Path, *policy_args: str, mode: str = "--lockstep"):
    log = tmp_path / "deploy.mcap"
    args = [*policy_args, "--port", sitl.port, "--clusters", str(CLUSTERS), "--log", str(log)]
    if mode:
        args.append(mode)
    rc, report, err = run_deploy(*args)
    assert rc == 0, err
    assert report["termination"] == "clusters" and report["clusters"] == CLUSTERS
    assert report["armed"] and report["ramp_clusters"] >= 6
    assert report["forward_distance_m"] > MIN_FORWARD_M, report
    assert report["events"].get("disarmed") == 1
    assert report["timing"]["state_to_action"]["n"] == CLUSTERS + report["ramp_clusters"]
    # the firmware ended disarmed: the SITL saw the state change
    sitl.wait_event(lambda e: e["event"] == "state" and e["state"] == "DISARMED", 5.0)
    assert_log_holds_every_cluster(log, report)
    return report


#: Episodes per scene and how many must walk: the physics is chaotic (a MuJoCo patch release
#: turned single episodes of planks and stairs into falls), so one episode's outcome is not a
#: test. Each episode starts from its own seeded start pose (SITL --reset-noise/--seed), but
#: the ticks between the arm and the first action depend on the host's timing, so the same
#: seeds do not repeat an outcome; a safety stop (exit 7: tilt > 45 deg or fall) is the policy
#: failing, any other failure is a bug. Measured on MuJoCo 4.1.0 (2026-12-16, 6 runs of 6
#: episodes): stairs, the weakest, 23 of 36 episodes walked (64 %; single runs 2 to 6 of 6);
#: planks and logs about 3 of 4, plane and uphill all. Margin: 3 of 10; at 64 % per episode
#: that fails 0.6 % of runs (binomial; runs scatter more than that, so it is not a bound).
WALK_EPISODES = 10
WALK_MIN_OK = 3
WALK_RESET_NOISE = "0.02"  # rad, as in training


@pytest.mark.timeout(600)
# the plane in the default run, the obstacle scenes in the extended tier (pyproject.toml):
# the deploy path is the same, only the policy and the physics differ
@pytest.mark.parametrize(
    "terrain",
    [
        t if t == "plane" else pytest.param(t, marks=pytest.mark.extended)
        for t in mujoco_twin.SCENES
    ],
)
def test_shipped_policy_walks_forward_through_deploy(terrain: str, tmp_path: Path) -> None:
    policy = shipped_policy(terrain)
    if policy is None:
        pytest.skip(f"no shipped policy rat_hil/policies/{terrain}.onnx yet (being trained)")
    outcomes = []
    with SitlProcess(terrain, "--reset-noise", WALK_RESET_NOISE, "--seed", "100") as sitl:
        for k in range(WALK_EPISODES):
            log = tmp_path / f"deploy{k}.mcap"
            rc, report, err = run_deploy(
                str(policy),
                "--port",
                sitl.path,
                "--lockstep",
                "--clusters",
                str(CLUSTERS),
                "--log",
                str(log),
            )
            assert rc in (0, 7), err  # 7: safety stop; anything else is not physics
            sitl.wait_event(lambda e: e["event"] == "state" and e["state"] == "DISARMED", 5.0)
            if rc == 0:
                assert report["termination"] == "clusters" and report["clusters"] == CLUSTERS
                assert report["armed"] and report["ramp_clusters"] >= 6
                assert report["events"].get("disarmed") == 1
                assert_log_holds_every_cluster(log, report)
            outcomes.append(
                (
                    rc,
                    report.get("termination"),
                    report.get("forward_distance_m"),
                    report.get("max_tilt_deg"),
                )
            )
    print(f"{terrain}: (exit, termination, forward m, max tilt deg) per episode: {outcomes}")
    ok = sum(rc == 0 and x > MIN_FORWARD_M for rc, _, x, _ in outcomes)
    assert ok >= WALK_MIN_OK, outcomes


@pytest.mark.timeout(600)
# both deployable plane policies, each over one link (the suite's time: deploy's code is the
# same on both links, which the other tests here cover); the estimated one (24 s, the slowest
# test) in the extended tier
@pytest.mark.parametrize(
    ("link", "which"),
    [("serial", "randomized"), pytest.param("slcan", "estimated", marks=pytest.mark.extended)],
)
def test_deployable_plane_policy_walks_forward_through_deploy(
    link: str, which: str, tmp_path: Path
) -> None:
    """The plane policies trained on the estimated observation (estimated/: on the nominal
    twin; randomized/: with domain randomisation): the SITL's firmware runs the on-board
    estimator on the twin's IMU model (deploy configures the obs mode from the contract), the
    same margin as the privileged policies."""
    policy = {"estimated": estimated_policy, "randomized": randomized_policy}[which]("plane")
    assert policy is not None, f"no rat_hil/policies/{which}/plane.onnx"
    outcomes = []
    with SitlProcess(
        "plane", *sitl_args(link), "--reset-noise", WALK_RESET_NOISE, "--seed", "100"
    ) as sitl:
        for _ in range(WALK_EPISODES):
            rc, report, err = run_deploy(
                str(policy), "--port", sitl.port, "--lockstep", "--clusters", str(CLUSTERS)
            )
            assert rc in (0, 7), err
            sitl.wait_event(lambda e: e["event"] == "state" and e["state"] == "DISARMED", 5.0)
            outcomes.append((rc, report.get("forward_distance_m")))
    print(f"{which} plane: (exit, forward m) per episode: {outcomes}")
    assert sum(rc == 0 and x > MIN_FORWARD_M for rc, x in outcomes) >= WALK_MIN_OK, outcomes


@pytest.mark.parametrize("link", LINKS)
def test_open_loop_gait_walks_forward_through_deploy(link: str, tmp_path: Path) -> None:
    """The deploy path itself (no trained policy needed): the bring-up trot walks, over the
    serial link and over CAN (slcan)."""
    with SitlProcess("plane", *sitl_args(link)) as sitl:
        report = check_walk(sitl, tmp_path, "--gait")
    assert report["safety"]["nan_replaced"] == 0


@pytest.mark.parametrize("link", LINKS)
def test_free_running_deploy_against_realtime_sitl(link: str, tmp_path: Path) -> None:
    """A robot's timing: the firmware free running at 60 Hz, the host must keep up."""
    policy = shipped_policy("plane")
    args = (str(policy),) if policy is not None else ("--gait",)
    log = tmp_path / "rt.mcap"
    with SitlProcess("plane", "--realtime", *sitl_args(link)) as sitl:
        rc, report, err = run_deploy(
            *args, "--port", sitl.port, "--clusters", "48", "--log", str(log)
        )
    assert rc == 0, err
    t = report["timing"]
    assert not t["lockstep"] and t["state_to_action"]["n"] == 48 + report["ramp_clusters"]
    # on a loaded 2-core CI machine a few clusters may come late; most must not
    assert t["late_clusters"] <= 5, t
    print(f"free running: late {t['late_clusters']}, state->action {t['state_to_action']}")
    assert report["forward_distance_m"] > 0.0
    assert_log_holds_every_cluster(log, report)


@pytest.mark.parametrize("link", LINKS)
def test_dry_run_checks_everything_and_arms_nothing(
    link: str, tmp_path: Path, random_policy: Path
) -> None:
    with SitlProcess("plane", *sitl_args(link)) as sitl:
        rc, report, err = run_deploy(
            str(random_policy),
            "--port",
            sitl.port,
            "--dry-run",
            "--log",
            str(tmp_path / "dry.mcap"),
        )
        events = list(sitl.events)
    assert rc == 0, err
    assert report["termination"] == "dry_run" and not report["armed"]
    assert report["clusters"] == 0 and report["timing"]["inference"]["n"] == 50
    assert report["robot"]["n_step"] == 5 and report["robot"]["protocol_version"] == 1
    assert not [e for e in events if e["event"] == "state" and e["state"] != "DISARMED"]
    log = read_log(tmp_path / "dry.mcap")
    assert log.count("/cluster") == 0 and log.events("deploy_end")


@pytest.fixture(scope="module")
def random_policy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A randomly initialised learner network exported with its contract (N_step 5)."""
    from rat_hil.training.export import export_checkpoint
    from rat_hil.training.stand_in import random_checkpoint

    d = tmp_path_factory.mktemp("policy")
    export_checkpoint(random_checkpoint(d / "ckpt.pt", seed=3), d / "random.onnx")
    return d / "random.onnx"
