"""Offscreen rendering of the twin (headless: MUJOCO_GL=egl or osmesa) and video writing."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from rat_hil.core.extras import install_command


class TwinRenderer:
    """Renders frames of a twin from a camera that follows the trunk, its legs as its
    TwinParams.legs has them (see leg_view)."""

    def __init__(self, twin: Any, width: int = 480, height: int = 320) -> None:
        import copy

        import mujoco

        self._mujoco = mujoco
        self.twin = twin
        #: what the renderer draws from: a copy of the twin's model whose leg geoms' render
        #: groups follow the profile (the twin's own model, and so the physics, untouched)
        self.view_model = copy.copy(twin.model)
        self.renderer = mujoco.Renderer(self.view_model, height=height, width=width)
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        trunk = mujoco.mj_name2id(twin.model, mujoco.mjtObj.mjOBJ_BODY, "trunk")
        self.camera.trackbodyid = trunk if trunk >= 0 else 1
        self.camera.distance = 0.6
        self.camera.azimuth = 135.0
        self.camera.elevation = -20.0

    def frame(self) -> np.ndarray:
        leg_view(self.twin, self.view_model)  # a few array writes: the profile may change
        self.renderer.update_scene(self.twin.data, camera=self.camera)
        return self.renderer.render().copy()

    def close(self) -> None:
        self.renderer.close()


def leg_view(twin: Any, view_model: Any) -> None:
    """Make `view_model` (a copy of the twin's mujoco.MjModel, only drawn from) show the legs
    of the twin's TwinParams.legs: the realistic leg geoms are compiled into REAL_LEG_GROUP,
    which MuJoCo's default MjvOption does not draw, so a realistic twin's geoms swap groups
    with the legacy segments (and are drawn opaque). The legacy twin's view is the compiled
    model's, so a legacy render is what it always was. A twin without params is legacy."""
    from mujoco_twin.rat_model import REAL_LEG_GROUP

    params = getattr(twin, "params", None)
    legs = "legacy" if params is None else params.legs
    m = twin.model
    view_model.geom_group[:] = m.geom_group
    view_model.geom_rgba[:] = m.geom_rgba
    if legs != "legacy":
        legacy, active = twin.leg_geoms("legacy"), twin.leg_geoms(legs)
        view_model.geom_group[active] = m.geom_group[legacy[0]]
        view_model.geom_group[legacy] = REAL_LEG_GROUP
        view_model.geom_rgba[active, 3] = 1.0


def leg_geomgroup(twin: Any, option: Any) -> None:
    """For a view of the twin's own model (mujoco.viewer): turn REAL_LEG_GROUP on in
    `option` (a MjvOption) for a realistic twin. The legacy segments stay drawn there."""
    from mujoco_twin.rat_model import REAL_LEG_GROUP

    params = getattr(twin, "params", None)
    option.geomgroup[REAL_LEG_GROUP] = params is not None and params.legs != "legacy"


def ensure_headless_gl() -> None:
    """Pick a headless GL backend when no display is present (before mujoco is imported)."""
    if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "osmesa"
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
        from mujoco_twin.gl import preload_triton_before_osmesa

        preload_triton_before_osmesa()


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
                f"--video {path}: writing a {suffix} video needs {module} ({exc}), the "
                f"[video] extra: {install_command('video')}"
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
