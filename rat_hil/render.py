"""Offscreen rendering of the twin (headless: MUJOCO_GL=egl or osmesa) and video writing."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np


class TwinRenderer:
    """Renders frames of a twin from a camera that follows the trunk."""

    def __init__(self, twin: Any, width: int = 480, height: int = 320) -> None:
        import mujoco

        self._mujoco = mujoco
        self.twin = twin
        self.renderer = mujoco.Renderer(twin.model, height=height, width=width)
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        trunk = mujoco.mj_name2id(twin.model, mujoco.mjtObj.mjOBJ_BODY, "trunk")
        self.camera.trackbodyid = trunk if trunk >= 0 else 1
        self.camera.distance = 0.6
        self.camera.azimuth = 135.0
        self.camera.elevation = -20.0

    def frame(self) -> np.ndarray:
        self.renderer.update_scene(self.twin.data, camera=self.camera)
        return self.renderer.render().copy()

    def close(self) -> None:
        self.renderer.close()


def ensure_headless_gl() -> None:
    """Pick a headless GL backend when no display is present (before mujoco is imported)."""
    if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "osmesa"
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")


#: file suffix -> the module that writes it (rat-hil[video] installs both)
VIDEO_WRITERS = {".gif": "imageio", ".mp4": "imageio_ffmpeg"}


class VideoTargetError(ValueError):
    """A --video path that cannot be written (checked before anything is simulated)."""


def check_video_target(path: Path) -> None:
    """Raise VideoTargetError unless a video can be written to `path`: a known suffix, the
    writer installed, an existing directory. Cheap; run it before rendering anything."""
    import importlib

    suffix = path.suffix.lower()
    if suffix not in VIDEO_WRITERS:
        raise VideoTargetError(
            f"--video {path}: the file must end in {' or '.join(VIDEO_WRITERS)}, "
            f"not {suffix or 'nothing'!r}"
        )
    for module in ("imageio", VIDEO_WRITERS[suffix]):
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise VideoTargetError(
                f"--video {path}: writing a {suffix} video needs {module} ({exc}): "
                "pip install 'rat-hil[video]'"
            ) from exc
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise VideoTargetError(f"--video {path}: directory {parent} does not exist")


def write_video(path: Path, frames: list[np.ndarray], fps: float) -> None:
    """Write frames to .mp4 (imageio-ffmpeg) or .gif (imageio); check_video_target first."""
    check_video_target(path)
    import imageio.v2 as imageio

    if path.suffix.lower() == ".gif":
        imageio.mimsave(path, frames, duration=1.0 / fps, loop=0)
    else:
        imageio.mimsave(path, frames, fps=fps, macro_block_size=16)
