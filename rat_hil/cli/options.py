"""What several verbs share: the help formatter (every option shows its default) and the
scene a run defaults to."""

from __future__ import annotations

import argparse
from typing import Any

from mujoco_twin.names import SCENES

#: the scene of a run/evaluation without --terrain and without a policy that names its own
DEFAULT_TERRAIN = "plane"


class HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Descriptions and epilogs as written; "(default: X)" after every option whose help does
    not state its default already. Flags (False) and options without a default (None) get
    none: their help says what happens without them."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        no_default = action.default is None or action.default is False
        if no_default or action.default is argparse.SUPPRESS or "default" in text.lower():
            return text
        return super()._get_help_string(action)


def policy_terrain(policy: Any) -> str:
    """The scene a policy's contract says it was trained on ("" if it does not say)."""
    contract = getattr(policy, "contract", None)
    terrain = contract.terrain if contract is not None else ""
    return terrain if terrain in SCENES else ""
