"""Keeps MuJoCo's OSMesa backend and torch's triton out of each other's LLVM.

`MUJOCO_GL=osmesa` makes `import mujoco` load Mesa's libOSMesa through PyOpenGL, which opens
it with RTLD_GLOBAL; libOSMesa links the system's libLLVM (Debian 12: libLLVM-15), whose
symbols are then global. triton (which torch's optimizers import) carries its own LLVM inside
libtriton.so: its static initialisers, resolved against the global libLLVM-15, register their
command-line options in the other LLVM's tables and crash the process (SIGSEGV in
llvm::cl::Option::addArgument, called from libtriton's _GLOBAL__sub_I_BitcodeWriter.cpp).
Loaded first, libtriton binds to its own LLVM (Python opens extensions RTLD_LOCAL), and the
libLLVM-15 that comes later does not see it. docs/releases.md, "Headless rendering and torch".
"""

from __future__ import annotations

import importlib.util
import os
import sys
import warnings


def osmesa_selected() -> bool:
    """True when MuJoCo will (or did) pick OSMesa for its GL context."""
    return (
        os.environ.get("MUJOCO_GL", "").lower() == "osmesa"
        or os.environ.get("PYOPENGL_PLATFORM", "").lower() == "osmesa"
    )


def preload_triton_before_osmesa() -> bool:
    """Load triton's LLVM before MuJoCo loads OSMesa's; returns True when it did.

    A no-op unless OSMesa is selected and triton is installed (the plain install has no torch,
    hence no triton), and cheap then (~0.2 s). Too late once MuJoCo has loaded OSMesa: warns
    then, since a later torch optimizer would crash the process."""
    if not osmesa_selected() or "triton._C.libtriton" in sys.modules:
        return False
    if importlib.util.find_spec("triton") is None:
        return False
    if "mujoco.osmesa" in sys.modules:
        warnings.warn(
            "MUJOCO_GL=osmesa and mujoco was imported before rat_hil and mujoco_twin: a torch "
            "optimizer in this process may crash (triton's LLVM against OSMesa's); import "
            "rat_hil before mujoco, or use MUJOCO_GL=egl",
            RuntimeWarning,
            stacklevel=2,
        )
        return False
    import triton._C.libtriton  # noqa: F401 - loaded for its LLVM, before libOSMesa's

    return True
