"""MuJoCo digital twin of the rat robot (import mujoco_twin). Knows nothing of rat_hil.

    from mujoco_twin import Twin
    twin = Twin("plane")            # 60 Hz ticks, 8 physics steps each
    twin.set_servo_targets(q)       # 8 angles, rad, ACTUATOR_NAMES order
    twin.step_tick(); sample = twin.read_sample()

The MJCF files are plain MuJoCo: python -m mujoco.viewer --mjcf=mujoco_twin/scene_plane.xml
"""

from typing import TYPE_CHECKING, Any

from mujoco_twin.gl import preload_triton_before_osmesa
from mujoco_twin.names import (
    ACTUATOR_NAMES,
    DEFAULT_CONTACT_THRESHOLD,
    DEFAULT_SERVO_SPEED,
    FOOT_NAMES,
    SCENES,
    SERVO_LIMIT_RAD,
)

# Before anything imports mujoco: with MUJOCO_GL=osmesa, triton's LLVM must load first (gl.py).
preload_triton_before_osmesa()

if TYPE_CHECKING:
    from mujoco_twin.imu import ImuModel, ImuSpec
    from mujoco_twin.twin import SensorSample, Twin, check_tick_hz, load_model, scene_path

#: Imported on first use, so that `import mujoco_twin` for names does not load MuJoCo (which
#: fixes its GL backend at import, before a CLI knows whether it will render headless).
_LAZY = ("SensorSample", "Twin", "check_tick_hz", "load_model", "scene_path")
_LAZY_IMU = ("ImuModel", "ImuSpec")


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from mujoco_twin import twin

        return getattr(twin, name)
    if name in _LAZY_IMU:
        from mujoco_twin import imu

        return getattr(imu, name)
    raise AttributeError(f"module 'mujoco_twin' has no attribute {name!r}")


__version__ = "0.1.0"


def physics_version() -> str:
    """The installed MuJoCo release: what the twin's numbers (and every result) depend on.

    Read from the package metadata, so asking does not import MuJoCo (see _LAZY above)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("mujoco")
    except PackageNotFoundError:  # e.g. a MuJoCo built from source onto sys.path
        import mujoco

        return str(mujoco.__version__)


__all__ = [
    "ACTUATOR_NAMES",
    "DEFAULT_CONTACT_THRESHOLD",
    "DEFAULT_SERVO_SPEED",
    "FOOT_NAMES",
    "ImuModel",
    "ImuSpec",
    "SCENES",
    "SERVO_LIMIT_RAD",
    "SensorSample",
    "Twin",
    "__version__",
    "check_tick_hz",
    "load_model",
    "physics_version",
    "scene_path",
]
