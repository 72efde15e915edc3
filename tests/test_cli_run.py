"""`rat-hil run --backend sim` end to end, as a user runs it (a subprocess)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import pytest


def rat_hil(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rat_hil.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={k: v for k, v in os.environ.items() if k != "DISPLAY"},
    )


def test_run_sim_one_episode_json_moves_forward() -> None:
    proc = rat_hil("run", "--backend", "sim", "--episodes", "1", "--json")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert report["policy"]
    (episode,) = report["episodes"]
    for key in ("forward_distance_m", "mean_forward_velocity_cm_s", "success", "termination"):
        assert key in episode
    assert episode["forward_distance_m"] > 0


def test_run_human_summary() -> None:
    proc = rat_hil("run", "--backend", "sim", "--gait", "--terrain", "uphill", "--json")
    assert proc.returncode == 0, proc.stderr
    (want,) = json.loads(proc.stdout)["episodes"]
    proc = rat_hil("run", "--backend", "sim", "--gait", "--terrain", "uphill")
    assert proc.returncode == 0, proc.stderr
    assert "velocity cm/s" in proc.stdout
    # the table's one row says what the JSON says (same seed, same episode)
    (row,) = [line for line in proc.stdout.splitlines() if re.match(r"\W*1\W+0\W", line)]
    cells = [c for c in re.split(r"[\s│|]+", row) if c]
    assert cells[2:] == [
        f"{want['forward_distance_m']:.3f}",
        f"{want['mean_forward_velocity_cm_s']:.2f}",
        f"{want['episode_reward']:.1f}",
        want["termination"],
        "yes" if want["success"] else "no",
    ]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--policy", "/nonexistent/policy.onnx"], "policy file not found"),
        (["--episodes", "0"], "--episodes"),
        (["--policy", __file__], "not a loadable ONNX model"),
    ],
)
def test_run_bad_input_gives_clear_error(args: list[str], message: str) -> None:
    proc = rat_hil("run", "--backend", "sim", *args)
    assert proc.returncode == 2
    assert message in proc.stderr


def test_run_renders_a_video_headless(tmp_path) -> None:
    out = tmp_path / "rollout.gif"
    proc = rat_hil(
        "run", "--backend", "sim", "--gait", "--episode-ticks", "60", "--video", str(out)
    )
    assert proc.returncode == 0, proc.stderr
    assert f"wrote {out} (12 frames" in proc.stderr  # says where the video went
    import imageio.v2 as imageio

    frames = imageio.mimread(out)
    assert len(frames) == 60 // 5
    # A rendered scene, not a blank image: the frame has structure.
    assert frames[0].std() > 5.0
