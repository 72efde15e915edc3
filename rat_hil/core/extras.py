"""The command an error message gives to install an optional extra ([train], [video], [can],
[estimation], [sweep]): with the checkout's constraints.txt, so the extra comes at the versions
the results were measured with (without them, installing 'rat-hil[video]' takes the newest
release in pyproject.toml's ranges, e.g. imageio 2.39.0 against the pinned 2.38.2).
"""

from __future__ import annotations

from pathlib import Path

#: the source tree when rat_hil is imported from one (an editable install, tests), else None
_CHECKOUT = Path(__file__).resolve().parents[2]


def install_command(extra: str) -> str:
    """'pip install -c constraints.txt ...' for `extra`, and where to run it."""
    if (_CHECKOUT / "constraints.txt").is_file() and (_CHECKOUT / "pyproject.toml").is_file():
        # an editable install stays editable (a plain `.` would replace it with a copy)
        return (
            f"pip install -c constraints.txt -e '.[{extra}]' (in {_CHECKOUT}: "
            "constraints.txt keeps the tested versions)"
        )
    return (
        f"pip install -c constraints.txt '.[{extra}]' (in the rat-hil checkout: "
        "constraints.txt keeps the tested versions)"
    )
