"""Trained policies shipped with the package.

- ``<scene>.onnx``: one per scene, the paper's observation (the twin's velocimeter and pose:
  privileged; they run on the twin, the SITL and the HITL, not on a physical robot);
- ``estimated/<scene>.onnx``: deployable, trained on the robot's own estimate (the on-board
  estimator's velocity, gyro and heading-relative attitude: obs mode "estimated",
  docs/estimation.md). So far the plane.
"""

from __future__ import annotations

from pathlib import Path

POLICY_DIR = Path(__file__).resolve().parent
DEPLOYABLE_DIR = POLICY_DIR / "estimated"


def shipped_policy(terrain: str) -> Path | None:
    """The shipped (privileged-observation) policy of a terrain, or None if none ships."""
    path = POLICY_DIR / f"{terrain}.onnx"
    return path if path.is_file() else None


def deployable_policy(terrain: str) -> Path | None:
    """The shipped policy of a terrain that observes only what a robot has (the estimated
    observation), or None if none ships yet."""
    path = DEPLOYABLE_DIR / f"{terrain}.onnx"
    return path if path.is_file() else None
