"""Renders show the active leg geometry of the twin's profile (rat_hil/sim/render.py): the
realistic leg volumes for a realistic twin, the legacy render unchanged, the twin's own model
(the physics) untouched."""

from __future__ import annotations

import copy
import os
import subprocess
import sys
import textwrap

import mujoco
import numpy as np

from mujoco_twin import Twin
from mujoco_twin.params import TwinParams
from rat_hil.sim.render import leg_geomgroup, leg_view

DRAWN = np.array(mujoco.MjvOption().geomgroup, dtype=bool)  # MuJoCo's default render groups


def test_view_model_groups_follow_the_profile() -> None:
    twin = Twin("plane")
    compiled_group, compiled_rgba = twin.model.geom_group.copy(), twin.model.geom_rgba.copy()
    view = copy.copy(twin.model)
    legacy, real = twin.leg_geoms("legacy"), twin.leg_geoms("realistic")
    leg_view(twin, view)  # legacy: the compiled model's view
    np.testing.assert_array_equal(view.geom_group, compiled_group)
    np.testing.assert_array_equal(view.geom_rgba, compiled_rgba)
    assert DRAWN[view.geom_group[legacy]].all() and not DRAWN[view.geom_group[real]].any()

    twin.set_params(TwinParams.realistic())
    np.testing.assert_array_equal(twin.leg_geoms(), real)
    leg_view(twin, view)
    assert DRAWN[view.geom_group[real]].all() and not DRAWN[view.geom_group[legacy]].any()
    assert (view.geom_rgba[real, 3] == 1.0).all()
    others = np.setdiff1d(np.arange(twin.model.ngeom), np.concatenate([legacy, real]))
    np.testing.assert_array_equal(view.geom_group[others], compiled_group[others])
    # the twin's own model is not what is edited
    np.testing.assert_array_equal(twin.model.geom_group, compiled_group)
    np.testing.assert_array_equal(twin.model.geom_rgba, compiled_rgba)

    twin.set_params(TwinParams.legacy())  # back: nothing left behind
    leg_view(twin, view)
    np.testing.assert_array_equal(view.geom_group, compiled_group)
    np.testing.assert_array_equal(view.geom_rgba, compiled_rgba)


def test_viewer_option_follows_the_profile() -> None:
    twin, opt = Twin("plane"), mujoco.MjvOption()
    leg_geomgroup(twin, opt)
    assert np.array_equal(np.array(opt.geomgroup, dtype=bool), DRAWN)
    twin.set_params(TwinParams.realistic())
    leg_geomgroup(twin, opt)
    real_group = int(twin.model.geom_group[twin.leg_geoms("realistic")[0]])
    assert opt.geomgroup[real_group] == 1


# a subprocess: the headless GL backend is picked when mujoco is first imported
_RENDER = textwrap.dedent(
    """
    from rat_hil.sim.render import TwinRenderer, ensure_headless_gl
    ensure_headless_gl()
    import mujoco, numpy as np
    from mujoco_twin import Twin
    from mujoco_twin.params import TwinParams

    def render(params, strip_legs):
        twin = Twin("plane"); twin.set_params(params); twin.reset()
        r = TwinRenderer(twin)
        r.camera.distance = 0.35
        if not strip_legs:
            img = r.frame()
            if params.legs == "legacy":  # what MuJoCo draws of the compiled model
                plain = mujoco.Renderer(twin.model, height=320, width=480)
                plain.update_scene(twin.data, camera=r.camera)
                assert np.array_equal(img, plain.render()), "legacy render changed"
                plain.close()
        else:  # every leg geom of both profiles out of the drawn groups
            from rat_hil.sim.render import leg_view
            leg_view(twin, r.view_model)
            for k in ("legacy", "realistic"):
                r.view_model.geom_group[twin.leg_geoms(k)] = 5
            r.renderer.update_scene(twin.data, camera=r.camera)
            img = r.renderer.render().copy()
        r.close()
        return img

    leg, real = TwinParams.legacy(), TwinParams.realistic()
    differ = (render(leg, False) != render(real, False)).any(axis=2).sum()
    rest = (render(leg, True) != render(real, True)).any(axis=2).sum()
    print(differ, rest)
    """
)


def test_realistic_render_differs_from_legacy_only_in_the_legs() -> None:
    proc = subprocess.run(
        [sys.executable, "-c", _RENDER],
        capture_output=True,
        text=True,
        timeout=300,
        env={k: v for k, v in os.environ.items() if k != "DISPLAY"},
    )
    assert proc.returncode == 0, proc.stderr
    differ, rest = (int(x) for x in proc.stdout.split())
    # the two leg geometries look different (hundreds of pixels at this distance) ...
    assert differ > 300, differ
    # ... and with every leg geom left out the two renders are the same image
    assert rest == 0, rest
