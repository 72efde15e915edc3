"""Trained policies shipped with the package.

- ``<scene>.onnx``: one per scene, the paper's observation (the twin's velocimeter and pose:
  privileged; they run on the twin, the SITL and the HITL, not on a physical robot);
- ``estimated/plane.onnx``: the first deployable policy, trained on the robot's own estimate
  (the on-board estimator's velocity, gyro and heading-relative attitude: obs mode
  "estimated", docs/estimation.md) on the nominal twin;
- ``randomized/<scene>.onnx``: deployable, one per scene, the time-cluster learner on the
  estimated observation with domain randomisation (rat_hil/training/randomization.toml,
  recorded in each file's metadata): the baseline of the deployable set;
- ``deployable/<scene>.onnx``: the deployable set, one per scene: a student with a history of
  its cluster states, distilled from a privileged teacher and fine-tuned with the time-cluster
  learner under rat_hil/training/randomization_deploy.toml (issue 29): the ones to take to a
  robot (docs/results/learning.md, docs/results/robustness.md, docs/deploy.md).
"""

from __future__ import annotations

from pathlib import Path

POLICY_DIR = Path(__file__).resolve().parent
ESTIMATED_DIR = POLICY_DIR / "estimated"
RANDOMIZED_DIR = POLICY_DIR / "randomized"
DEPLOYABLE_DIR = POLICY_DIR / "deployable"


def _find(folder: Path, terrain: str) -> Path | None:
    path = folder / f"{terrain}.onnx"
    return path if path.is_file() else None


def shipped_policy(terrain: str) -> Path | None:
    """The shipped (privileged-observation) policy of a terrain, or None if none ships."""
    return _find(POLICY_DIR, terrain)


def estimated_policy(terrain: str) -> Path | None:
    """The first policy of a terrain trained on the estimated observation (no randomisation),
    or None if none ships (only the plane's does)."""
    return _find(ESTIMATED_DIR, terrain)


def deployable_policy(terrain: str) -> Path | None:
    """The policy of a terrain to take to a robot (the deployable set: the robot's own signals
    and their history), or None if none ships yet."""
    return _find(DEPLOYABLE_DIR, terrain)


def randomized_policy(terrain: str) -> Path | None:
    """The shipped deployable policy of a terrain trained with domain randomisation, or None."""
    return _find(RANDOMIZED_DIR, terrain)
