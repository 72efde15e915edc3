"""Every verb the README documents runs without hardware from the plain install (issue 25).

The plain install (`pip install -c constraints.txt .`) has none of the extras: each verb runs
here in a subprocess whose imports of the extras' packages fail as if they were not installed
(the same blocker as tests/test_cli_edges.py). A verb whose base path imported filterpy,
matplotlib, torch or python-can would end in a traceback here. .ci/fresh-install does the same
on a real plain install in a fresh venv (evaluate, run, sitl, deploy --log, replay).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from test_cli_edges import BLOCKED_IMPORT

REPO = Path(__file__).resolve().parents[1]
POLICIES = REPO / "rat_hil" / "policies"
DEPLOYABLE = (
    sorted((POLICIES / "deployable").glob("*.onnx"))
    + sorted((POLICIES / "randomized").glob("*.onnx"))
    + [POLICIES / "estimated/plane.onnx"]
)

#: the top-level packages of every extra in pyproject.toml (train, video, can, estimation,
#: sweep, test) and what they pull in: none of them is in the plain install
EXTRAS = (
    "torch,triton,stable_baselines3,filterpy,scipy,imageio,imageio_ffmpeg,can,cantools,"
    "ray,imufusion,pytest"
)


def plain_cmd(*args: str) -> list[str]:
    # test_cli_edges' program: argv[1] names the unimportable packages, the rest the CLI's
    return [sys.executable, "-c", BLOCKED_IMPORT, EXTRAS, *args]


def _env(tmp: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "MUJOCO_GL")}
    env["XDG_DATA_HOME"] = str(tmp / "data")  # pair's key stays in the test's folder
    return env


def plain(*args: str, tmp: Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        plain_cmd(*args), capture_output=True, text=True, timeout=timeout, env=_env(tmp)
    )


def ok(proc: subprocess.CompletedProcess[str]) -> subprocess.CompletedProcess[str]:
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-3000:])
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    return proc


@pytest.mark.parametrize("policy", DEPLOYABLE, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_evaluate_a_deployable_policy(policy: Path, tmp_path: Path) -> None:
    r = json.loads(
        ok(plain("evaluate", str(policy), "--episodes", "1", "--json", tmp=tmp_path)).stdout
    )
    assert r["n_episodes"] == 1


def test_run_a_deployable_policy_and_the_default(tmp_path: Path) -> None:
    policy = POLICIES / "randomized" / "logs.onnx"
    r = json.loads(
        ok(
            plain(
                "run",
                "--backend",
                "sim",
                "--policy",
                str(policy),
                "--json",
                "--viewer",
                "off",
                tmp=tmp_path,
            )
        ).stdout
    )
    assert r["terrain"] == "logs" and len(r["episodes"]) == 1
    ok(plain("run", "--backend", "sim", "--viewer", "off", tmp=tmp_path))


def test_export_an_onnx_file_to_c(tmp_path: Path) -> None:
    out = tmp_path / "c"
    ok(plain("export", str(POLICIES / "randomized" / "plane.onnx"), "--c", str(out), tmp=tmp_path))
    assert (out / "policy.c").is_file() and (out / "policy.h").is_file()


@pytest.fixture
def plain_sitl(tmp_path: Path) -> Iterator[Path]:
    link = tmp_path / "rat"
    proc = subprocess.Popen(
        plain_cmd("sitl", "--terrain", "plane", "--link", str(link)),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(tmp_path),
    )
    try:
        for _ in range(600):  # the twin and the firmware core load in ~1 s
            if link.exists() or proc.poll() is not None:
                break
            time.sleep(0.1)
        assert link.exists(), proc.stderr.read() if proc.poll() is not None else "no link"
        yield link
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def test_deploy_log_replay_pair_and_calibrate_against_the_sitl(
    plain_sitl: Path, tmp_path: Path
) -> None:
    policy = POLICIES / "randomized" / "plane.onnx"
    log = tmp_path / "deploy.mcap"
    deploy = ("deploy", str(policy), "--port", str(plain_sitl), "--json", "--quiet")
    r = json.loads(ok(plain(*deploy, "--clusters", "30", "--log", str(log), tmp=tmp_path)).stdout)
    assert r["exit_code"] == 0 and r["clusters"] == 30
    out = tmp_path / "plots"
    rep = json.loads(
        ok(
            plain(
                "replay",
                str(log),
                "--out",
                str(out),
                "--policy",
                str(policy),
                "--json",
                tmp=tmp_path,
            )
        ).stdout
    )
    assert len(rep["plots"]) >= 5 and all(Path(p).stat().st_size > 0 for p in rep["plots"])
    ok(plain("pair", "--port", str(plain_sitl), tmp=tmp_path))
    assert list((tmp_path / "data").rglob("signing.key"))
    r = json.loads(ok(plain(*deploy, "--clusters", "10", tmp=tmp_path)).stdout)
    assert r["exit_code"] == 0
    # calibrate asks a person at each pose: with no one at stdin it must stop cleanly, having
    # imported everything its steps need (a missing extra would be a traceback before that)
    cal = subprocess.run(
        plain_cmd(
            "calibrate", "--port", str(plain_sitl), "--robot-id", "00000000", "--only", "feet"
        ),
        capture_output=True,
        text=True,
        timeout=300,
        input="",
        env=_env(tmp_path),
    )
    assert "Traceback" not in cal.stderr and "No module named" not in cal.stderr, cal.stderr


def test_the_sitl_help_and_hitl_help_need_no_extra(tmp_path: Path) -> None:
    for verb in ("sitl", "hitl", "calibrate", "pair", "deploy", "replay", "export", "evaluate"):
        ok(plain(verb, "--help", tmp=tmp_path))


def test_verbs_that_need_an_extra_name_it_with_the_pins(tmp_path: Path) -> None:
    r = plain("train", "--steps", "64", "--out", str(tmp_path / "run"), tmp=tmp_path)
    assert r.returncode != 0 and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert "[train]" in r.stderr, r.stderr


def _python_without_cantools(tmp: Path) -> Path:
    """An interpreter wrapper whose `import cantools` fails, as in the plain install."""
    shadow = tmp / "shadow" / "cantools"
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text("raise ImportError('not in the plain install')\n")
    wrapper = tmp / "python-plain"
    wrapper.write_text(f'#!/bin/sh\nPYTHONPATH="{shadow.parent}" exec "{sys.executable}" "$@"\n')
    wrapper.chmod(0o755)
    return wrapper


@pytest.mark.skipif(shutil.which("cmake") is None, reason="needs cmake")
@pytest.mark.parametrize("dbc_matches", [True, False])
def test_firmware_builds_from_shipped_can_code_without_cantools(
    dbc_matches: bool, tmp_path: Path
) -> None:
    """The installed package carries the CAN code its build generated (protocol/can-generated
    with the DBC's hash), so `rat-hil hitl` builds its image without cantools; a DBC that no
    longer matches that code is refused rather than built against it."""
    src = tmp_path / "firmware"
    shutil.copytree(REPO / "firmware", src, ignore=shutil.ignore_patterns("build*"))
    shipped = src / "protocol" / "can-generated"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "cantools",
            "generate_c_source",
            "--database-name",
            "rat_hil_can",
            "--node",
            "FIRMWARE",
            "-o",
            str(shipped),
            str(src / "protocol" / "rat_hil.dbc"),
        ],
        check=True,
    )
    digest = hashlib.sha256((src / "protocol" / "rat_hil.dbc").read_bytes()).hexdigest()
    (shipped / "rat_hil.dbc.sha256").write_text((digest if dbc_matches else "0" * 64) + "\n")
    build = tmp_path / "build"
    configure = subprocess.run(
        [
            "cmake",
            "-S",
            str(src),
            "-B",
            str(build),
            "-DRATFW_BUILD_TESTS=OFF",
            f"-DPython3_EXECUTABLE={_python_without_cantools(tmp_path)}",
        ],
        capture_output=True,
        text=True,
    )
    if not dbc_matches:
        assert configure.returncode != 0
        assert "cantools is needed" in configure.stderr, configure.stderr
        return
    assert configure.returncode == 0, configure.stderr[-3000:]
    built = subprocess.run(
        ["cmake", "--build", str(build), "--target", "ratfw_can_gen"],
        capture_output=True,
        text=True,
    )
    assert built.returncode == 0, built.stdout[-3000:] + built.stderr[-3000:]
    generated = (build / "can" / "rat_hil_can.c").read_bytes()
    assert generated == (shipped / "rat_hil_can.c").read_bytes()


def test_a_build_dir_of_another_source_tree_is_forgotten(tmp_path: Path) -> None:
    from rat_hil.native.build import FIRMWARE_DIR, forget_other_source

    ours, theirs = tmp_path / "ours", tmp_path / "theirs"
    for d, home in ((ours, FIRMWARE_DIR), (theirs, tmp_path / "old-venv" / "firmware")):
        d.mkdir()
        (d / "CMakeCache.txt").write_text(f"CMAKE_HOME_DIRECTORY:INTERNAL={home}\n")
    forget_other_source(ours)
    forget_other_source(theirs)
    assert (ours / "CMakeCache.txt").is_file() and not theirs.exists()
