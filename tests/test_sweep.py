"""`rat-hil sweep`: config validation, intervals, SB3 resume/export, a tiny sweep on Ray."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest

from rat_hil.cli.main import main as cli
from rat_hil.sweep.config import SweepConfigError, parse
from rat_hil.sweep.report import mean_ci, wilson_interval

TINY = """
[sweep]
scenes = ["plane"]
seeds = [0]
methods = ["ours", "sb3_a2c"]
eval_episodes = 2
episode_ticks = 300

[budget]
default = 2560    # ours: 512 clusters = 2 updates of 256
sb3_a2c = 2560    # 2 curve rows of 1280 ticks (the simulated time of one update)

[trainer]
buffer_size = 256
epochs = 2
minibatch = 128
"""


def test_config_expands_the_grid_and_budgets() -> None:
    cfg = parse(
        {
            "sweep": {
                "scenes": ["plane", "logs"],
                "seeds": [0, 1, 2],
                "methods": ["ours", "last", "sb3_sac"],
            },
            "budget": {"default": 400_000, "sb3_sac": 50_000},
        }
    )
    trials = cfg.trials()
    assert len(trials) == 2 * 3 * 3
    assert len({t.trial_id for t in trials}) == len(trials)
    ours = next(t for t in trials if t.method == "ours")
    sac = next(t for t in trials if t.method == "sb3_sac")
    assert (ours.ticks, ours.clusters) == (400_000, 80_000)  # equal simulated time, N_step 5
    assert (sac.ticks, sac.clusters) == (50_000, 50_000)


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"sweep": {"methods": ["ours", "dqn"]}, "budget": {"default": 10}}, "unknown method"),
        ({"sweep": {"scenes": ["moon"]}, "budget": {"default": 10}}, "unknown scene"),
        ({"sweep": {}}, "needs default"),
        ({"sweep": {}, "budget": {"default": 10, "sb3_sac": -1}}, "positive integer"),
        ({"sweep": {"randomisation": ["heavy"]}, "budget": {"default": 10}}, "randomisation"),
        ({"sweep": {}, "budget": {"default": 10}, "trainer": {"seed": 3}}, "not TrainConfig"),
        ({"sweep": {}, "budget": {"default": 10}, "trainer": {"buffer_size": 3}}, "multiple"),
        ({"sweep": {"seeds": [0, 0]}, "budget": {"default": 10}}, "duplicate"),
    ],
)
def test_bad_configs_are_refused_with_a_reason(data: dict, match: str) -> None:
    with pytest.raises(SweepConfigError, match=match):
        parse(data)


def test_intervals() -> None:
    # Reference values of the 95 % Wilson interval (e.g. Newcombe 1998, table I).
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = wilson_interval(5, 10)
    assert (lo, hi) == (pytest.approx(0.2366, abs=1e-4), pytest.approx(0.7634, abs=1e-4))
    m, h = mean_ci([1.0, 2.0, 3.0])  # t(0.975, 2) = 4.303, sd 1, n 3
    assert m == 2.0 and h == pytest.approx(4.3027 / math.sqrt(3), abs=1e-3)
    assert math.isnan(mean_ci([1.0])[1])


@pytest.mark.parametrize("method", ["a2c", pytest.param("sac", marks=pytest.mark.extended)])
def test_sb3_resumes_from_its_checkpoint_and_exports_its_deterministic_action(
    tmp_path: Path, method: str
) -> None:
    from rat_hil.training.sb3 import export_sb3_onnx, train_sb3

    first = train_sb3(
        method, tmp_path, ticks=300, checkpoint_ticks=150, window_s=2.0, episode_ticks=200
    )
    assert first["ticks"] == 300 and (tmp_path / "model.zip").is_file()
    rows = len(first["rows"])
    again = train_sb3(
        method, tmp_path, ticks=450, checkpoint_ticks=150, window_s=2.0, episode_ticks=200
    )
    assert again["ticks"] == 450  # continued from 300, not from 0
    assert len(again["rows"]) > rows  # the curve goes on where it stopped
    assert [r["ticks"] for r in again["rows"][:rows]] == [r["ticks"] for r in first["rows"]]
    with pytest.raises(ValueError, match="other settings"):
        train_sb3(method, tmp_path, ticks=600, seed=7, episode_ticks=200)
    path = export_sb3_onnx(again["model"], tmp_path / "p.onnx", seed=0, command="test")
    states = np.random.default_rng(0).normal(size=(16, 23)).astype(np.float32)
    onnx_act = ort.InferenceSession(str(path)).run(None, {"state": states})[0]
    sb3_act, _ = again["model"].predict(states, deterministic=True)
    np.testing.assert_allclose(onnx_act, np.clip(sb3_act, -1, 1), atol=1e-5)


@pytest.mark.extended  # Ray's start-up is most of its 36-85 s
def test_tiny_sweep_on_ray_isolates_failures_resumes_and_reports(tmp_path: Path) -> None:
    pytest.importorskip("ray", reason="ray is not installed: the [sweep] extra")
    config = tmp_path / "tiny.toml"
    config.write_text(TINY)
    out = tmp_path / "sweep"
    ours, a2c = out / "plane_ours_s0", out / "plane_sb3_a2c_s0"
    # A corrupt checkpoint makes the "ours" trial fail; the SB3 trial must still finish.
    ours.mkdir(parents=True)
    (ours / "checkpoint.pt").write_bytes(b"not a checkpoint")
    args = ["sweep", str(config), "--out", str(out), "--cpus", "2"]
    assert cli(args) == 1
    assert (ours / "error.txt").is_file() and not (ours / "result.json").exists()
    for name in ("curve.csv", "model.zip", "policy.onnx", "evaluation.json", "result.json"):
        assert (a2c / name).is_file(), name
    assert cli(args) == 2  # the directory holds a sweep: continuing it needs --resume
    finished = (a2c / "result.json").stat().st_mtime_ns
    (ours / "checkpoint.pt").unlink()
    assert cli([*args, "--resume"]) == 0
    assert (a2c / "result.json").stat().st_mtime_ns == finished  # skipped, not re-run
    for name in ("curve.csv", "checkpoint.pt", "policy.onnx", "evaluation.json", "result.json"):
        assert (ours / name).is_file(), name
    assert not (ours / "error.txt").exists()
    result = json.loads((ours / "result.json").read_text())
    assert result["trained_clusters"] == 512 and len(result["curve"]) == 2
    assert result["evaluation"]["n_episodes"] == 2
    assert cli([*args, "--resume"]) == 0  # all finished: nothing to do

    assert cli(["sweep", "report", str(out), "--json"]) == 0
    record = json.loads((out / "report.json").read_text())
    assert [g["method"] for g in record["groups"]] == ["ours", "sb3_a2c"]
    for g in record["groups"]:
        assert g["eval_episodes"] == 2 and 0 <= g["success_ci"][0] <= g["success_ci"][1] <= 1
        assert len(g["curves"]["velocity"]["sim_time_s"]) == 2
        assert g["curves"]["velocity"]["sim_time_s"][-1] == pytest.approx(2560 / 60)
    assert (out / "report.png").stat().st_size > 10_000 and (out / "report.md").is_file()


def test_without_ray_the_sweep_says_how_to_install_it_and_nothing_else_needs_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import subprocess
    import sys

    config = tmp_path / "tiny.toml"
    config.write_text(TINY)
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    assert cli(["sweep", str(config), "--out", str(tmp_path / "s")]) == 2
    err = " ".join(capsys.readouterr().err.split())  # rich wraps the message
    assert "pip install -c constraints.txt" in err and "'.[sweep]'" in err
    code = (
        "import sys; from rat_hil.cli.main import build_parser; build_parser(); "
        "import rat_hil.sweep.report, rat_hil.sweep.trial; print('ray' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
