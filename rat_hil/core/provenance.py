"""What a recorded result says about where it came from, without this machine's paths.

Results travel: policies ship with their training command and evaluation in the ONNX
metadata, benchmark files land in docs/results. A path such as /home/alice/runs/plane means
nothing elsewhere (and tells who ran it), so every recorded path is made relative to the
working directory the command ran in (the repository, by convention: `runs/plane`); a path
outside it keeps only its name. The physics version goes with every number it produced.
"""

from __future__ import annotations

import os
import shlex
from collections.abc import Sequence
from pathlib import Path


def portable_path(path: str | os.PathLike[str], base: Path | None = None) -> str:
    """`path` relative to `base` (default: the working directory); outside it, its name.
    A relative path is already portable and stays as it is."""
    p = Path(path)
    if not p.is_absolute():
        return p.as_posix()
    root = (base or Path.cwd()).resolve()
    resolved = p.resolve()
    return resolved.relative_to(root).as_posix() if resolved.is_relative_to(root) else p.name


def portable_arg(arg: str, base: Path | None = None) -> str:
    """A command-line word with an absolute path in it made portable (also `--out=/a/b`)."""
    key, sep, value = arg.partition("=") if arg.startswith("--") else ("", "", arg)
    if not value.startswith("/"):
        return arg
    return f"{key}{sep}{portable_path(value, base)}"


def portable_command(words: Sequence[str], base: Path | None = None) -> str:
    """A shell command line with every absolute path made portable."""
    return shlex.join(portable_arg(w, base) for w in words)


def physics_versions() -> dict[str, str]:
    """The versions a simulated result depends on (recorded beside evaluations)."""
    from mujoco_twin import physics_version

    return {"mujoco": physics_version()}
