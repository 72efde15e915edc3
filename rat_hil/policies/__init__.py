"""Trained policies shipped with the package, one ONNX file per scene."""

from __future__ import annotations

from pathlib import Path

POLICY_DIR = Path(__file__).resolve().parent


def shipped_policy(terrain: str) -> Path | None:
    """The shipped policy of a terrain, or None if none ships (yet)."""
    path = POLICY_DIR / f"{terrain}.onnx"
    return path if path.is_file() else None
