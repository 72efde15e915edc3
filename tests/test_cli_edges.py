"""The rough edges a newcomer hits (issue 8, item 5), each run as a user runs it: a subprocess
of `rat-hil`, its exit code and what it prints. Usage errors exit 2 with a message that says
what to do, never with a traceback."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import pytest

REPO = Path(__file__).resolve().parents[1]
POLICIES = REPO / "rat_hil" / "policies"
SCENES = ("plane", "planks", "uphill", "logs", "stairs")

#: `python -c` program that runs the CLI with some top-level packages made unimportable, as
#: if they were not installed: argv[1] is a comma-separated list, the rest the CLI arguments.
BLOCKED_IMPORT = """
import sys

class Block:
    def __init__(self, names):
        self.names = names

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in self.names:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None

sys.meta_path.insert(0, Block(set(sys.argv[1].split(","))))
from rat_hil.cli.main import main
sys.exit(main(sys.argv[2:]))
"""


def rat_hil(
    *args: str, blocked: str = "", columns: int | None = None, timeout: float = 300
) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    if columns is not None:
        env["COLUMNS"] = str(columns)
    if blocked:
        cmd = [sys.executable, "-c", BLOCKED_IMPORT, blocked, *args]
    else:
        cmd = [sys.executable, "-m", "rat_hil.cli.main", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


def assert_usage_error(proc: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-3000:])
    assert "Traceback" not in proc.stderr, proc.stderr
    text = " ".join(proc.stderr.split())  # rich wraps long messages at the terminal width
    for needle in needles:
        assert needle in text, (needle, proc.stderr)


@pytest.fixture(scope="module")
def bad_onnx(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("bad_onnx")
    truncated = d / "truncated.onnx"
    truncated.write_bytes((POLICIES / "plane.onnx").read_bytes()[:300])
    garbage = d / "garbage.onnx"
    garbage.write_text("this is not a model\n" * 20)
    return {"truncated": truncated, "garbage": garbage}


# ---- corrupt ONNX, train without torch, sitl --link / --tick-hz ------------------------------
@pytest.mark.parametrize("kind", ["truncated", "garbage"])
@pytest.mark.parametrize("verb", ["run", "evaluate", "export", "deploy"])
def test_corrupt_onnx_is_the_same_usage_error_in_every_verb(
    verb: str, kind: str, bad_onnx: dict[str, Path], tmp_path: Path
) -> None:
    path = str(bad_onnx[kind])
    argv = {
        "run": ["run", "--policy", path, "--episode-ticks", "10"],
        "evaluate": ["evaluate", path, "--episodes", "1"],
        "export": ["export", path, "-o", str(tmp_path / "out.onnx")],
        "deploy": ["deploy", path, "--port", str(tmp_path / "no_port"), "--dry-run"],
    }[verb]
    proc = rat_hil(*argv)
    assert_usage_error(proc, f"{path}: not a loadable ONNX model")
    assert not (tmp_path / "out.onnx").exists()


def test_train_without_torch_names_the_train_extra(tmp_path: Path) -> None:
    proc = rat_hil("train", "--steps", "64", "--out", str(tmp_path / "run"), blocked="torch")
    assert_usage_error(proc, "needs torch", "pip install -c constraints.txt", "'.[train]'")
    assert not (tmp_path / "run").exists()
    # exporting a checkpoint needs torch as well, and says so the same way
    ckpt = tmp_path / "checkpoint.pt"
    ckpt.write_bytes(b"\0" * 16)
    proc = rat_hil("export", str(ckpt), "-o", str(tmp_path / "p.onnx"), blocked="torch")
    assert_usage_error(proc, "needs torch", "pip install -c constraints.txt", "'.[train]'")


def test_sitl_link_onto_a_regular_file_is_refused(tmp_path: Path) -> None:
    precious = tmp_path / "notes.txt"
    precious.write_text("keep me\n")
    proc = rat_hil("sitl", "--link", str(precious), timeout=60)
    assert_usage_error(proc, f"--link {precious}", "not a symlink", "not replacing")
    assert precious.read_text() == "keep me\n" and not precious.is_symlink()
    proc = rat_hil("sitl", "--link", str(tmp_path / "no_such_dir" / "rat"), timeout=60)
    assert_usage_error(proc, "does not exist")


def test_tick_rates_that_are_not_whole_physics_steps_are_explained(tmp_path: Path) -> None:
    # the twin steps its physics at 480 Hz: 480/50 = 9.6 steps per tick
    proc = rat_hil("sitl", "--tick-hz", "50", timeout=60)
    assert_usage_error(proc, "--tick-hz 50", "whole number", "48 Hz (10 steps)")
    proc = rat_hil("train", "--tick-hz", "50", "--steps", "64", "--out", str(tmp_path / "r"))
    assert_usage_error(proc, "--tick-hz 50", "whole number")


# ---- --video ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("video", "blocked", "needle"),
    [
        ("out.avi", "", "must end in .gif or .mp4"),
        ("out.gif", "imageio", "[video] extra: pip install -c constraints.txt"),
        ("out.mp4", "imageio_ffmpeg", "[video] extra: pip install -c constraints.txt"),
        ("missing/out.gif", "", "does not exist"),
    ],
)
def test_video_target_is_checked_before_anything_runs(
    video: str, blocked: str, needle: str, tmp_path: Path
) -> None:
    out = tmp_path / video
    proc = rat_hil("run", "--gait", "--episode-ticks", "60", "--video", str(out), blocked=blocked)
    assert_usage_error(proc, needle)
    assert "clusters" not in proc.stderr  # no progress bar: nothing was simulated
    assert not out.exists()


def test_readme_names_the_video_extra() -> None:
    assert "pip install -c constraints.txt '.[video]'" in (REPO / "README.md").read_text()


# ---- the scene of a policy --------------------------------------------------------------------
def _meta(path: Path) -> dict[str, str]:
    return {p.key: p.value for p in onnx.load(str(path)).metadata_props}


@pytest.mark.parametrize("scene", SCENES)
def test_shipped_policies_name_their_training_scene(scene: str) -> None:
    from rat_hil.policy.runtime import OnnxPolicy

    meta = _meta(POLICIES / f"{scene}.onnx")
    assert json.loads(meta["rat_hil.contract"])["terrain"] == scene  # stored, not derived
    assert meta["terrain"] == scene
    assert OnnxPolicy(POLICIES / f"{scene}.onnx").contract.terrain == scene


def test_fill_terrain_changes_the_contract_only(tmp_path: Path) -> None:
    from export.fill_terrain import fill_terrain
    from rat_hil.core.contract import CONTRACT_KEY
    from rat_hil.policy.runtime import OnnxPolicy

    # a file as exported before the contract had the field: terrain only in train_config
    path = tmp_path / "old.onnx"
    model = onnx.load(str(POLICIES / "uphill.onnx"))
    for entry in list(model.metadata_props):
        if entry.key == CONTRACT_KEY:
            contract = json.loads(entry.value)
            del contract["terrain"]
            entry.value = json.dumps(contract, sort_keys=True)
        elif entry.key == "terrain":
            model.metadata_props.remove(entry)
    onnx.save(model, str(path))
    before = onnx.load(str(path))
    assert "terrain" not in json.loads(_meta(path)[CONTRACT_KEY])

    assert fill_terrain(path) == ("uphill", True)
    after = onnx.load(str(path))
    assert after.graph.SerializeToString() == before.graph.SerializeToString()  # weights
    assert after.producer_name == before.producer_name
    new_meta = {p.key: p.value for p in after.metadata_props}
    old_meta = {p.key: p.value for p in before.metadata_props}
    assert set(new_meta) - set(old_meta) == {"terrain"}
    assert {k: v for k, v in new_meta.items() if k not in ("terrain", CONTRACT_KEY)} == {
        k: v for k, v in old_meta.items() if k != CONTRACT_KEY
    }
    new_contract = json.loads(new_meta[CONTRACT_KEY])
    assert new_contract.pop("terrain") == "uphill"
    assert new_contract == json.loads(old_meta[CONTRACT_KEY])
    states = np.random.default_rng(0).normal(size=(8, 23)).astype(np.float32)
    a = OnnxPolicy(POLICIES / "uphill.onnx")
    b = OnnxPolicy(path)
    for s in states:
        np.testing.assert_array_equal(a.act(s), b.act(s))
    assert fill_terrain(path) == ("uphill", False)  # idempotent: the file is not rewritten


def test_exporter_records_the_training_scene(tmp_path: Path) -> None:
    from rat_hil.training.export import export_checkpoint
    from rat_hil.training.stand_in import random_checkpoint

    ckpt = random_checkpoint(tmp_path / "ckpt.pt", seed=2, terrain="stairs")
    contract = export_checkpoint(ckpt, tmp_path / "p.onnx")
    assert contract.terrain == "stairs"
    assert json.loads(_meta(tmp_path / "p.onnx")["rat_hil.contract"])["terrain"] == "stairs"


def test_run_defaults_to_the_policys_scene() -> None:
    proc = rat_hil(
        "run", "--policy", str(POLICIES / "logs.onnx"), "--episode-ticks", "10", "--json"
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["terrain"] == "logs"
    proc = rat_hil(
        "run",
        "--policy",
        str(POLICIES / "logs.onnx"),
        "--terrain",
        "plane",
        "--episode-ticks",
        "10",
        "--json",
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["terrain"] == "plane"  # an explicit --terrain wins


def test_evaluate_defaults_to_the_policys_scene(tmp_path: Path) -> None:
    # uphill's policy on its own scene; its episodes end at the course end (~2-4 s of sim)
    proc = rat_hil("evaluate", str(POLICIES / "uphill.onnx"), "--episodes", "1", "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["terrain"] == "uphill"


def test_deploy_warns_when_the_sitl_runs_another_scene() -> None:
    from rat_hil.sim.sitl import SitlProcess

    with SitlProcess("plane") as sitl:
        other, same = (
            rat_hil(
                "deploy",
                str(POLICIES / f"{scene}.onnx"),
                "--port",
                sitl.path,
                "--dry-run",
                "--json",
                "--quiet",
                timeout=120,
            )
            for scene in ("logs", "plane")
        )
    for proc in (other, same):
        assert proc.returncode == 0, proc.stderr
    report = json.loads(other.stdout)
    assert report["robot"]["scene"] == "plane"  # the SITL reported its scene
    warned = [w for w in report["warnings"] if "trained on logs, the SITL runs plane" in w]
    assert warned, report["warnings"]
    assert "trained on logs" in other.stderr  # warnings reach the user even with --quiet
    same_report = json.loads(same.stdout)
    assert same_report["robot"]["scene"] == "plane"
    assert not [w for w in same_report["warnings"] if "trained on" in w]


def test_link_robot_learns_the_sitl_scene_and_a_robot_reports_none() -> None:
    from rat_hil.robot.link import LinkRobot
    from rat_hil.sim.sitl import SitlProcess

    with SitlProcess("stairs") as sitl:
        robot = LinkRobot(sitl.path).connect()
        try:
            assert robot.info.scene == "stairs"
            assert not [t for t in robot.texts if t.startswith("sitl scene")]  # not a fw text
        finally:
            robot.close()


# ---- export never silently overwrites a contract ---------------------------------------------
def test_export_refuses_to_overwrite_without_force(tmp_path: Path) -> None:
    src = tmp_path / "src.onnx"
    shutil.copy(POLICIES / "plane.onnx", src)
    assert json.loads(_meta(src)["rat_hil.contract"])["evaluation"]  # the shipped evaluation
    existing = tmp_path / "existing.onnx"
    shutil.copy(POLICIES / "logs.onnx", existing)
    before = existing.read_bytes()

    proc = rat_hil("export", str(src), "-o", str(existing), "--no-check")
    assert_usage_error(proc, "exists", "--force")
    assert existing.read_bytes() == before

    proc = rat_hil("export", str(src), "-o", str(existing), "--no-check", "--force")
    assert proc.returncode == 0, proc.stderr
    assert "evaluation dropped" in proc.stdout
    contract = json.loads(_meta(existing)["rat_hil.contract"])
    assert contract["evaluation"] is None and "evaluation" not in _meta(existing)
    assert contract["terrain"] == "plane"

    evaluation = tmp_path / "evaluation.json"
    evaluation.write_text(json.dumps({"success_rate": 1.0, "n_episodes": 3}))
    proc = rat_hil(
        "export",
        str(src),
        "-o",
        str(existing),
        "--no-check",
        "--force",
        "--evaluation",
        str(evaluation),
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(_meta(existing)["rat_hil.contract"])["evaluation"]["n_episodes"] == 3

    fresh = tmp_path / "fresh.onnx"  # a new file keeps the source's evaluation
    proc = rat_hil("export", str(src), "-o", str(fresh), "--no-check")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(_meta(fresh)["rat_hil.contract"])["evaluation"]


# ---- deploy on the link of a killed SITL ------------------------------------------------------
def test_deploy_on_a_dead_sitl_link_says_so(tmp_path: Path) -> None:
    from rat_hil.sim.sitl import SitlProcess

    link = tmp_path / "rat"
    for _ in range(5):
        sitl = SitlProcess("plane", link=str(link))
        sitl.start()
        try:
            assert link.is_symlink() and link.exists()
        finally:
            sitl.signal(signal.SIGKILL)  # no cleanup: the symlink stays, its pty is gone
            sitl.stop()
        assert link.is_symlink()
        if not link.exists():
            break
        # another process (tests run in parallel) got the same /dev/pts number at once
    else:
        pytest.skip("the killed SITL's pty number was reused every time")
    proc = rat_hil("deploy", "--gait", "--port", str(link), "--json", "--quiet", timeout=120)
    assert_usage_error(proc, "dead SITL link", f"rat-hil sitl --link {link}")
    assert json.loads(proc.stdout)["termination"] == "dead link"


# ---- help, summaries, progress bars -----------------------------------------------------------
def test_every_option_of_every_verb_has_help_and_shows_its_default() -> None:
    import argparse

    from rat_hil.cli.main import build_parser

    parser = build_parser()
    (verbs,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    assert set(verbs.choices) == {
        "run",
        "train",
        "evaluate",
        "export",
        "replay",
        "sitl",
        "hitl",
        "deploy",
        "pair",
        "sweep",
        "calibrate",
        "identify",
        "doctor",
    }
    for verb, sub in verbs.choices.items():
        formatter = sub._get_formatter()
        for action in sub._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            name = action.option_strings[-1] if action.option_strings else action.dest
            text = formatter._expand_help(action) if action.help else ""
            assert text.strip(), f"rat-hil {verb} {name}: no help text"
            has_default = action.default is not None and action.default is not False
            if action.option_strings and has_default:
                assert "default" in text, f"rat-hil {verb} {name}: help hides its default"
                shown = {str(action.default)}
                if isinstance(action.default, float):
                    shown.add(f"{action.default:g}")  # "(default: 60)" for 60.0
                if action.default == []:
                    shown.add("default: none")  # a repeatable option given no times
                assert any(v in text for v in shown) or "default " in text, (verb, name, text)


def _bar_line(stderr: str, needle: str) -> str:
    lines = [line for line in stderr.splitlines() if needle in line]
    assert lines, stderr
    return lines[-1]


def test_run_bar_counts_the_real_clusters_and_fits_80_columns() -> None:
    # the shipped plane policy reaches the course end after ~40 of 400 clusters
    args = ("run", "--episodes", "2", "--viewer", "off")
    report = json.loads(rat_hil(*args, "--json").stdout)
    real = sum(e["clusters"] for e in report["episodes"])
    assert real < 2 * 400, "the episodes were meant to end early (course end)"
    proc = rat_hil(*args, columns=80)
    assert proc.returncode == 0, proc.stderr
    assert all(len(line) <= 80 for line in proc.stderr.splitlines()), proc.stderr
    bar = _bar_line(proc.stderr, " clusters ")
    assert f" {real}/{real} clusters " in bar, bar  # done and total: the real length
    assert "ep 2/2" in bar and re.search(r"\d:\d\d:\d\d", bar), bar  # all on one line


def test_evaluate_table_and_bar_are_readable_at_80_columns() -> None:
    proc = rat_hil("evaluate", str(POLICIES / "plane.onnx"), "--episodes", "2", columns=80)
    assert proc.returncode == 0, proc.stderr
    bar = _bar_line(proc.stderr, "evaluate plane")
    assert " 2/2 " in bar and "success 2/2" in bar and re.search(r"\d:\d\d:\d\d", bar), bar
    assert all(len(line) <= 80 for line in proc.stdout.splitlines() + proc.stderr.splitlines())
    assert "course_end 2" in proc.stdout, proc.stdout  # not a JSON dump
    assert "{" not in proc.stdout


def test_train_summary_table_json_and_bar(tmp_path: Path, monkeypatch, capsys) -> None:
    from rat_hil.cli.main import main

    tiny = [
        "train",
        "--steps",
        "256",
        "--buffer",
        "256",
        "--epochs",
        "1",
        "--minibatch",
        "256",
        "--envs",
        "1",
        "--episode-ticks",
        "100",
    ]
    monkeypatch.setenv("COLUMNS", "80")
    assert main([*tiny, "--out", str(tmp_path / "a")]) == 0
    out, err = capsys.readouterr()
    assert "rat-hil train" in out and "run directory" in out and "clusters" in out, out
    assert "256" in out and "{'" not in out  # a table, not a dict dump
    bar = _bar_line(err, "train plane")
    assert "256/256" in bar and "cm/s" in bar and len(bar) <= 80, bar
    assert main([*tiny, "--out", str(tmp_path / "b"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["clusters"] == 256 and summary["terrain"] == "plane"


# ---- repository hygiene ----------------------------------------------------------------------
def test_readme_points_only_at_files_in_the_repository() -> None:
    text = (REPO / "README.md").read_text()
    assert not re.search(r"(^|[\s(`])\.\./", text), "README points outside the repository"
    assert "/work/" not in text and "/home/" not in text


#: distribution -> import name, where they differ
_IMPORT_NAMES = {"pyserial": "serial", "python-can": "can"}


def _dist_name(requirement: str) -> str:
    return re.split(r"[<>=!~\[; ]", requirement, maxsplit=1)[0].strip()


def test_every_runtime_dependency_is_imported_and_the_rest_are_extras() -> None:
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    runtime = [_dist_name(r) for r in project["dependencies"]]
    sources = "\n".join(
        p.read_text()
        for pkg in ("rat_hil", "mujoco_twin", "export", "calibration")
        for p in (REPO / pkg).rglob("*.py")
        if "generated" not in p.parts
    )
    for dist in runtime:
        module = _IMPORT_NAMES.get(dist, dist.replace("-", "_"))
        pattern = rf"^\s*(import|from) {re.escape(module)}(\.|\s|$)"
        assert re.search(pattern, sources, re.M), f"{dist} is a runtime dependency, never imported"
    extras = {
        name: [_dist_name(r) for r in reqs]
        for name, reqs in project["optional-dependencies"].items()
    }
    assert "python-can" not in runtime and "filterpy" not in runtime
    assert {"python-can", "cantools"} <= set(extras["can"])
    assert "filterpy" in extras["estimation"]
    test_extra = " ".join(project["optional-dependencies"]["test"])
    assert "can" in test_extra and "estimation" in test_extra
