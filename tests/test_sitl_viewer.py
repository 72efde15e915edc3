"""`rat-hil sitl --viewer` (rat_hil/sim/sitl/view.py): the twin shown while a host drives it.

Headless, the real thing: a SITL process with --viewer under MUJOCO_GL=osmesa (libosmesa6)
and no display writes a PNG of the robot's two sides that is rewritten as the legs move
(read back with an independent decoder). The hook itself in the SITL's loop: a viewer
factory that stands in for the display (the window, which needs one) sees the SITL's own
twin, on the SITL's thread, at the period asked for; a window the user closed is not synced
again and the SITL goes on."""

from __future__ import annotations

import ctypes.util
import os
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rat_hil.bench.calibration.operator import sitl_in_thread
from rat_hil.cli.main import build_parser
from rat_hil.cli.sitl import main as sitl_main
from rat_hil.robot.link import LinkRobot
from rat_hil.sim.sitl import SitlProcess
from rat_hil.sim.sitl.view import SitlView, make_view

pytestmark = pytest.mark.timeout(300)


def _png(path: Path) -> np.ndarray:
    imageio = pytest.importorskip("imageio.v2")
    return np.asarray(imageio.imread(path))


def _next_picture(
    robot: LinkRobot, action: np.ndarray, png: Path, old: bytes | None, clusters: int = 3000
) -> bytes:
    """Step the robot until the SITL has written a picture other than `old`."""
    for _ in range(clusters):
        robot.step(action)
        if png.exists():
            data = png.read_bytes()
            if data != old:
                return data
    raise AssertionError(f"no new picture at {png} after {clusters} clusters")


@pytest.mark.skipif(ctypes.util.find_library("OSMesa") is None, reason="needs libosmesa6")
def test_headless_viewer_writes_a_picture_that_follows_the_legs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    png = tmp_path / "view.png"
    with SitlProcess("plane", "--viewer", "--viewer-png", str(png)) as sitl:
        with LinkRobot(sitl.path) as robot:
            robot.reset()
            rest = _next_picture(robot, np.zeros(8), png, None)
            swung = np.zeros(8)
            swung[0] = swung[2] = 0.6  # both front hips 0.94 rad forward: seen from each side
            for _ in range(20):  # the servos there (slew 10 rad/s), then a new picture
                robot.step(swung)
            moved = _next_picture(robot, swung, png, rest)
        log = "".join(sitl.stderr)
    assert f"showing the twin in {png}" in log and "no display" in log, log
    a, b = _png_bytes(rest, tmp_path / "a.png"), _png_bytes(moved, tmp_path / "b.png")
    assert a.shape == b.shape == (240, 640, 3)
    assert a.std() > 10  # a scene, not a blank frame
    for side in (slice(0, 320), slice(320, 640)):  # each side view saw its front leg move
        changed = np.abs(a[:, side].astype(int) - b[:, side].astype(int)).max(axis=2) > 30
        assert changed.sum() > 200, (side, changed.sum())
    assert not list(tmp_path.glob(".view.png.*"))  # each picture renamed into place whole


def _png_bytes(data: bytes, path: Path) -> np.ndarray:
    path.write_bytes(data)
    return _png(path)


class Display:
    """Stands in for the display (MuJoCo's window needs one): a viewer that notes what the
    window would draw at each sync, the front left hip's joint angle, and on which thread."""

    def __init__(self, twin: Any, open_syncs: int) -> None:
        self.twin = twin
        self.open_syncs = open_syncs  # the user closes the window after this many syncs
        self.hip: list[float] = []
        self.threads: set[int] = set()
        self.closed = False

    def sync(self) -> None:
        self.hip.append(float(self.twin.servo_positions()[0]))
        self.threads.add(threading.get_ident())

    def is_running(self) -> bool:
        return len(self.hip) < self.open_syncs

    def close(self) -> None:
        self.closed = True


def test_the_view_hook_syncs_the_sitls_twin_on_its_thread() -> None:
    displays: list[Display] = []

    def launch(twin: Any) -> Display:
        displays.append(Display(twin, open_syncs=10**6))
        return displays[-1]

    with sitl_in_thread() as (sitl, path, _):
        sitl.view = view = SitlView(launch, period_s=0.0)
        with LinkRobot(path) as robot:
            robot.reset()
            action = np.zeros(8)
            action[0] = 0.5
            for _ in range(30):
                robot.step(action)
    assert len(displays) == 1 and displays[0].twin is sitl.twin  # launched once, its twin
    shown = displays[0]
    # period 0: every frame, at least the 30 clusters' 5 ticks each
    assert len(shown.hip) == view.syncs >= 150
    assert shown.threads and threading.get_ident() not in shown.threads  # the SITL's thread
    assert max(shown.hip) > 0.6  # it saw the hip go towards 0.5 * pi/2
    assert shown.closed and view.closed and sitl.view is None  # closed with the SITL


def test_the_view_refreshes_at_its_period_and_stops_when_the_window_closes(
    capsys: pytest.CaptureFixture[str],
) -> None:
    now = [0.0]
    shown: list[Display] = []

    def launch(twin: Any) -> Display:
        shown.append(Display(twin, open_syncs=3))
        return shown[-1]

    from mujoco_twin import Twin

    twin = Twin("plane")
    view = SitlView(launch, period_s=0.5, clock=lambda: now[0], what="viewer window")
    for t in np.arange(0.0, 3.0, 0.1):  # 30 frames over 3 s: a sync every 0.5 s
        now[0] = float(t)
        view.update(twin)
    assert len(shown) == 1 and len(shown[0].hip) == 3  # t = 0, 0.5, 1.0; closed after 3
    assert view.closed and view.syncs == 3
    assert "the viewer window was closed; it is not shown any more, the SITL goes on" in (
        capsys.readouterr().err
    )
    view.close()
    assert shown[0].closed

    def no_window(twin: Any) -> Display:
        raise RuntimeError("GLFW: no display")  # what launch_passive raises without GL

    failing = SitlView(no_window, period_s=0.5, clock=lambda: now[0])
    for _ in range(3):
        failing.update(twin)  # the SITL's loop goes on: nothing raised
    assert failing.closed and failing.syncs == 0
    assert capsys.readouterr().err.count("the viewer failed (RuntimeError: GLFW: no display)") == 1


def test_the_viewer_choice(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("MUJOCO_GL", "osmesa")  # (make_view picks a GL backend if unset)
    view, where = make_view(None, display=True)
    assert where == "MuJoCo's viewer window"
    view, where = make_view(None, display=False)
    assert where.startswith("sitl-view.png (no display")
    view, where = make_view(str(tmp_path / "v.png"), display=True)  # a PNG asked for
    assert where.startswith(str(tmp_path / "v.png"))
    # a PNG that cannot be written is a usage error before anything starts
    for bad, why in (
        (tmp_path / "nodir" / "v.png", "does not exist"),
        (tmp_path / "v.jpg", "must end in .png"),
    ):
        args = build_parser().parse_args(["sitl", "--viewer-png", str(bad)])
        assert sitl_main(args) == 2
        assert why in capsys.readouterr().err
    assert not (tmp_path / "nodir").exists() and os.listdir(tmp_path) == []
