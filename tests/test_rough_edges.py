"""The smaller edges of issue 25 (item 5), each run as a user meets it: a `rat-hil` subprocess,
its exit code and what it prints, or the file it writes.

- a stopping SITL removes its --link only while the link is still its own;
- `pair` and `deploy` give the same exit code and message on the same port fault, and the
  busy-port message names the holder to close (readably), never the SITL serving the port;
- every command that installs an extra, in messages and docs, keeps constraints.txt's pins;
- `evaluate --json` names the policy as given; `sitl --help` shows each default as it is and
  no help breaks a word at its hyphen;
- replay's plots name the servos, keep the action visible under the target, and one slow
  period does not flatten the timing histogram;
- the docs that had gone stale (README, docs/telemetry.md, docs/deploy.md).

(The foot readings' rounding is checked in tests/test_calibrate_feet.py, where they are made.)
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from rat_hil.robot.ports import command_line
from rat_hil.sim.sitl import SitlProcess

pytestmark = pytest.mark.timeout(180)

REPO = Path(__file__).resolve().parents[1]


def rat_hil(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rat_hil.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def one_line(text: str) -> str:
    return " ".join(text.split())


# ---- sitl --link ----------------------------------------------------------------------------
def test_stopping_an_old_sitl_leaves_a_newer_ones_link(tmp_path: Path) -> None:
    link = tmp_path / "rat"
    with SitlProcess("plane", link=str(link)) as old:
        assert os.readlink(link) == old.path
        with SitlProcess("plane", link=str(link)) as new:
            assert os.readlink(link) == new.path != old.path  # the newer one took the path
            assert old.stop() == 0  # a clean stop (SIGTERM): its cleanup runs
            assert link.is_symlink() and os.readlink(link) == new.path  # not the old one's
            assert link.exists()  # and it still opens the newer SITL's pty
        assert not link.is_symlink()  # the newer one removed its own link


# ---- the same port fault in pair and deploy ------------------------------------------------
def _deploy_and_pair(port: str) -> tuple[subprocess.CompletedProcess[str], ...]:
    deploy = rat_hil("deploy", "--gait", "--port", port, "--quiet", "--json")
    pair = rat_hil("pair", "--port", port, "--timeout", "1")
    return deploy, pair


def _error_line(proc: subprocess.CompletedProcess[str]) -> str:
    lines = [line for line in proc.stderr.splitlines() if line.startswith("error: ")]
    assert len(lines) == 1, proc.stderr
    return lines[0]


def test_pair_and_deploy_refuse_a_regular_file_alike(tmp_path: Path) -> None:
    port = tmp_path / "not-a-port"
    port.write_text("a regular file\n")
    deploy, pair = _deploy_and_pair(str(port))
    assert deploy.returncode == pair.returncode == 3, (deploy.stderr, pair.stderr)
    assert _error_line(pair) == _error_line(deploy)
    assert "is not a serial port (not a tty)" in _error_line(pair)
    assert "Inappropriate ioctl" not in pair.stderr + deploy.stderr


HOLDER = """
import sys
import serial
port = serial.Serial(sys.argv[1], exclusive=True)
print("held", flush=True)
sys.stdin.read()
"""


def test_a_busy_port_names_its_holder_not_the_sitl_in_pair_and_deploy(tmp_path: Path) -> None:
    script = tmp_path / "hold_the_port.py"
    script.write_text(HOLDER)
    with SitlProcess("plane") as sitl:
        holder = subprocess.Popen(
            [sys.executable, str(script), sitl.path, "--a-long-option", "x" * 100],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            assert holder.stdout is not None and holder.stdout.readline() == "held\n"
            deploy, pair = _deploy_and_pair(sitl.path)
        finally:
            holder.communicate("")
    assert deploy.returncode == pair.returncode == 3, (deploy.stderr, pair.stderr)
    message = _error_line(pair)
    assert message == _error_line(deploy)
    assert f"port {sitl.path!r} is busy" in message
    assert sitl.proc is not None and f"PID {sitl.proc.pid} " not in message  # it serves the port
    # the holder by its script and its arguments, cut at a word, not a stub of the venv's path
    assert f"PID {holder.pid} (hold_the_port.py {sitl.path} --a-long-option ...)" in message
    assert sys.executable not in message


def test_command_lines_read_as_typed() -> None:
    venv = "/home/someone/projects/rat-hil/.venv/bin"
    assert (
        command_line([f"{venv}/python", f"{venv}/rat-hil", "deploy", "--port", "/tmp/rat"])
        == "rat-hil deploy --port /tmp/rat"
    )
    assert (
        command_line(["/usr/bin/python3", "-m", "rat_hil.cli.main", "sitl"])
        == "python3 -m rat_hil.cli.main sitl"
    )
    assert (
        command_line(["/usr/bin/picocom", "-b", "115200", "/dev/ttyUSB0", ""])
        == "picocom -b 115200 /dev/ttyUSB0"
    )
    long = command_line(["screen", *["word"] * 50], limit=40)
    assert long == "screen word word word word word word ..." and len(long) <= 44
    assert command_line([]) == "?"


# ---- install commands keep the pins ----------------------------------------------------------
#: the text that tells a user how to install an extra
INSTALL_TEXT = [
    *sorted((REPO / "rat_hil").rglob("*.py")),
    *sorted((REPO / "calibration").rglob("*.py")),
    *sorted((REPO / "export").rglob("*.py")),
    REPO / "README.md",
    *sorted((REPO / "docs").rglob("*.md")),
]
EXTRA = re.compile(r"\[\{?[a-z_,]+\}?\]")  # '.[video]', 'rat-hil[can]', '.[{extra}]'


def pip_installs_of_extras(text: str) -> list[str]:
    """Each `pip install ...` command in the text that installs an extra (up to its closing
    quote or backtick), wrapped lines joined; a regeneration of constraints.txt itself (pip
    install then `pip freeze > constraints.txt`, docs/releases.md) is not an install."""
    flat = " ".join(text.split())
    found = []
    for part in flat.split("pip install")[1:]:
        command = re.split(r'`|"(?!\.\[)|\(in ', part)[0][:80]  # (".[x]" is one word)
        if EXTRA.search(command) and "> constraints.txt" not in part[:200]:
            found.append("pip install" + command)
    return found


def test_every_extra_install_command_keeps_the_pins() -> None:
    commands = {
        p.relative_to(REPO).as_posix(): pip_installs_of_extras(p.read_text()) for p in INSTALL_TEXT
    }
    assert sum(map(len, commands.values())) >= 6  # the parser finds them (README, messages)
    unpinned = {f: [c for c in cs if "-c constraints.txt" not in c] for f, cs in commands.items()}
    assert not {f: cs for f, cs in unpinned.items() if cs}


def test_the_video_message_gives_a_command_that_keeps_the_pins(tmp_path: Path) -> None:
    from rat_hil.core.extras import install_command
    from rat_hil.sim.render import VideoTargetError, check_video_target

    with pytest.raises(VideoTargetError) as info:
        check_video_target(tmp_path / "out.xyz")
    assert "must end in" in str(info.value)  # (no install needed for a wrong suffix)
    command = install_command("video")
    # tests run from the checkout, an editable install: the command keeps it editable
    assert command.startswith("pip install -c constraints.txt -e '.[video]' (in ")
    assert str(REPO) in command


# ---- evaluate --json, foot readings, sitl --help -----------------------------------------------
def test_evaluate_json_names_the_policy_by_the_path_given(tmp_path: Path) -> None:
    policy = REPO / "rat_hil" / "policies" / "randomized" / "plane.onnx"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "rat_hil.cli.main",
            "evaluate",
            str(policy),
            "--episodes",
            "1",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )  # outside the checkout
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result["policy"] == str(policy) and result["n_episodes"] == 1


def _verb_help(monkeypatch: pytest.MonkeyPatch) -> dict[str, str]:
    import argparse

    from rat_hil.cli.main import build_parser

    monkeypatch.setenv("COLUMNS", "80")
    (verbs,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return {verb: sub.format_help() for verb, sub in verbs.choices.items()}


def test_help_never_breaks_a_word_at_its_hyphen(monkeypatch: pytest.MonkeyPatch) -> None:
    helps = _verb_help(monkeypatch)
    assert len(helps) >= 11
    broken = [
        f"{verb}: {line}"
        for verb, text in helps.items()
        for line in text.splitlines()
        if re.search(r"[A-Za-z]-$", line)
    ]
    assert not broken


def test_sitl_help_shows_each_default_as_it_is(monkeypatch: pytest.MonkeyPatch) -> None:
    text = " ".join(_verb_help(monkeypatch)["sitl"].split())
    for shown in (
        "--tick-hz HZ",
        "(default: 60)",
        "(default: pulse)",
        "(default: 0, no noise)",
        "(default: the firmware's 15, 250 ms at 60 Hz)",
        "repeatable (default: none)",
        "(default: sitl-miscalibration.json in the working directory)",
        "written to --miscalibration-file (default: no errors)",
    ):
        assert shown in text, shown
    for wrong in ("default: []", "default: 60.0", "default: 0.0", "(default, what a servo"):
        assert wrong not in text, wrong


# ---- replay plots ------------------------------------------------------------------------------
def _timing_log(path: Path, periods_ms: list[float]) -> Path:
    """A log as a run writes it: ticks whose targets follow the actions, and the timing."""
    import numpy as np

    from rat_hil.deploy.telemetry import TelemetryWriter

    action = np.linspace(-0.5, 0.5, 8)
    with TelemetryWriter(path) as w:
        for k, period in enumerate(periods_ms):
            t = k / 12
            w.write("/action", {"cluster": k + 1, "action": action * (k % 3 - 1)}, t=t)
            for j in range(5):  # the servos reached the target: target == action x pi/2
                w.write(
                    "/tick",
                    {
                        "cluster": k + 1,
                        "tick": j,
                        "servo_targets": action * (k % 3 - 1) * np.pi / 2,
                    },
                    t=t + j / 60,
                )
            w.write(
                "/timing",
                {
                    "cluster": k + 1,
                    "act_s": 2e-4,
                    "step_s": 1e-3,
                    "period_s": period / 1e3,
                    "cluster_s": 5 / 60,
                    "realtime": True,
                },
                t=t,
            )
            w.write("/cluster", {"cluster": k + 1, "n_air": 0, "reward": 0.0}, t=t)
    return path


def test_replay_names_the_servos_and_keeps_the_action_line_visible(tmp_path: Path) -> None:
    from matplotlib.lines import Line2D

    from mujoco_twin.names import ACTUATOR_NAMES
    from rat_hil.deploy.replay import servo_targets_figure
    from rat_hil.deploy.telemetry import read_log

    fig = servo_targets_figure(read_log(_timing_log(tmp_path / "run.mcap", [83.3] * 30)))
    axes = fig.axes
    assert [ax.get_ylabel() for ax in axes] == [f"{n} [rad]" for n in ACTUATOR_NAMES]
    assert ACTUATOR_NAMES[0] == "fl_hip"
    for ax in axes:
        lines = {ln.get_label(): ln for ln in ax.get_lines() if isinstance(ln, Line2D)}
        act, target = lines["action x pi/2 (cluster)"], lines["applied target (tick)"]
        # on the same values the target covers at most its own width of the action's line
        assert act.get_linestyle() == "-" and act.get_linewidth() >= 2 * target.get_linewidth()
        assert act.get_zorder() < target.get_zorder() and act.get_color() != target.get_color()


def test_replay_timing_histogram_is_not_flattened_by_one_slow_period(tmp_path: Path) -> None:
    from rat_hil.deploy.replay import timing_figure
    from rat_hil.deploy.telemetry import read_log

    # one first period that waited 2 s for the host, then 79 periods of 82-85 ms
    periods = [2000.0] + [82.0 + 3.0 * ((k * 7) % 10) / 10 for k in range(79)]
    fig = timing_figure(read_log(_timing_log(tmp_path / "run.mcap", periods)))
    hist = fig.axes[1]
    heights = [p.get_height() for p in hist.patches]
    assert sum(heights) == 80  # every period is counted, the slow one too
    assert sum(h > 0 for h in heights) >= 8  # the usual periods spread over many bars
    assert heights[-1] >= 1 and hist.get_xlim()[1] < 200  # the slow one in the last bin
    assert "1 slower (to 2000 ms) in the last bin" in hist.get_title()


# ---- stale text -------------------------------------------------------------------------------
def test_the_docs_say_what_is() -> None:
    readme = " ".join((REPO / "README.md").read_text().split())
    assert "the no-hardware example below" not in readme  # it is above the results list
    assert readme.index("in another `rat-hil deploy") < readme.index("the no-hardware example")
    telemetry = (REPO / "docs" / "telemetry.md").read_text()
    assert "when it lands" not in telemetry and "rat-hil deploy" in telemetry.split("##")[0]
    deploy = " ".join((REPO / "docs" / "deploy.md").read_text().split())
    assert "the deployable policies of `rat_hil/policies/estimated/`" not in deploy
    assert "the deployable set `rat_hil/policies/deployable/`" in deploy
