"""`rat-hil sitl --viewer`: the twin shown while a host drives it (calibrate, deploy).

With a display, MuJoCo's passive viewer (a window the SITL's loop syncs); without one, a
PngViewer: the twin rendered offscreen (MUJOCO_GL=osmesa or egl) to a PNG that is replaced
whole at every refresh, so an image viewer that reloads the file (or a browser, `feh -R 1`,
`eog`) shows the legs move while `rat-hil calibrate` jogs them. The PNG is two side views
beside each other: the robot's right side (nose to the right, as the calibration prompts'
pictures have it) and its left side (nose to the left).

TwinBridge.run() calls SitlView.update() after each firmware frame, on its own thread, which
is the thread the viewer's GL context belongs to (a PngViewer makes its renderer at its first
sync). A view costs the SITL nothing between refreshes; a PNG refresh is two renders (about
0.03 s each of software GL on a 2-core machine), which the frame clock absorbs as any other
late frame (docs/timing.md: the firmware counts frames, not seconds).
"""

from __future__ import annotations

import os
import struct
import sys
import time
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np

#: a refresh at most this often (s): the window's a screen's rate, the PNG's what a
#: software renderer affords beside the SITL
WINDOW_PERIOD_S = 1.0 / 30.0
PNG_PERIOD_S = 0.5
#: the default PNG of `rat-hil sitl --viewer` without a display
DEFAULT_PNG = "sitl-view.png"
#: the PNG's side views: camera azimuth (deg; 90 looks at the robot's right side)
SIDE_AZIMUTHS = (90.0, 270.0)


class Viewer(Protocol):
    """What SitlView drives: mujoco.viewer.launch_passive's Handle, or a PngViewer."""

    def sync(self) -> None: ...

    def is_running(self) -> bool: ...

    def close(self) -> None: ...


def write_png(path: Path, rgb: np.ndarray) -> None:
    """An 8-bit RGB image (H, W, 3) as PNG (zlib only: no imaging package needed), written to
    a temporary file and renamed over `path`, so a reader never sees half a picture."""
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + row.tobytes() for row in np.ascontiguousarray(rgb, np.uint8))

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data))
            + kind
            + data
            + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
        )

    png = (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
        + chunk(b"IDAT", zlib.compress(raw, 6))
        + chunk(b"IEND", b"")
    )
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(png)
    os.replace(tmp, path)


class PngViewer:
    """A viewer without a display: at each sync the twin's two side views, rendered offscreen,
    written to `path` (write_png). `frames` counts the pictures written."""

    def __init__(
        self, twin: Any, path: str | os.PathLike[str], width: int = 320, height: int = 240
    ) -> None:
        self.twin = twin
        self.path = Path(path)
        self.size = (width, height)
        self.frames = 0
        self._renderer: Any = None

    def sync(self) -> None:
        if self._renderer is None:  # here: the GL context is the syncing thread's
            import mujoco

            from rat_hil.sim.render import TwinRenderer

            self._renderer = TwinRenderer(self.twin, *self.size)
            self._renderer.camera.distance = 0.32
            self._renderer.camera.elevation = -10.0
            # no shadows or floor reflection: they are most of a software render's time
            # (0.10 -> 0.03 s a view here) and show nothing of the legs' pose
            flags = self._renderer.renderer.scene.flags
            flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        views = []
        for azimuth in SIDE_AZIMUTHS:
            self._renderer.camera.azimuth = azimuth
            views.append(self._renderer.frame())
        write_png(self.path, np.concatenate(views, axis=1))
        self.frames += 1

    def is_running(self) -> bool:
        return True

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()  # before the process ends: OSMesa's context is gone then
            self._renderer = None


class SitlView:
    """The hook of TwinBridge.run(): update() after each firmware frame syncs the viewer
    `launch(twin)` made (at the first update, on the loop's thread) at most every period_s
    of `clock`. A window the user closed, or a viewer that fails (no GL, a full disk), is no
    longer synced, and says so once; the SITL goes on."""

    def __init__(
        self,
        launch: Callable[[Any], Viewer],
        period_s: float,
        clock: Callable[[], float] = time.monotonic,
        what: str = "viewer",
    ) -> None:
        self.launch = launch
        self.period_s = period_s
        self.clock = clock
        self.what = what
        self.viewer: Viewer | None = None
        self.syncs = 0
        self.closed = False  # by the user (a window), or by close()
        self._next = -float("inf")

    def update(self, twin: Any) -> None:
        if self.closed:
            return
        now = self.clock()
        if now < self._next:
            return
        self._next = now + self.period_s
        try:
            if self.viewer is None:
                self.viewer = self.launch(twin)
            if not self.viewer.is_running():
                self._stop("was closed")
                return
            self.viewer.sync()
        except Exception as exc:  # noqa: BLE001 - a view that fails must not stop the robot's twin
            self._stop(f"failed ({type(exc).__name__}: {exc})")
            return
        self.syncs += 1

    def _stop(self, why: str) -> None:
        self.closed = True
        print(
            f"sitl: the {self.what} {why}; it is not shown any more, the SITL goes on",
            file=sys.stderr,
            flush=True,
        )

    def close(self) -> None:
        self.closed = True
        if self.viewer is not None:
            self.viewer.close()
            self.viewer = None


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def make_view(png: str | None, display: bool | None = None) -> tuple[SitlView, str]:
    """The view of `rat-hil sitl --viewer [--viewer-png PATH]`, and what to tell the user:
    MuJoCo's passive viewer when there is a display and no PNG was asked for, else the PNG
    (DEFAULT_PNG unless given). Call before mujoco is imported (a headless GL backend is
    picked for the PNG: rat_hil.sim.render.ensure_headless_gl)."""
    display = has_display() if display is None else display
    if display and png is None:

        def window(twin: Any) -> Viewer:
            import mujoco.viewer

            from rat_hil.sim.render import leg_geomgroup

            handle = mujoco.viewer.launch_passive(twin.model, twin.data)
            with handle.lock():  # a realistic twin's leg volumes drawn too
                leg_geomgroup(twin, handle.opt)
            return handle  # type: ignore[no-any-return]

        return SitlView(window, WINDOW_PERIOD_S, what="viewer window"), "MuJoCo's viewer window"
    from rat_hil.sim.render import ensure_headless_gl

    ensure_headless_gl()
    path = Path(png if png is not None else DEFAULT_PNG)
    return (
        SitlView(lambda twin: PngViewer(twin, path), PNG_PERIOD_S, what="PNG view"),
        f"{path} (no display: a picture of the robot's two sides, rewritten every "
        f"{PNG_PERIOD_S:g} s; open it in an image viewer that reloads it)",
    )
