"""The servo step's range and tilt check (docs/results/calibration.md, its servo range section:
`python -m rat_hil.bench.calibration --servo-range ...`): the STOP poses' range against the
twin's stops, the tilt check on good zeros and on a careless operator's (MISJUDGE)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from rat_hil.bench.calibration.in_sitl import (
    calibrate_in_sitl,
    checked_servo_errors,
    joint_stops,
    servo_errors,
)
from rat_hil.bench.calibration.operator import sitl_in_thread
from rat_hil.bench.calibration.results import (
    MISJUDGE,
    RANGE_BEGIN,
    RANGE_END,
    measured_with,
    run_seed,
)


def range_rows(seeds: Iterable[int], check_seeds: int, tmp: str) -> tuple[list, list]:
    """Per miscalibration seed: `rat-hil calibrate --only servos` (scripted operator) and its
    errors (servo_errors with the twin's stops, the tilt check's against the truth), and for
    seeds <= check_seeds a second calibration by the careless operator (MISJUDGE)."""
    from calibration.file import load

    rows: list[tuple[int, Any, list[dict[str, Any]]]] = []
    retried: list[tuple[int, str]] = []
    for seed in seeds:
        out = f"{tmp}/cal-{seed}.toml"

        def attempt(seed: int = seed, out: str = out) -> tuple[Any, Any, Any, Any]:
            with sitl_in_thread(miscalibrate=seed, reset_noise=0.02) as (sitl, path, _):
                presses, checks = calibrate_in_sitl(sitl, path, out)
                stops = joint_stops(sitl.twin)
            misjudged = None
            if seed <= check_seeds:  # a robot of its own: from the default table
                with sitl_in_thread(miscalibrate=seed, reset_noise=0.02) as (sitl, path, _):
                    mis = f"{tmp}/mis-{seed}.toml"
                    _, mis_checks = calibrate_in_sitl(sitl, path, mis, MISJUDGE)
                misjudged = (servo_errors(seed, load(mis)), mis_checks)
            return presses, checks, stops, misjudged

        presses, checks, stops, misjudged = run_seed(seed, attempt, retried)
        errs = checked_servo_errors(seed, load(out), stops, checks, misjudged)
        rows.append((seed, presses, errs))
        print(
            f"seed {seed}: range err {max(e['range_err'] for e in errs):.4f} rad, tilt "
            f"check err {max(abs(e.get('check_err', 0)) for e in errs):.4f} rad",
            flush=True,
        )
    return rows, retried


def range_report(rows: list, retried: list, a: Any) -> str:
    from calibration.refine import CHECK_RAD, DELTA_RAD
    from calibration.servos import RANGE_MARGIN_RAD

    errs = [e for _, _, es in rows for e in es]
    zero = np.array([abs(e["zero_rad"]) for e in errs])
    scale = np.array([abs(e["scale_err"]) for e in errs])
    rng = np.array([e["range_err"] for e in errs])
    lo = np.array([e["range"][0] for e in errs])
    hi = np.array([e["range"][1] for e in errs])
    chk = np.array([e["check_err"] for e in errs if "check_err" in e])
    flagged = sum(bool(e.get("flagged")) for e in errs)
    mis = [e["mis"] for e in errs if "mis" in e]
    lines = [
        RANGE_BEGIN,
        "## The servo step's range and tilt check",
        "",
        measured_with(
            f"python -m rat_hil.bench.calibration --servo-range --seeds {a.seeds} "
            f"--check-seeds {a.check_seeds}",
            "shared with other jobs",
        )
        + f" Per miscalibration seed 1..{a.seeds} (`--miscalibrate SEED`, "
        "start pose noise 0.02 rad): `rat-hil calibrate --only servos` with the scripted "
        "operator, which now jogs ZERO and PLUS as before, then, the robot lifted (the SITL's "
        "test stand), each servo's STOP poses (calibration/servos.py: through a table of the "
        "servo's own, its fitted zero and direction over the firmware's 400..2600 us; the "
        "operator watches the joint's angle and calls the stop where a coarse step moves it "
        "by less than a quarter of the first, then steps back until it moves again), and the "
        f"tilt check (calibration/refine.py: standing, each hip swung +-{DELTA_RAD} rad about "
        "its jogged zero, the accelerometer's tilt difference fitted to the twin's quadratic "
        "TWIN_TILT). The rows above this section were measured before the range existed; the "
        "zero, direction and scale come from the same jog and are measured again here.",
        "",
        "The default twin has **no joint stop inside a servo's travel** (hips +-1.75 rad, reels "
        "+-1.92; the travel is +-pi/2 of the joint, where the twin clips the command), so the "
        "stops found are the travel's ends. Expected range: those ends turned into the "
        "recovered calibration's angles through the injected errors (the pulse each needs, "
        f"within 400..2600 us), {RANGE_MARGIN_RAD} rad inside, at most +-pi/2 "
        "(rat_hil/bench/calibration/in_sitl.py range_truth; tests/test_calibrate_servo_range.py "
        "adds stops inside the travel). Tilt check error: its estimate of the hip's zero "
        "error minus the true one (the angle the servo turns to when commanded to 0).",
        "",
        f"Over {len(rows)} seeds x 8 servos = {zero.size} servos ({chk.size} hips):",
        "",
        "| quantity | result |",
        "|---|---|",
        f"| servo zero, max abs (rad) | {zero.max():.4f} |",
        f"| direction right | {sum(e['direction_ok'] for e in errs)}/{zero.size} |",
        f"| scale error, max abs | {100 * scale.max():.2f} % |",
        f"| range ends vs expected, max abs (rad) | {rng.max():.4f} |",
        f"| range found: min_rad, max_rad (rad) | {lo.min():.3f}..{lo.max():.3f}, "
        f"{hi.min():.3f}..{hi.max():.3f} |",
        f"| tilt check, good zeros: estimate - true, max abs (rad) | {np.abs(chk).max():.4f} "
        f"(RMS {np.sqrt(np.mean(chk**2)):.4f}, mean {chk.mean():+.4f}) |",
        f"| tilt check, good zeros flagged (estimate beyond {CHECK_RAD} rad) | "
        f"{flagged}/{chk.size} |",
    ]
    for m in sorted({abs(v) for v in MISJUDGE.values()}):
        got = [x for x in mis if abs(abs(x[0]) - m) < 0.01]
        if got:
            err = max(abs(est - true) for true, est, _ in got)
            lines.append(
                f"| tilt check, hips misjudged by {m:.2f} rad (seeds "
                f"1..{a.check_seeds}): flagged; estimate - true, max abs (rad) | "
                f"{sum(f for *_, f in got)}/{len(got)}; {err:.4f} |"
            )
    lines += [
        "",
        f"The careless operator (seeds 1..{a.check_seeds}, a second calibration of a fresh "
        "SITL with the same errors) sees the hips' reference poses off by "
        + ", ".join(f"servo {k} {v:+.2f} rad" for k, v in MISJUDGE.items())
        + ".",
        "",
        f"Seeds run again from the start after a step failed ({len(retried)}): "
        + ("; ".join(f"seed {k}: {why}" for k, why in retried) or "none")
        + " (the firmware's watchdog tripping on the loaded machine).",
        "",
        "Per seed (max over its servos; tilt check per hip fl fr rl rr: estimate / true, "
        "mrad; careless operator the same, * flagged):",
        "",
        "| seed | zero error (rad) | range error (rad) | key presses | tilt check | careless |",
        "|---|---|---|---|---|---|",
    ]
    for seed, presses, es in rows:
        hips = [es[k] for k in (0, 2, 4, 6)]
        good = " ".join(
            f"{1e3 * h['check']:+.0f}/{1e3 * h['zero_rad']:+.0f}" + ("*" if h["flagged"] else "")
            for h in hips
        )
        bad = (
            " ".join(
                f"{1e3 * h['mis'][1]:+.0f}/{1e3 * h['mis'][0]:+.0f}" + ("*" if h["mis"][2] else "")
                for h in hips
            )
            if "mis" in hips[0]
            else ""
        )
        lines.append(
            f"| {seed} | {max(abs(e['zero_rad']) for e in es):.4f} | "
            f"{max(e['range_err'] for e in es):.4f} | {presses} | {good} | {bad} |"
        )
    lines += [
        "",
        "The tilt check is a check, not a refinement: its error on good zeros is ten to forty "
        "times the jog's own (the four feet on the floor do not come back to the same stance "
        "after every swing, and the twin model is one stance's), so it does not improve on "
        f"the jog; it flags a hip whose zero is off by more than about {CHECK_RAD} rad plus "
        "that error, and changes nothing.",
        RANGE_END,
    ]
    return "\n".join(lines)
