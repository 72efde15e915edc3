"""Fixtures more than one test module uses."""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from rat_hil.sim.sitl import SitlProcess


@pytest.fixture()
def sitl() -> Iterator[SitlProcess]:
    """A SITL of its own, on the plane: for tests that change its calibration. A module whose
    tests can share one SITL defines its own `sitl` (module scope), which pytest prefers."""
    from rat_hil.sim.sitl import SitlProcess  # imported here: not every test needs the SITL

    with SitlProcess("plane") as proc:
        yield proc
