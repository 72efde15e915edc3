"""rat-hil: hardware-in-the-loop bridge and deployment toolkit for a tendon-driven rat robot."""

import sys

# Every rat_hil module that imports mujoco comes after this line: with MUJOCO_GL=osmesa,
# mujoco_twin loads triton's LLVM before OSMesa's (mujoco_twin/gl.py says why).
import mujoco_twin  # noqa: F401
from rat_hil.core.config import ENV_ID
from rat_hil.core.version import __version__

# gymnasium 1.x has no plugin entry points, and the deploy path on the robot computer must
# not import gymnasium, so `import rat_hil.sim.env` registers ENV_ID. A program that has already
# imported gymnasium (the README's order) gets it registered here too.
if "gymnasium" in sys.modules:
    import rat_hil.sim.env  # noqa: F401

__all__ = ["ENV_ID", "__version__"]
