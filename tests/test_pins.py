"""pyproject.toml's ranges and constraints.txt's pins agree (docs/releases.md).

The README's set-up commands install with `-c constraints.txt`: a pin outside its range makes
that install fail with ResolutionImpossible on a fresh machine, and a result-changing
dependency without an upper bound lets a new release change the physics unnoticed.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

REPO = Path(__file__).resolve().parents[1]
#: releases of these change results (physics, policy outputs, training): bounded above
RESULT_CHANGING = ("mujoco", "onnxruntime", "torch", "gymnasium", "numpy")


def _requirements() -> list[Requirement]:
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    reqs = [Requirement(r) for r in project["dependencies"]]
    for extra in project["optional-dependencies"].values():
        reqs += [Requirement(r) for r in extra if not r.startswith("rat-hil")]
    return reqs


def _pins() -> dict[str, str]:
    pins = {}
    for line in (REPO / "constraints.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, _, version = line.partition("==")
            pins[canonicalize_name(name)] = version
    return pins


@pytest.mark.parametrize("req", _requirements(), ids=str)
def test_every_dependency_is_pinned_inside_its_range(req: Requirement) -> None:
    pins = _pins()
    name = canonicalize_name(req.name)
    assert name in pins, f"{req.name} is not pinned in constraints.txt"
    assert req.specifier.contains(pins[name], prereleases=True), (str(req), pins[name])


@pytest.mark.parametrize("name", RESULT_CHANGING)
def test_result_changing_dependencies_have_an_upper_bound(name: str) -> None:
    (req,) = [r for r in _requirements() if canonicalize_name(r.name) == name]
    assert any(s.operator in ("<", "<=", "==", "~=") for s in req.specifier), str(req)
