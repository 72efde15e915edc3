"""Generator of rat.xml and the five scene files from the numbers in rat_model.py (the robot)
and scenes.py (the courses).

The MJCF files in this folder are written by this script and checked in, so that plain MuJoCo
(`python -m mujoco.viewer --mjcf=mujoco_twin/scene_plane.xml`) loads them without Python. Edit
the numbers there, then regenerate:

    python -m mujoco_twin.build_model

tests/test_twin.py checks that the checked-in files equal what this script writes. Every
number is explained in mujoco_twin/README.md ("Model numbers").
"""

from __future__ import annotations

import math
import pathlib

import mujoco
import numpy as np

from mujoco_twin.names import SCENES
from mujoco_twin.rat_model import _legs, rat_xml, solve_leg, tendon_lengths_at_neutral
from mujoco_twin.scenes import scene_xml

HERE = pathlib.Path(__file__).resolve().parent

SETTLE_S = 2.0


def settle(rat: str, plane: str) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """Stand the robot on the plane at zero servo targets for SETTLE_S; x, y and yaw cleared.

    Used as the "home" keyframe, so that a reset starts in (near) static equilibrium instead of
    with un-tensioned ropes that kick the preloaded knee springs.
    """
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        (pathlib.Path(tmp) / "rat.xml").write_text(rat)
        (pathlib.Path(tmp) / "scene.xml").write_text(plane)
        model = mujoco.MjModel.from_xml_path(str(pathlib.Path(tmp) / "scene.xml"))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_step(model, data, nstep=round(SETTLE_S / model.opt.timestep))
    return model, data


def home_qpos(data: mujoco.MjData) -> np.ndarray:
    q = data.qpos.copy()
    q[0:2] = 0.0
    w, x, y, z = q[3:7]
    pitch_only = np.array([w, 0.0, y, 0.0]) if abs(x) + abs(z) < 1e-3 else q[3:7]
    q[3:7] = pitch_only / np.linalg.norm(pitch_only)
    return q


def build() -> dict[str, str]:
    """All files as {filename: text}."""
    # Pass 1: ropes exactly taut at the neutral pose, ankle springs at rest at the neutral pose.
    lmax = tendon_lengths_at_neutral(rat_xml())
    plane = scene_xml("plane")
    model, data = settle(rat_xml(lmax), plane)
    # Pass 2: the neutral pose is the LOADED standing pose: shorten each rope by its static
    # stretch and preload each ankle spring by its static deflection (left/right averaged).
    ankle_ref, lmax2 = {}, {}
    for leg in _legs():
        pair = [leg.name[0] + "l", leg.name[0] + "r"]
        q = [data.qpos[model.joint(f"{n}_ankle").qposadr[0]] for n in pair]
        st = [data.ten_length[model.tendon(f"{n}_tendon").id] - lmax[n] for n in pair]
        ankle_ref[leg.name] = -float(np.mean(q))
        lmax2[leg.name] = lmax[leg.name] - float(np.mean(st))
    model, data = settle(rat_xml(lmax2, None, ankle_ref), plane)
    files = {"rat.xml": rat_xml(lmax2, home_qpos(data), ankle_ref)}
    for name in SCENES:
        files[f"scene_{name}.xml"] = scene_xml(name)
    return files


def main() -> None:
    for fname, text in build().items():
        (HERE / fname).write_text(text)
        print("wrote", HERE / fname)
    for leg in _legs():
        p = solve_leg(leg)
        deg = math.degrees
        print(
            leg.name,
            f"interior0={deg(p.interior0):.1f} alpha={deg(p.alpha):.1f} "
            f"beta={math.degrees(p.beta):.1f} gamma={math.degrees(p.gamma):.1f} tip={p.tip}",
        )


if __name__ == "__main__":
    main()
