"""Nothing committed or shipped names a path of the machine it was made on.

Recorded commands and results use paths relative to the repository (`runs/plane`,
rat_hil.core.provenance); an absolute home, work or build directory in a shipped ONNX file's
metadata or a docs/results file would mean nothing elsewhere and tells who ran it.
"""

from __future__ import annotations

import re
from pathlib import Path

import onnx
import pytest

REPO = Path(__file__).resolve().parents[1]
#: top directories whose absolute paths are specific to a machine: home and work
#: directories, a container's venv (written as names so that this file names no such path)
MACHINE_ROOTS = (r"home/[^/\s]+", r"Users/[^/\s]+", "root", "work", "opt/venv")
MACHINE_PATH = re.compile(
    r"(?<![\w.~])(" + "|".join(f"/{root}/" for root in MACHINE_ROOTS) + r"|/tmp/pytest-of-)"
)
#: every text a user or a tool reads: docs, results, READMEs, the twin's and firmware's docs
TEXT_GLOBS = ("README.md", "docs/**/*.md", "docs/**/*.json", "*/README.md", "constraints.txt")


def _texts() -> list[Path]:
    files = {p for g in TEXT_GLOBS for p in REPO.glob(g) if p.is_file()}
    return sorted(p for p in files if ".venv" not in p.parts and "build" not in p.parts)


def _hits(text: str) -> list[str]:
    hits = [m.group(0) for m in MACHINE_PATH.finditer(text)]
    here = str(REPO)
    if here in text:
        hits.append(here)
    return hits


@pytest.mark.parametrize("path", _texts(), ids=lambda p: str(p.relative_to(REPO)))
def test_docs_and_results_hold_no_machine_path(path: Path) -> None:
    assert _hits(path.read_text(errors="replace")) == [], path


def test_shipped_policies_metadata_holds_no_machine_path() -> None:
    policies = sorted((REPO / "rat_hil" / "policies").rglob("*.onnx"))
    assert policies
    for path in policies:
        model = onnx.load(str(path), load_external_data=False)
        for prop in model.metadata_props:
            assert _hits(prop.value) == [], (path.name, prop.key, _hits(prop.value))


def test_the_pattern_catches_what_it_is_for() -> None:
    for root in ("home/alice", "Users/bob", "root", "work", "opt/venv"):
        assert _hits(f'--out /{root}/runs/plane "policy": "/{root}/runs/x.onnx"'), root
    assert _hits(f"cd {REPO} && pytest")
    assert not _hits("--link /tmp/rat --out runs/plane rat_hil/policies/plane.onnx")
