"""A robot's fitted twin profile reaches train, evaluate, run and sitl (`--twin ROBOT_ID|FILE`),
the policy's contract records it, and a policy run on another profile warns (issue 30)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mujoco_twin import mystery
from rat_hil.sim import profile as tp
from rat_hil.sim.profile_space import values_of

ROBOT = "0000002a"


def _err(capsys: pytest.CaptureFixture[str]) -> str:
    return " ".join(capsys.readouterr().err.split())  # rich wraps its lines


@pytest.fixture
def fitted(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> tp.TwinProfile:
    """A profile as `rat-hil identify` leaves it, in a data dir of the test's own."""
    monkeypatch.setenv("RAT_HIL_DATA_DIR", str(tmp_path / "data"))
    prof = tp.TwinProfile(ROBOT, values_of(mystery.draw(5)), uncertainty={"kp": 0.5})
    tp.save_for_robot(prof)
    return prof


def tiny_train(out: Path, steps: int, *extra: str) -> list[str]:
    """`rat-hil train` on the fitted twin into out: one update (steps = buffer = minibatch,
    one epoch) of short episodes."""
    n = str(steps)
    sizes = ["--steps", n, "--buffer", n, "--minibatch", n, "--epochs", "1"]
    return ["train", "--out", str(out), *sizes, "--episode-ticks", "50", "--twin", ROBOT, *extra]


def test_twin_reaches_train_the_contract_evaluate_run_and_warns(
    fitted: tp.TwinProfile, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("torch")
    import onnx

    from rat_hil.cli.main import main
    from rat_hil.sim.evaluation import policy_env_kwargs

    out = tmp_path / "run"
    assert main(tiny_train(out, 128)) == 0
    policy = out / "policy.onnx"
    meta = {m.key: m.value for m in onnx.load(str(policy)).metadata_props}
    assert meta["twin_profile"] == fitted.name  # the contract names the profile it was trained on
    assert json.loads(meta["train_config"])["profile"] == fitted.name
    # evaluate and run simulate the recorded profile unless asked otherwise
    assert policy_env_kwargs(policy)["twin_params"] == fitted.twin_params()
    capsys.readouterr()
    run = [
        "run",
        "--backend",
        "sim",
        "--policy",
        str(policy),
        "--episode-ticks",
        "30",
        "--viewer",
        "off",
        "--json",
    ]
    assert main(run) == 0
    assert "was trained on" not in _err(capsys)
    assert main([*run, "--profile", "legacy"]) == 0  # another profile: a warning
    assert f"trained on the {fitted.name} twin" in _err(capsys)
    # a shipped policy (legacy) on the robot's twin, the profile given as a file: a warning
    shipped = Path(__file__).resolve().parents[1] / "rat_hil/policies/estimated/plane.onnx"
    file = fitted.write(tmp_path / "copy" / "twin_profile.toml")
    assert (
        main(
            [
                "run",
                "--backend",
                "sim",
                "--policy",
                str(shipped),
                "--episode-ticks",
                "30",
                "--viewer",
                "off",
                "--json",
                "--twin",
                str(file),
            ]
        )
        == 0
    )
    assert f"simulating the {fitted.name} one" in _err(capsys)
    assert main([*run, "--twin", ROBOT, "--profile", "legacy"]) == 2  # not both
    assert "not both" in _err(capsys)
    assert main(["run", "--backend", "link", "--port", "/nonexistent", "--twin", ROBOT]) == 2
    assert "--twin needs --backend sim" in _err(capsys)


def test_twin_reaches_evaluate(
    fitted: tp.TwinProfile, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from rat_hil.cli.main import main
    from rat_hil.sim import evaluation

    seen: dict[str, object] = {}
    real = evaluation.evaluate

    def spy(*args: object, **kwargs: object) -> object:
        seen.update(kwargs.get("env_kwargs") or {})  # type: ignore[arg-type]
        return real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(evaluation, "evaluate", spy)
    shipped = Path(__file__).resolve().parents[1] / "rat_hil/policies/estimated/plane.onnx"
    assert main(["evaluate", str(shipped), "--episodes", "1", "--twin", ROBOT, "--json"]) == 0
    assert seen["twin_params"] == fitted.twin_params()
    assert f"simulating the {fitted.name} one" in _err(capsys)
    assert main(["evaluate", str(shipped), "--episodes", "1", "--twin", "0000002b"]) == 2
    assert "no twin profile of robot 0000002b" in _err(capsys)


def test_twin_reaches_the_sitl(fitted: tp.TwinProfile, capsys: pytest.CaptureFixture[str]) -> None:
    from rat_hil.cli.main import main
    from rat_hil.sim.sitl import Sitl, SitlOptions

    sitl = Sitl(SitlOptions(twin_params=tp.resolve(ROBOT).twin_params()))
    try:
        assert sitl.twin.params == fitted.twin_params()
        assert sitl.twin.latency_ticks == fitted.twin_params().servo.latency_ticks
    finally:
        sitl.close()
    assert main(["sitl", "--twin", "0000002b"]) == 2
    assert "no twin profile of robot 0000002b" in _err(capsys)


def test_randomize_centres_its_ranges_on_the_twin(fitted: tp.TwinProfile, tmp_path: Path) -> None:
    pytest.importorskip("torch")
    import onnx

    from rat_hil.cli.main import main
    from rat_hil.sim.randomization import DEFAULT_RANGES, Randomization, nominal_mass_kg

    out = tmp_path / "run"
    assert main(tiny_train(out, 64, "--randomize", str(DEFAULT_RANGES))) == 0
    meta = {m.key: m.value for m in onnx.load(str(out / "policy.onnx")).metadata_props}
    assert meta["twin_profile"] == fitted.name
    rand = Randomization.from_dict(json.loads(meta["randomization"]))
    v = fitted.values
    lo, hi = rand.ranges["servo"]["kp"]
    assert lo < v["kp"] < hi and hi - lo >= 4 * 0.5 - 1e-9  # +-2 sigma of its 0.5 at least
    lo, hi = rand.ranges["body"]["total_mass_kg"]
    assert lo < v["mass_scale"] * nominal_mass_kg() < hi
    assert rand.ranges["servo"]["latency_ticks"] == (v["latency_ticks"],) * 2
    mine = ("legacy", "realistic")[int(v["legs"])]  # drawn, the profile's first
    assert rand.legs == (mine, *({"legacy", "realistic"} - {mine}))
    assert rand.ranges["imu"] == Randomization.from_toml().ranges["imu"]  # the file's
