"""The report generator of docs/results/calibration.md: `python -m rat_hil.bench.calibration`
(the whole calibration per seed, servos.py), `--estimator` (estimator.py), `--feet` (feet.py)
or `--servo-range` (servo_range.py); a partial run rewrites only its section of --out."""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from rat_hil.bench.calibration.estimator import estimator_report, estimator_rows
from rat_hil.bench.calibration.feet import feet_report, feet_rows
from rat_hil.bench.calibration.results import (
    EST_BEGIN,
    EST_END,
    FEET_BEGIN,
    FEET_END,
    RANGE_BEGIN,
    RANGE_END,
    RESULTS_FILE,
    section_of,
    with_section,
)
from rat_hil.bench.calibration.servo_range import range_report, range_rows
from rat_hil.bench.calibration.servos import report, servo_rows


def _write_section(out: Path, section: str, marks: tuple[str, str]) -> None:
    """Replace (or append) one section of `out`, read as it is now (after the long run)."""
    out.write_text(with_section(out.read_text() if out.exists() else "", section, marks))


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description="docs/results/calibration.md")
    p.add_argument("--seeds", type=int, default=20, help="miscalibration seeds (default 20)")
    p.add_argument(
        "--policy-seeds", type=int, default=20, help="seeds with the plane policy runs (default 20)"
    )
    p.add_argument("--episodes", type=int, default=10, help="policy episodes (default 10)")
    p.add_argument(
        "--check-seeds",
        type=int,
        default=5,
        help="seeds with a second servo calibration by a careless operator "
        "(MISJUDGE), for the tilt check's flags (default 5)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=RESULTS_FILE,
        help="where to write (default docs/results/calibration.md)",
    )
    p.add_argument(
        "--estimator",
        action="store_true",
        help="only the estimator without / with the uploaded IMU calibration: "
        "--seeds miscalibration seeds, --episodes new episodes each, "
        "--clusters per episode; rewrites only its section of --out",
    )
    p.add_argument("--clusters", type=int, default=120, help="clusters per estimator episode")
    p.add_argument(
        "--feet",
        action="store_true",
        help="only the firmware's contact bits without / with the uploaded foot "
        "calibration: --seeds seeds, --episodes episodes each (standing and "
        "walking), --clusters per episode; rewrites only its section",
    )
    p.add_argument(
        "--servo-range",
        action="store_true",
        help="only the servo step's range and tilt check: --seeds seeds, "
        "--check-seeds with the careless operator; rewrites only its section",
    )
    a = p.parse_args(argv)
    if a.servo_range:
        with tempfile.TemporaryDirectory() as tmp:
            rows, retried = range_rows(range(1, a.seeds + 1), a.check_seeds, tmp)
        _write_section(a.out, range_report(rows, retried, a), (RANGE_BEGIN, RANGE_END))
        print(f"wrote the servo range section of {a.out}")
        return
    if a.feet:
        with tempfile.TemporaryDirectory() as tmp:
            section = feet_report(feet_rows(range(1, a.seeds + 1), a.episodes, a.clusters, tmp), a)
        _write_section(a.out, section, (FEET_BEGIN, FEET_END))
        print(f"wrote the foot contacts section of {a.out}")
        return
    if a.estimator:
        with tempfile.TemporaryDirectory() as tmp:
            section = estimator_report(
                estimator_rows(range(1, a.seeds + 1), a.episodes, a.clusters, tmp), a
            )
        _write_section(a.out, section, (EST_BEGIN, EST_END))
        print(f"wrote the estimator section of {a.out}")
        return
    with tempfile.TemporaryDirectory() as tmp:
        rows, policy_rows, reference, retried = servo_rows(a, tmp)
    kept = a.out.read_text() if a.out.exists() else ""  # the other sections stay
    marks = (RANGE_BEGIN, RANGE_END)
    text = with_section(report(rows, policy_rows, reference, a, retried), section_of(kept))
    text = with_section(text, section_of(kept, marks), marks)
    feet = (FEET_BEGIN, FEET_END)
    a.out.write_text(with_section(text, section_of(kept, feet), feet))
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
