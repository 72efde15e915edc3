"""Entry point of `rat-hil`. Each verb lives in rat_hil/cli/<verb>.py with add_parser/main."""

from __future__ import annotations

import argparse
import importlib
import sys

#: verb -> (module, one-line help). Modules are imported only when their verb runs.
VERBS: dict[str, tuple[str, str]] = {
    "run": ("rat_hil.cli.run", "run a policy (or the open-loop gait) on a robot backend"),
    "train": ("rat_hil.cli.train", "train a policy with the paper's time-cluster learner"),
    "evaluate": ("rat_hil.cli.evaluate", "Table 2: success rate, reward, speed of a policy"),
    "export": ("rat_hil.cli.export", "export a policy to ONNX with its contract (and to C)"),
    "replay": ("rat_hil.cli.replay", "plot a telemetry log; replay its states through a policy"),
    "sitl": ("rat_hil.cli.sitl", "run the firmware against the twin on a pseudo-terminal"),
    "hitl": ("rat_hil.cli.hitl", "run the firmware image in QEMU (Cortex-M4F) against the twin"),
    "deploy": ("rat_hil.cli.deploy", "deploy an ONNX policy to the robot over the link, safely"),
    "pair": ("rat_hil.cli.pair", "give a robot a new MAVLink 2 signing key, kept on this host"),
    "calibrate": ("rat_hil.cli.calibrate", "calibrate a robot's servos, IMU and feet (guided)"),
    "doctor": ("rat_hil.cli.doctor", "report what the robot's board found (devices, faults)"),
    "sweep": ("rat_hil.cli.sweep", "train a grid of scenes x seeds x methods on Ray; report it"),
    "identify": ("rat_hil.cli.identify", "fit the twin to a robot from its excitation logs"),
}


def build_parser() -> argparse.ArgumentParser:
    from rat_hil.cli.options import HelpFormatter
    from rat_hil.core.version import __version__

    parser = argparse.ArgumentParser(
        prog="rat-hil", description="Hardware-in-the-loop toolkit for the rat robot."
    )
    parser.add_argument("--version", action="version", version=f"rat-hil {__version__}")
    sub = parser.add_subparsers(dest="verb", metavar="VERB", required=True)
    for verb, (module_name, help_text) in VERBS.items():
        module = importlib.import_module(module_name)
        verb_parser = sub.add_parser(
            verb, help=help_text, description=help_text, formatter_class=HelpFormatter
        )
        module.add_parser(verb_parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    module = importlib.import_module(VERBS[args.verb][0])
    try:
        return int(module.main(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
