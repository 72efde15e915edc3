"""`rat-hil deploy` under faults and bad input; each test asserts the outcome.

Outcomes are counts, states and frames (exit codes, report counters, the SITL's state events
and frame counts, the log's clusters), never wall-clock durations; how long a link loss, a
watchdog trip or a second Ctrl-C takes in real time is rat_hil.bench.fault_timing's
(docs/results/fault_timing.md).

- the SITL killed mid-run, the robot-side cable pulled: exit 6 on the closed port (no link
  timeout waited out), a clear message, the log complete up to the fault;
- the host killed with SIGKILL: the firmware's watchdog disarms (measured in frames);
- a wrong-shape ONNX file, a contract mismatch, a protocol version mismatch: refused before
  arming (the SITL never reports ARMED);
- a missing port, a permission problem, a busy port: exit 3 with the documented message;
- Ctrl-C (and SIGTERM): ramp to rest and disarm; a second Ctrl-C disarms at once;
- safety stops (tilt, NaN actions): exit 7 after the ramp and disarm.

The open-loop gait drives the runs where the policy is not the point (a random network can
fall over and end the run early).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from links import LINKS, serial_only, sitl_args
from waits import events_before_mark, until

from rat_hil.cli.main import main as cli_main
from rat_hil.deploy.telemetry import read_log
from rat_hil.robot.link import LinkRobot
from rat_hil.sim.sitl import SitlProcess

pytestmark = pytest.mark.timeout(120)

DEPLOY = [sys.executable, "-m", "rat_hil.cli.main", "deploy"]


# ---- helpers --------------------------------------------------------------------------------
class DeployProcess:
    """`rat-hil deploy ... --json --quiet` as a child process that is always reaped."""

    def __init__(self, *args: str, user: list[str] | None = None) -> None:
        cmd = [*(user or []), *DEPLOY, *args, "--json", "--quiet"]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.stdout = self.stderr = ""

    def wait(self, timeout: float = 60.0) -> tuple[int, dict, str]:
        try:
            self.stdout, self.stderr = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.stdout, self.stderr = self.proc.communicate()
            raise
        report = json.loads(self.stdout) if self.stdout.strip() else {}
        return self.proc.returncode, report, self.stderr

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()


@pytest.fixture()
def deploy_procs() -> Iterator[list[DeployProcess]]:
    procs: list[DeployProcess] = []
    yield procs
    for p in procs:
        p.close()


def state_events(sitl: SitlProcess, state: str, after: int = 0) -> list[dict]:
    return [e for e in sitl.events[after:] if e["event"] == "state" and e["state"] == state]


def armed_before_mark(sitl: SitlProcess, after: int) -> list[dict]:
    """The ARMED events since `after`, all of them: those the SITL reported before a marker
    session of ours (tests/waits.py), not those that happened to arrive by now."""
    return [
        e
        for e in events_before_mark(sitl, after)
        if e["event"] == "state" and e["state"] == "ARMED"
    ]


def wait_state(sitl: SitlProcess, state: str, after: int = 0, timeout: float = 20.0) -> dict:
    return sitl.wait_event(
        lambda e: e["event"] == "state" and e["state"] == state, timeout, after=after
    )


def in_process(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, dict, str]:
    rc = cli_main(["deploy", *args, "--json", "--quiet"])
    out, err = capsys.readouterr()
    return rc, json.loads(out), err


def logged(path: Path, topic: str = "/cluster") -> list[dict]:
    """What a running deploy's log holds of a topic so far (it flushes every cluster and
    every event); nothing before its header is on disk."""
    try:
        return read_log(path)[topic]
    except Exception:  # noqa: BLE001 - not written yet (no file, no header)
        return []


def wait_logged(path: Path, clusters: int) -> None:
    """Wait until the deploy's log holds `clusters` clusters: the run is at least that far."""
    until(lambda: len(logged(path)) >= clusters, f"{clusters} clusters in {path.name}")


def assert_log_consecutive(path: Path, report: dict | None = None) -> int:
    """Every cluster up to the end (or the cut) is in the log, in order; returns the count."""
    log = read_log(path)
    clusters = [m["cluster"] for m in log["/cluster"]]
    assert clusters == list(range(1, len(clusters) + 1))
    if report:
        assert len(clusters) == report["clusters"] + report["ramp_clusters"]
    return len(clusters)


@pytest.fixture(scope="module", params=LINKS)
def link(request: pytest.FixtureRequest) -> str:
    """The link of the tests that take it: serial (MAVLink) and slcan (CAN)."""
    return request.param


@pytest.fixture(scope="module")
def shared_sitl(link: str) -> Iterator[SitlProcess]:
    """One SITL for the refusals (they must leave it untouched: never armed by them; the
    marker sessions that settle its events arm it, after each refusal)."""
    with SitlProcess("plane", *sitl_args(link)) as proc:
        yield proc


def _export(d: Path, name: str, n_step: int) -> Path:
    from rat_hil.training.export import export_checkpoint
    from rat_hil.training.stand_in import random_checkpoint

    export_checkpoint(random_checkpoint(d / f"{name}.pt", seed=1, n_step=n_step), d / name)
    return d / name


@pytest.fixture(scope="module")
def policies(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Randomly initialised learner networks exported with their contract, and bad files."""
    import onnx
    from onnx import TensorProto, helper

    from rat_hil.core.contract import PolicyContract, reward_constants
    from rat_hil.sim.env import OBS_LAYOUT
    from rat_hil.training.export import attach_contract

    d = tmp_path_factory.mktemp("policies")
    out = {"n_step_3": _export(d, "n3.onnx", 3)}
    # wrong shape: 22 inputs (a state without one entry)
    x = helper.make_tensor_value_info("state", TensorProto.FLOAT, ["batch", 22])
    y = helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", 8])
    w = helper.make_tensor("w", TensorProto.FLOAT, [22, 8], np.zeros(22 * 8).tolist())
    graph = helper.make_graph(
        [helper.make_node("MatMul", ["state", "w"], ["action"])], "wrong", [x], [y], [w]
    )
    onnx.save(
        helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]),
        d / "wrong_shape.onnx",
    )
    out["wrong_shape"] = d / "wrong_shape.onnx"
    # Policies that are fine on the neutral state (the test inference before arming passes)
    # and go bad as soon as the robot moves: m = |s| . W sums |vel| and |gyro| (0 at rest).
    # NaN: sqrt(-m); +inf: exp(1e9 m); out of range: 1.5 + 0 m (finite, always clamped);
    # far out of range: 5 + 0 m (a fault of the policy, held as NaN is: issue 26).
    x = helper.make_tensor_value_info("state", TensorProto.FLOAT, ["batch", 23])
    motion = np.zeros((23, 8))
    motion[9:15, :] = 1.0  # vel (3) and gyro (3) rows of s_t
    w = helper.make_tensor("w", TensorProto.FLOAT, [23, 8], motion.ravel().tolist())
    contract = PolicyContract(
        obs_layout=OBS_LAYOUT,
        n_step=5,
        obs_mode="mean",
        tick_hz=60.0,
        reward=reward_constants(),
        opset=17,
    )
    tails = {
        "nan": [helper.make_node("Neg", ["m"], ["n"]), helper.make_node("Sqrt", ["n"], ["action"])],
        "inf": [
            helper.make_node("Mul", ["m", "big"], ["n"]),
            helper.make_node("Exp", ["n"], ["action"]),
        ],
        "clamped": [
            helper.make_node("Mul", ["m", "zero"], ["n"]),
            helper.make_node("Add", ["n", "three"], ["action"]),
        ],
        "wild": [
            helper.make_node("Mul", ["m", "zero"], ["n"]),
            helper.make_node("Add", ["n", "five"], ["action"]),
        ],
    }
    consts = [
        helper.make_tensor("big", TensorProto.FLOAT, [1], [1e9]),
        helper.make_tensor("zero", TensorProto.FLOAT, [1], [0.0]),
        helper.make_tensor("three", TensorProto.FLOAT, [1], [1.5]),
        helper.make_tensor("five", TensorProto.FLOAT, [1], [5.0]),
    ]
    for name, tail in tails.items():
        nodes = [
            helper.make_node("Abs", ["state"], ["a"]),
            helper.make_node("MatMul", ["a", "w"], ["m"]),
            *tail,
        ]
        graph = helper.make_graph(nodes, name, [x], [y], [w, *consts])
        model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
        onnx.save(attach_contract(model, contract), d / f"{name}.onnx")
        out[name] = d / f"{name}.onnx"
    return out


# ---- the link fails while running -----------------------------------------------------------
def test_sitl_killed_mid_run(link: str, tmp_path: Path, deploy_procs: list[DeployProcess]) -> None:
    log = tmp_path / "killed.mcap"
    with SitlProcess("plane", *sitl_args(link)) as sitl:
        dep = DeployProcess("--gait", "--port", sitl.port, "--lockstep", "--log", str(log))
        deploy_procs.append(dep)
        wait_state(sitl, "RUNNING")
        wait_logged(log, 11)  # a run to kill: more than 10 clusters in
        sitl.proc.kill()  # type: ignore[union-attr]
        rc, report, err = dep.wait(timeout=15)  # a hang guard
    assert rc == 6, err
    assert report["termination"] == "link_lost" and report["ramp_clusters"] == 0
    # seen as the port closing (LinkClosed), not as silence waited out (LinkTimeout: "no ...
    # within")
    assert "went away" in report["message"] and "within" not in report["message"]
    assert "error:" in err and "link" in err and sitl.path in err
    assert report["clusters"] > 10
    n = assert_log_consecutive(log, report)
    ends = read_log(log).events("deploy_end")
    assert ends and ends[-1]["data"]["summary"]["exit_code"] == 6
    print(f"SITL killed: deploy exited {rc}, {n} clusters logged; {report['message']!r}")


def test_cable_pulled_at_the_robot(
    link: str, tmp_path: Path, deploy_procs: list[DeployProcess]
) -> None:
    """SIGUSR1 makes the SITL close its pty (the firmware runs on and its watchdog disarms)."""
    log = tmp_path / "unplug.mcap"
    with SitlProcess("plane", *sitl_args(link)) as sitl:
        dep = DeployProcess("--gait", "--port", sitl.port, "--log", str(log))
        deploy_procs.append(dep)
        wait_state(sitl, "RUNNING")
        wait_logged(log, 2)  # a run in progress
        seen = len(sitl.events)
        sitl.unplug()
        rc, report, err = dep.wait(timeout=15)  # a hang guard
        disarm = wait_state(sitl, "DISARMED", after=seen, timeout=5)
    assert rc == 6, err
    assert report["termination"] == "link_lost"
    assert "closed" in report["message"] and "within" not in report["message"]  # the port
    assert disarm["watchdog_trips"] >= 1  # nobody could send DISARM: the watchdog did
    assert_log_consecutive(log, report)


def test_host_killed_the_watchdog_disarms(
    link: str, tmp_path: Path, deploy_procs: list[DeployProcess]
) -> None:
    log = tmp_path / "host_killed.mcap"
    with SitlProcess("plane", *sitl_args(link)) as sitl:
        dep = DeployProcess("--gait", "--port", sitl.port, "--log", str(log))  # free running
        deploy_procs.append(dep)
        running = wait_state(sitl, "RUNNING")  # the soft start (0.5 s at neutral) runs first
        wait_logged(log, 6)  # a run to kill, with a few flushed clusters
        dep.proc.send_signal(signal.SIGKILL)
        dep.proc.wait(10)
        event = wait_state(sitl, "DISARMED", after=sitl.events.index(running), timeout=3)
        watchdog = int(event["watchdog_ticks"])
        after_running = [
            e["state"]
            for e in sitl.events[sitl.events.index(running) + 1 :]
            if e["event"] == "state"
        ]
    # the deploy was still running when it was killed (it did not exit on its own) and the
    # first state change of its run is the watchdog's disarm: the trip is the kill's
    assert dep.proc.returncode == -signal.SIGKILL
    assert after_running == ["DISARMED"] and event["watchdog_trips"] == 1
    assert event["frames_since_host"] <= watchdog == 15  # 250 ms at 60 Hz
    assert event["watchdog_frames"] == watchdog  # free running: every frame counts
    # the log of a SIGKILLed deploy: every cluster up to the last flushed one (about 12 by now)
    assert assert_log_consecutive(log) >= 6
    print(
        f"host killed: watchdog disarmed after {event['frames_since_host']} frames "
        f"(watchdog {watchdog})"
    )


# ---- refused before arming ------------------------------------------------------------------
def test_wrong_shape_onnx_is_refused_before_arming(
    shared_sitl: SitlProcess, policies: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    seen = len(shared_sitl.events)
    rc, report, err = in_process(capsys, str(policies["wrong_shape"]), "--port", shared_sitl.port)
    assert rc == 2 and report["termination"] == "bad policy" and not report["armed"]
    assert "22 inputs" in report["message"] and "23" in report["message"]
    assert "refused before arming" in err
    assert not armed_before_mark(shared_sitl, seen)


def test_missing_policy_file_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    rc, report, _ = in_process(capsys, "/nonexistent/policy.onnx", "--port", "/dev/null")
    assert rc == 2 and "not found" in report["message"]


def test_contract_mismatch_is_refused_before_arming(
    shared_sitl: SitlProcess, policies: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    seen = len(shared_sitl.events)
    rc, report, err = in_process(capsys, str(policies["n_step_3"]), "--port", shared_sitl.port)
    assert rc == 5 and report["termination"] == "contract mismatch", err
    assert "n_step" in report["message"] and "3 ticks" in report["message"]
    assert "runs 5" in report["message"] and not report["armed"]
    assert report["robot"]["n_step"] == 5  # the handshake ran: the check is against the robot
    assert not armed_before_mark(shared_sitl, seen)


def test_version_mismatch_is_refused_before_arming(
    shared_sitl: SitlProcess, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(LinkRobot, "protocol_version", 99)
    seen = len(shared_sitl.events)
    rc, report, _ = in_process(capsys, "--gait", "--port", shared_sitl.port)
    assert rc == 4 and report["termination"] == "version mismatch"
    assert "v99" in report["message"] and "v1" in report["message"]
    monkeypatch.undo()  # (the marker's session speaks the real version)
    assert not armed_before_mark(shared_sitl, seen)


def test_calibration_mismatch_is_refused_before_arming(
    shared_sitl: SitlProcess, capsys: pytest.CaptureFixture[str]
) -> None:
    seen = len(shared_sitl.events)
    rc, report, _ = in_process(
        capsys, "--gait", "--port", shared_sitl.port, "--expect-calibration", "0x12345678"
    )
    assert rc == 5 and "909f65bd" in report["message"]
    assert not armed_before_mark(shared_sitl, seen)


# ---- the port -------------------------------------------------------------------------------
def test_missing_port(capsys: pytest.CaptureFixture[str]) -> None:
    rc, report, err = in_process(capsys, "--gait", "--port", "/dev/ttyUSB_rat_hil_missing")
    assert rc == 3 and report["termination"] == "port missing"
    assert "no such port '/dev/ttyUSB_rat_hil_missing'" in err
    assert "/dev/ttyUSB*" in err or "serial devices present" in err


def test_a_transport_that_does_not_exist_is_a_usage_error(
    capsys: pytest.CaptureFixture[str],
) -> None:
    rc, report, err = in_process(capsys, "--gait", "--port", "can://0")
    assert rc == 2 and report["termination"] == "usage", err
    assert "serial://" in err and "slcan://" in err  # it lists what is supported


@pytest.mark.parametrize(
    ("port", "words"),
    [
        (
            "slcan:///dev/ttyACM_rat_hil_missing",
            "no such port 'slcan:///dev/ttyACM_rat_hil_missing'",
        ),
        ("socketcan://rat_missing0", "no such CAN interface 'rat_missing0'"),
    ],
)
def test_missing_can_adapter_or_interface(
    capsys: pytest.CaptureFixture[str], port: str, words: str
) -> None:
    rc, report, err = in_process(capsys, "--gait", "--port", port)
    assert rc == 3 and report["termination"] == "port missing", err
    assert words in err


def test_permission_denied(shared_sitl: SitlProcess, deploy_procs: list[DeployProcess]) -> None:
    """A real EACCES: the SITL's pty (owned by us, mode 0600) opened by an unprivileged user."""
    serial_only(shared_sitl, "the serial port's permission message")
    if os.geteuid() == 0:
        if shutil.which("setpriv") is None:
            pytest.skip("needs setpriv to run deploy as an unprivileged user")
        user = ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups"]
    else:
        pytest.skip("run as root (uses setpriv to become 'nobody'); as a user chmod 000 works")
    assert os.stat(shared_sitl.path).st_mode & 0o077 == 0  # only its owner may open it
    dep = DeployProcess("--gait", "--port", shared_sitl.port, user=user)
    deploy_procs.append(dep)
    rc, report, err = dep.wait(timeout=60)
    assert rc == 3 and report["termination"] == "port permission", err
    assert "permission denied" in err and "sudo usermod -aG dialout $USER" in err
    assert "log out and in again" in err


def test_busy_port(shared_sitl: SitlProcess, capsys: pytest.CaptureFixture[str]) -> None:
    serial_only(shared_sitl, "python-can's slcan opens its port without an exclusive lock")
    import serial

    holder = serial.Serial(shared_sitl.path, exclusive=True)
    try:
        rc, report, err = in_process(capsys, "--gait", "--port", shared_sitl.port)
    finally:
        holder.close()
    assert rc == 3 and report["termination"] == "port busy"
    assert "busy" in err and f"lsof {shared_sitl.path}" in err


def test_handshake_timeout_on_a_silent_port(capsys: pytest.CaptureFixture[str]) -> None:
    """A port that opens but never answers (loop:// echoes our own frames back)."""
    rc, report, _ = in_process(capsys, "--gait", "--port", "loop://", "--connect-timeout", "0.5")
    assert rc == 4 and report["termination"] == "handshake"
    assert "RAT_HELLO" in report["message"]


# ---- signals --------------------------------------------------------------------------------
@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_ctrl_c_ramps_to_rest_and_disarms(
    link: str, sig: int, code: int, tmp_path: Path, deploy_procs: list[DeployProcess]
) -> None:
    log = tmp_path / "int.mcap"
    with SitlProcess("plane", *sitl_args(link)) as sitl:
        dep = DeployProcess("--gait", "--port", sitl.port, "--log", str(log))  # free running
        deploy_procs.append(dep)
        wait_state(sitl, "RUNNING")
        wait_logged(log, 2)  # a run in progress
        seen = len(sitl.events)
        dep.proc.send_signal(sig)
        rc, report, err = dep.wait(timeout=10)
        disarm = wait_state(sitl, "DISARMED", after=seen, timeout=3)
    assert rc == code, err
    assert "error" not in err and "deploy: interrupted" in err  # the user stopped it
    assert report["termination"] == "interrupted" and report["ramp_clusters"] == 6
    assert disarm["watchdog_trips"] == 0  # the host disarmed it, not the watchdog
    log_data = read_log(log)
    assert log_data.complete and log_data.events("exit_ramp") and log_data.events("disarmed")
    assert_log_consecutive(log, report)
    # the ramp ends in the rest pose
    assert np.allclose(log_data["/action"][-1]["action"], 0.0)


def test_second_ctrl_c_disarms_at_once(
    link: str, tmp_path: Path, deploy_procs: list[DeployProcess]
) -> None:
    log = tmp_path / "twice.mcap"  # (where the run shows how far it is)
    with SitlProcess("plane", *sitl_args(link)) as sitl:
        dep = DeployProcess("--gait", "--port", sitl.port, "--ramp", "2.0", "--log", str(log))
        deploy_procs.append(dep)  # (a long ramp: 24 clusters)
        wait_state(sitl, "RUNNING")
        wait_logged(log, 2)  # a run in progress
        seen = len(sitl.events)
        dep.proc.send_signal(signal.SIGINT)
        # inside the 2 s ramp, one of its clusters done: its second action is in the log
        until(
            lambda: sum(a["controller"] == "exit-ramp" for a in logged(log, "/action")) >= 2,
            "two exit-ramp actions in the log",
        )
        dep.proc.send_signal(signal.SIGINT)
        disarm = wait_state(sitl, "DISARMED", after=seen, timeout=3)
        rc, report, err = dep.wait(timeout=10)
    assert rc == 130, err
    assert report["termination"] == "immediate_disarm"
    assert 0 < report["ramp_clusters"] < 24  # the 2 s ramp was cut short
    # the host's own DISARM, in the frame that carried it (the firmware's count of frames
    # without the host is 0), not the watchdog after silence; the milliseconds from the
    # signal to it: bench.fault_timing
    assert disarm["watchdog_trips"] == 0 and disarm["previous"] == "RUNNING"
    assert disarm["watchdog_frames"] == 0
    print(f"second Ctrl-C: DISARMED after {report['ramp_clusters']} ramp clusters")


# ---- safety stops ---------------------------------------------------------------------------
def test_tilt_stop_ramps_and_disarms(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "tilt.mcap"
    with SitlProcess("plane") as sitl:
        rc, report, _ = in_process(
            capsys,
            "--gait",
            "--port",
            sitl.path,
            "--lockstep",
            "--tilt-limit",
            "2",
            "--log",
            str(log),
        )
        wait_state(sitl, "DISARMED", after=1, timeout=3)
    assert rc == 7 and report["termination"] == "fall" and "tilt" in report["message"]
    assert report["ramp_clusters"] >= 6 and report["events"]["disarmed"] == 1
    assert report["max_tilt_deg"] > 2
    assert_log_consecutive(log, report)


@pytest.mark.parametrize("name", ["nan", "inf"])
def test_nan_actions_are_held_then_stop(
    policies: dict[str, Path], capsys: pytest.CaptureFixture[str], name: str
) -> None:
    """NaN and +inf alike: caught before any clipping (+inf never becomes +1), held, then a
    safety stop after three clusters in a row."""
    with SitlProcess("plane") as sitl:
        rc, report, _ = in_process(capsys, str(policies[name]), "--port", sitl.path, "--lockstep")
    assert rc == 7 and report["termination"] == "nan"
    assert report["safety"]["clamped"] == 0  # nothing was clipped: it was all held
    assert report["safety"]["nan_replaced"] == 3 and report["clusters"] == 2
    assert report["ramp_clusters"] >= 1 and report["events"]["disarmed"] == 1


def test_out_of_range_outputs_are_counted_as_clamped(
    policies: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    with SitlProcess("plane") as sitl:
        rc, report, _ = in_process(
            capsys, str(policies["clamped"]), "--port", sitl.path, "--lockstep", "--clusters", "8"
        )
    assert rc == 0, report["message"]
    assert report["safety"]["clamped"] == 8 and report["safety"]["nan_replaced"] == 0


def test_far_out_of_range_outputs_are_a_policy_fault(
    policies: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    """An output of 5 is not clamped to 1 and run (issue 26): held as a non-finite one is,
    then a safety stop after three clusters in a row."""
    with SitlProcess("plane") as sitl:
        rc, report, _ = in_process(capsys, str(policies["wild"]), "--port", sitl.path, "--lockstep")
    assert rc == 7 and report["termination"] == "nan" and "out-of-range" in report["message"]
    assert report["safety"]["clamped"] == 0 and report["safety"]["out_of_range_replaced"] == 3


# ---- option ranges ----------------------------------------------------------------------------
@pytest.mark.parametrize(
    "args",
    [
        ["--watchdog-ticks", "70000"],
        ["--watchdog-ticks", "1"],
        ["--watchdog-ticks", "31"],
        ["--link-timeout", "0"],
        ["--link-timeout", "nan"],
        ["--baud", "-5"],
        ["--ramp", "-1"],
        ["--tilt-limit", "200"],
        ["--max-delta-per-tick", "0"],
        ["--servo-limit", "0.5,1"],
        ["--deadline-ms", "inf"],
        ["--clusters", "0"],
    ],
)
def test_out_of_range_options_are_usage_errors(
    args: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        cli_main(["deploy", "--gait", "--port", "/nonexistent/tty", *args])
    assert exc.value.code == 2
    assert "error: argument" in capsys.readouterr().err
