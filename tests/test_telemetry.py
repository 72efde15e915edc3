"""Telemetry logs: `rat-hil run --log` records every cluster, logs survive kill -9, replay."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from test_contract import contract, tiny_onnx

from rat_hil.cli.main import main as cli
from rat_hil.deploy.telemetry import TelemetryWriter, read_log, recover


@pytest.fixture(scope="module")
def run_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, dict]:
    tmp = tmp_path_factory.mktemp("telemetry")
    policy = tiny_onnx(tmp / "policy.onnx", meta=contract().to_metadata())
    log = tmp / "run.mcap"
    out = tmp / "report.json"
    code = subprocess.run(
        [
            sys.executable,
            "-m",
            "rat_hil.cli.main",
            "run",
            "--policy",
            str(policy),
            "--episodes",
            "2",
            "--episode-ticks",
            "100",
            "--log",
            str(log),
            "--json",
            "--viewer",
            "off",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert code.returncode == 0, code.stderr
    out.write_text(code.stdout)
    return log, policy, json.loads(code.stdout)


def test_run_log_holds_every_cluster_and_tick(run_log: tuple[Path, Path, dict]) -> None:
    path, _, report = run_log
    log = read_log(path)
    assert log.complete and not log.truncation
    n_clusters = [ep["clusters"] for ep in report["episodes"]]
    assert log.count("/cluster") == log.count("/action") == log.count("/timing") == sum(n_clusters)
    for ep, n in enumerate(n_clusters):
        got = [m["cluster"] for m in log["/cluster"] if m["episode"] == ep]
        assert got == list(range(1, n + 1))  # every cluster, in order
    # N_step ticks per cluster, plus the reset cluster of each episode.
    assert log.count("/tick") == 5 * (sum(n_clusters) + len(n_clusters))
    tick = log["/tick"][7]
    assert len(tick["servo_targets"]) == 8 and len(tick["quat"]) == 4
    cl = log["/cluster"][0]
    assert len(cl["state"]) == 23 and set(cl["reward_terms"]) == {"forward", "trap", "energy"}
    kinds = [e["kind"] for e in log["/event"]]
    assert kinds == [
        "run_start",
        "episode_start",
        "episode_end",
        "episode_start",
        "episode_end",
        "run_end",
    ]
    ends = log.events("episode_end")
    assert [e["data"]["summary"]["clusters"] for e in ends] == n_clusters
    meta = log.metadata["rat_hil.run"]
    assert meta["robot"]["n_step"] == 5 and meta["contract"]["n_step"] == 5
    t = log.array("/cluster", "t")
    assert np.all(np.diff(t) > 0)  # one monotonic log clock over both episodes


def test_replay_renders_pngs_and_matches_own_policy(
    run_log: tuple[Path, Path, dict], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, policy, _ = run_log
    out = tmp_path / "plots"
    assert cli(["replay", str(path), "--out", str(out), "--policy", str(policy), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    names = sorted(Path(p).name for p in report["plots"])
    assert names == [
        "cluster_state.png",
        "imu.png",
        "policy.png",
        "servo_targets.png",
        "timing.png",
    ]
    for p in report["plots"]:
        data = Path(p).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    cmp = report["policy_comparison"]
    assert cmp["n"] == report["messages"]["/action"]
    assert cmp["max_abs"] < 1e-6 and not cmp["warnings"]


def test_replay_other_policy_differs_and_notes_contract(
    run_log: tuple[Path, Path, dict], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, _, _ = run_log
    other = tiny_onnx(tmp_path / "other.onnx", op="Relu", meta=contract(n_step=3).to_metadata())
    assert cli(["replay", str(path), "--no-plots", "--policy", str(other), "--json"]) == 0
    cmp = json.loads(capsys.readouterr().out)["policy_comparison"]
    assert cmp["max_abs"] > 0.1
    assert any("n_step" in w for w in cmp["warnings"])


_WRITER = textwrap.dedent("""
    import sys, numpy as np
    from rat_hil.deploy.telemetry import TelemetryWriter
    w = TelemetryWriter(sys.argv[1], metadata={"test": "kill"})
    k = 0
    while True:
        for j in range(5):
            w.write("/tick", {"cluster": k, "tick": j, "gyro": np.ones(3) * k}, t=k + j / 5)
        w.write("/action", {"cluster": k, "action": np.full(8, 0.1)}, t=k)
        w.write("/cluster", {"cluster": k, "n_air": 0}, t=k)  # flushes the cluster
        print(k, flush=True)
        k += 1
""")


def test_log_survives_kill_9(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-c", _WRITER, str(path)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    last = -1
    try:
        for line in proc.stdout:
            last = int(line)
            if last >= 40:
                break
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL and last >= 40
    log = read_log(path)
    assert not log.complete  # no summary: the writer never closed the file
    clusters = [m["cluster"] for m in log["/cluster"]]
    # Everything reported as flushed is there, in order; at most the cluster in progress and
    # the ones written after the last line we read are missing.
    assert clusters == list(range(len(clusters))) and len(clusters) >= last + 1
    assert log.count("/tick") >= 5 * (last + 1) and log.metadata["rat_hil.run"]["test"] == "kill"
    # recover() writes a complete, indexed file that the indexed MCAP reader accepts.
    fixed = tmp_path / "fixed.mcap"
    recover(path, fixed)
    again = read_log(fixed)
    assert again.complete and again.count("/cluster") == len(clusters)
    from mcap.reader import make_reader

    with open(fixed, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == sum(again.count(t) for t in again.messages)


def test_nan_is_logged_as_null_and_truncated_file_reads(tmp_path: Path) -> None:
    path = tmp_path / "nan.mcap"
    with TelemetryWriter(path) as w:
        w.write("/cluster", {"cluster": 1, "vel": np.array([np.nan, 1.0, np.inf])}, t=0.1)
        w.event("fault", "nan guard", t=0.1, value=float("nan"))
    log = read_log(path)
    assert log["/cluster"][0]["vel"] == [None, 1.0, None]
    assert np.isnan(log.array("/cluster", "vel")[0, 0])
    assert log.events("fault")[0]["data"] == {"value": None}
    # Cut the file in the middle of its summary: the data before it still reads.
    data = path.read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) - 40])
    cut = read_log(tmp_path / "cut.mcap")
    assert not cut.complete and cut.count("/cluster") == 1
