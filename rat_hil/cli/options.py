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

    def _split_lines(self, text: str, width: int) -> list[str]:
        # whole words only: argparse's textwrap splits at hyphens ("sitl-" / "miscalibration.json")
        import textwrap

        return textwrap.wrap(
            self._whitespace_matcher.sub(" ", text).strip(), width, break_on_hyphens=False
        )


def policy_terrain(policy: Any) -> str:
    """The scene a policy's contract says it was trained on ("" if it does not say)."""
    contract = getattr(policy, "contract", None)
    terrain = contract.terrain if contract is not None else ""
    return terrain if terrain in SCENES else ""


def add_profile_argument(p: argparse.ArgumentParser, default_text: str) -> None:
    """--profile NAME: a twin profile of mujoco_twin.params.PROFILES, or --twin ROBOT_ID|FILE:
    a robot's own profile fitted by `rat-hil identify` (checked in main, so the CLI starts
    without importing MuJoCo)."""
    p.add_argument(
        "--profile",
        default=None,
        metavar="NAME",
        help=f'twin profile, legacy or realistic (mujoco_twin/README.md "Twin parameters"; '
        f"default: {default_text})",
    )
    add_twin_argument(p)


def add_twin_argument(p: argparse.ArgumentParser) -> None:
    """--twin ROBOT_ID|FILE: a per-robot twin profile (rat_hil/sim/profile.py)."""
    p.add_argument(
        "--twin",
        default=None,
        metavar="ROBOT_ID|FILE",
        help="the twin fitted to a robot by `rat-hil identify`: its robot id (its profile in "
        "this host's data dir) or a twin_profile.toml (docs/identify.md); instead of --profile",
    )


def resolve_profile(
    asked: str | None, recorded: str, policy: str, twin: str | None = None
) -> tuple[str, str | None]:
    """The profile to simulate and a warning (None: none): `asked` (--profile) or `twin`
    (--twin, a robot's profile: its name robot:<id>@<hash>) if given, else the one the policy
    was trained on (`recorded`). Raises ValueError for an unknown name, a profile that cannot
    be read, or both options. The name resolves with rat_hil.sim.profile.profile_params."""
    from mujoco_twin.params import PROFILES

    if twin is not None:
        if asked is not None:
            raise ValueError("give --profile or --twin, not both")
        from rat_hil.sim.profile import resolve

        asked = resolve(twin).name
    if asked is None:
        return recorded, None
    if asked not in PROFILES and twin is None:
        raise ValueError(f"--profile {asked}: one of {', '.join(PROFILES)}")
    if asked == recorded:
        return asked, None
    return asked, (
        f"{policy} was trained on the {recorded} twin, simulating the {asked} one "
        "(its recorded evaluation does not apply)"
    )
