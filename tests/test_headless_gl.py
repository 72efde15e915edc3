"""Training and the SB3 baselines work whatever MuJoCo's GL backend (issue 25).

With MUJOCO_GL=osmesa, `import mujoco` loads libOSMesa and with it the system's libLLVM; a
torch optimizer then imports triton, whose bundled LLVM crashed against it (SIGSEGV, exit
139). mujoco_twin/gl.py loads triton first. Each case runs in a fresh process, as a user's
shell would: the backend is fixed when mujoco is imported.
"""

from __future__ import annotations

import ctypes.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

HAVE_OSMESA = ctypes.util.find_library("OSMesa") is not None
BACKENDS = [
    pytest.param("osmesa", marks=pytest.mark.skipif(not HAVE_OSMESA, reason="needs libosmesa6")),
    # EGL in the extended tier: the crash was OSMesa's, and no backend (a user's default) stays
    pytest.param("egl", marks=pytest.mark.extended),
    None,
]


def _python(gl: str | None, *args: str, timeout_s: float = 300) -> subprocess.CompletedProcess:
    """`python ARGS` in a process of its own with MUJOCO_GL=gl (None: unset), its output
    captured."""
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    if gl is not None:
        env["MUJOCO_GL"] = gl
    return subprocess.run(
        [sys.executable, *args], env=env, capture_output=True, text=True, timeout=timeout_s
    )


@pytest.mark.parametrize("gl", BACKENDS)
def test_rat_hil_train_runs_under_each_gl_backend(gl: str | None, tmp_path: Path) -> None:
    out = tmp_path / "run"
    r = _python(
        gl,
        "-m",
        "rat_hil.cli.main",
        "train",
        "--terrain",
        "plane",
        "--steps",
        "1024",
        "--out",
        str(out),
    )
    assert r.returncode == 0, (r.returncode, r.stderr[-2000:])
    assert (out / "policy.onnx").is_file()


@pytest.mark.skipif(not HAVE_OSMESA, reason="needs libosmesa6")
def test_sb3_baseline_trains_under_osmesa(tmp_path: Path) -> None:
    code = (
        "from rat_hil.training.sb3 import train_sb3\n"
        f"r = train_sb3('a2c', {str(tmp_path)!r}, ticks=300, window_s=2.0, episode_ticks=200)\n"
        "print('rows', len(r['rows']))\n"
    )
    r = _python("osmesa", "-c", code)
    assert r.returncode == 0, (r.returncode, r.stderr[-2000:])


@pytest.mark.skipif(not HAVE_OSMESA, reason="needs libosmesa6")
def test_osmesa_loads_triton_before_mujoco_and_renders_after() -> None:
    pytest.importorskip("triton")
    code = (
        "import sys, rat_hil\n"
        "assert 'triton._C.libtriton' in sys.modules and 'mujoco' not in sys.modules\n"
        "from rat_hil.sim.render import TwinRenderer\n"
        "from mujoco_twin import Twin\n"
        "import torch\n"
        "torch.optim.Adam([torch.nn.Parameter(torch.zeros(2))]).step()\n"
        "frame = TwinRenderer(Twin('plane'), width=64, height=48).frame()\n"
        "print(frame.shape, int(frame.std() > 0))\n"
    )
    r = _python("osmesa", "-c", code)
    assert r.returncode == 0, (r.returncode, r.stderr[-2000:])
    assert r.stdout.split()[-1] == "1", r.stdout  # a picture, not a blank frame


def test_without_osmesa_nothing_is_preloaded() -> None:
    code = "import sys, rat_hil; print(int('triton._C.libtriton' in sys.modules))"
    r = _python("egl", "-c", code, timeout_s=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "0"
