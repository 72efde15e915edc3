"""The installed rat-hil's version (the package metadata; a source tree without it says so)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("rat-hil")
except PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0+source"
