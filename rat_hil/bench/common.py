"""Shared helpers for benchmarks: machine description and result files."""

from __future__ import annotations

import contextlib
import json
import os
import platform
import subprocess
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

RESULTS_DIR = Path(__file__).resolve().parents[2] / "docs" / "results"


def machine() -> dict[str, Any]:
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
    }


def versions() -> dict[str, str]:
    """The package versions a benchmark's numbers depend on (docs/releases.md)."""
    from importlib.metadata import PackageNotFoundError, version

    from rat_hil.core.provenance import physics_versions

    out = dict(physics_versions())
    for name in ("onnxruntime", "numpy", "torch"):
        with contextlib.suppress(PackageNotFoundError):  # torch: only with the [train] extra
            out[name] = version(name)
    return out


def command_line() -> str:
    """The command that runs this bench, as a user types it from the repository: `python -m`
    and the module's dotted name (sys.argv[0] is its file's absolute path), then the
    arguments with any absolute path made portable."""
    from rat_hil.core.provenance import portable_arg, portable_path

    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    module = spec.name if spec is not None and spec.name else portable_path(sys.argv[0])
    return " ".join(["python -m", module, *(portable_arg(a) for a in sys.argv[1:])])


def run_deploy(
    port: str, clusters: int, *args: str, timeout_s: float, env: dict[str, str] | None = None
) -> tuple[subprocess.CompletedProcess[str], dict[str, Any]]:
    """`rat-hil deploy ARGS --port PORT --clusters N --json` in a process of its own (as on a
    robot computer), its output captured: the process and its JSON report ({} when it
    printed none)."""
    cmd = [sys.executable, "-m", "rat_hil.cli.main", "deploy", *args]
    cmd += ["--port", port, "--clusters", str(clusters), "--json"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, env=env)
    return proc, json.loads(proc.stdout) if proc.stdout.strip() else {}


def write_result(name: str, command: str, data: dict[str, Any], markdown: str) -> Path:
    """Write docs/results/<name>.json and .md; returns the markdown path."""
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    stamp = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    record = {
        "command": command,
        "date": stamp,
        "machine": machine(),
        "versions": versions(),
        **data,
    }
    (RESULTS_DIR / f"{name}.json").write_text(json.dumps(record, indent=2) + "\n")
    path = RESULTS_DIR / f"{name}.md"
    path.write_text(result_header(record) + markdown)
    return path


def result_header(record: dict[str, Any]) -> str:
    """The lines a result's markdown starts with: the command, date, machine and versions of
    its JSON record."""
    m = record["machine"]
    v = ", ".join(f"{k} {val}" for k, val in record["versions"].items())
    return (
        f"Command: `{record['command']}`  \nDate: {record['date']}  \n"
        f"Machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, {m['platform']}  \n"
        f"Versions: {v}\n\n"
    )
