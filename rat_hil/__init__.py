"""rat-hil: hardware-in-the-loop bridge and deployment toolkit for a tendon-driven rat robot."""

from importlib.metadata import PackageNotFoundError, version

import gymnasium as gym

try:
    __version__ = version("rat-hil")
except PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0+source"

ENV_ID = "rat_hil/Rat-v0"

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="rat_hil.env:RatEnv")

__all__ = ["ENV_ID", "__version__"]
