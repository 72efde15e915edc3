"""docs/results/calibration.md: the parameters its runs share and the marked sections that
`--estimator`, `--feet` and `--servo-range` rewrite (the full run keeps them)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

from rat_hil.bench.common import RESULTS_DIR

T = TypeVar("T")

#: where the reports go unless --out says otherwise
RESULTS_FILE = RESULTS_DIR / "calibration.md"

#: a seed whose procedure fails (exit code) is run again from the start, at most this often
SEED_TRIES = 3


def measured_with(command: str, note: str = "") -> str:
    """A report's first sentence: the command, today's date and the software and machine it
    ran on (and `note`, e.g. what shared the machine)."""
    import datetime
    import os
    import platform

    import numpy as np

    import rat_hil
    from mujoco_twin import physics_version

    extra = f", {note}" if note else ""
    return (
        f"Measured with `{command}` on {datetime.datetime.now(datetime.UTC):%Y-%m-%d} "
        f"(rat-hil {rat_hil.__version__}, MuJoCo {physics_version()}, numpy {np.__version__}, "
        f"Python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} "
        f"cores{extra})."
    )


def run_seed(seed: int, run: Callable[[], T], retried: list[tuple[int, str]] | None = None) -> T:
    """run() for one seed, again from the start (at most SEED_TRIES in all) when it raises
    RuntimeError: a step's exit code or a LinkError, the firmware's watchdog (15 ticks)
    tripped while the SITL was descheduled on a loaded machine. Each retry is printed and
    added to `retried` as (seed, why)."""
    for _ in range(SEED_TRIES - 1):
        try:
            return run()
        except RuntimeError as exc:
            if retried is not None:
                retried.append((seed, str(exc)))
            print(f"seed {seed}: {exc}; again", flush=True)
    return run()  # the last try: its error is the run's


#: the results' careless operator: hips whose reference poses it sees this far off (rad)
MISJUDGE = {0: 0.05, 2: -0.08, 4: 0.08, 6: -0.15}

#: the section that `--estimator` writes
EST_BEGIN, EST_END = "<!-- estimator: begin -->", "<!-- estimator: end -->"
#: the section that `--feet` writes
FEET_BEGIN, FEET_END = "<!-- foot contacts: begin -->", "<!-- foot contacts: end -->"
#: the section that `--servo-range` writes
RANGE_BEGIN, RANGE_END = "<!-- servo range: begin -->", "<!-- servo range: end -->"


def section_of(text: str, marks: tuple[str, str] = (EST_BEGIN, EST_END)) -> str:
    """The section between `marks` of a results file ("" if none; default the estimator's)."""
    if marks[0] not in text or marks[1] not in text:
        return ""
    return text[text.index(marks[0]) : text.index(marks[1]) + len(marks[1])]


def with_section(text: str, section: str, marks: tuple[str, str] = (EST_BEGIN, EST_END)) -> str:
    """text with its section between `marks` replaced by (or, without one, followed by)
    section."""
    old = section_of(text, marks)
    if not section:
        return text
    if old:
        return text.replace(old, section)
    return text.rstrip("\n") + "\n\n" + section + "\n"
