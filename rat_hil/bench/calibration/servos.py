"""The main report of docs/results/calibration.md: per miscalibration seed the whole
calibration (servos with their range and tilt check, IMU, feet) by the scripted operator, its
errors against the injected ones, a careless operator's tilt-check flags, and the shipped plane
policy before and after (`python -m rat_hil.bench.calibration --seeds ...`)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from rat_hil.bench.calibration.in_sitl import (
    calibrate_in_sitl,
    checked_servo_errors,
    feet_in_sitl,
    imu_in_sitl,
    joint_stops,
    servo_errors,
)
from rat_hil.bench.calibration.operator import sitl_in_thread
from rat_hil.bench.calibration.results import MISJUDGE, measured_with, run_seed
from rat_hil.policies import POLICY_DIR


def policy_episodes(path: str, episodes: int) -> list[Any]:
    from rat_hil.policy.runtime import OnnxPolicy
    from rat_hil.robot.link import LinkRobot
    from rat_hil.sim.env import RatEnv
    from rat_hil.sim.runner import run_episode

    policy = OnnxPolicy(POLICY_DIR / "plane.onnx")
    env = RatEnv(robot=LinkRobot(path).connect())
    try:
        return [run_episode(env, policy, seed) for seed in range(episodes)]
    finally:
        env.close()


def servo_rows(a: Any, tmp: str) -> tuple[list, list, list, list[tuple[int, str]]]:
    """The full run: per seed (1..a.seeds) the calibration's errors and, for the first
    a.policy_seeds, the policy's episodes before and after; then the policy on a SITL without
    errors. Returns (rows, policy_rows, reference, retried)."""
    from calibration.file import load

    rows, policy_rows = [], []
    retried: list[tuple[int, str]] = []
    for seed in range(1, a.seeds + 1):
        t0 = time.monotonic()
        runs = seed <= a.policy_seeds
        out = f"{tmp}/cal-{seed}.toml"

        def attempt(seed: int = seed, out: str = out, runs: bool = runs) -> tuple[Any, ...]:
            with sitl_in_thread(miscalibrate=seed, reset_noise=0.02) as (sitl, path, _):
                before = policy_episodes(path, a.episodes) if runs else []
                presses, checks = calibrate_in_sitl(sitl, path, out)
                stops = joint_stops(sitl.twin)
                imu = imu_in_sitl(sitl, path, out)
                feet = feet_in_sitl(sitl, path, out)
                # the whole calibration uploaded: servos (zero, scale, range), IMU, feet
                after = policy_episodes(path, a.episodes) if runs else []
                misjudged = None
                if seed <= a.check_seeds:  # last: it uploads a misjudged table
                    mis = f"{tmp}/mis-{seed}.toml"
                    _, mis_checks = calibrate_in_sitl(sitl, path, mis, MISJUDGE)
                    misjudged = (servo_errors(seed, load(mis)), mis_checks)
            return before, presses, checks, stops, imu, feet, after, misjudged

        before, presses, checks, stops, imu, feet, after, misjudged = run_seed(
            seed, attempt, retried
        )
        errs = checked_servo_errors(seed, load(out), stops, checks, misjudged)
        errs[0].update(imu)
        errs[0].update(feet)
        rows.append((seed, presses, errs, time.monotonic() - t0))
        if runs:
            policy_rows.append((seed, before, after))
        print(
            f"seed {seed}: max |zero| {max(abs(e['zero_rad']) for e in errs):.4f} rad, "
            f"{time.monotonic() - t0:.1f} s",
            flush=True,
        )
    with sitl_in_thread(reset_noise=0.02) as (sitl, path, _):
        reference = policy_episodes(path, a.episodes)
    return rows, policy_rows, reference, retried


def _policy_cells(eps: list[Any]) -> str:
    dist = np.array([e.forward_distance_m for e in eps])
    ok = sum(e.success for e in eps)
    return f"{dist.mean():.3f} | {dist.min():.3f}..{dist.max():.3f} | {ok}/{len(eps)}"


def report(
    rows: list, policy_rows: list, reference: list, a: Any, retried: list[tuple[int, str]] = ()
) -> str:  # type: ignore[assignment]

    zero = np.array([abs(e["zero_rad"]) for _, _, errs, _ in rows for e in errs])
    injected = np.array([abs(e["injected_zero_rad"]) for _, _, errs, _ in rows for e in errs])
    scale = np.array([abs(e["scale_err"]) for _, _, errs, _ in rows for e in errs])
    dirs = sum(e["direction_ok"] for _, _, errs, _ in rows for e in errs)

    def col(key: str) -> np.ndarray:
        return np.array([errs[0][key] for _, _, errs, _ in rows])

    def col_t(key: str) -> list:
        return [errs[0][key] for _, _, errs, _ in rows]

    gyro_err, gyro_bias = col("gyro_err"), col("gyro_bias")
    from calibration.refine import CHECK_RAD as CHECK
    from calibration.servos import RANGE_MARGIN_RAD as RANGE_MARGIN

    all_errs = [e for _, _, errs, _ in rows for e in errs]
    rng = np.array([e["range_err"] for e in all_errs])
    chk = np.array([e["check_err"] for e in all_errs if "check_err" in e])
    flagged = sum(bool(e.get("flagged")) for e in all_errs)
    mis = [e["mis"] for e in all_errs if "mis" in e]

    def mis_row(m: float) -> str:
        got = [x for x in mis if abs(abs(x[0]) - m) < 0.01]
        if not got:
            return "(none run)"
        err = max(abs(est - true) for true, est, _ in got)
        return f"{sum(f for _, _, f in got)}/{len(got)}; {err:.4f}"

    lines = [
        "# Calibration on a deliberately miscalibrated SITL",
        "",
        measured_with(
            f"python -m rat_hil.bench.calibration --seeds {a.seeds} --policy-seeds "
            f"{a.policy_seeds} --episodes {a.episodes} --check-seeds {a.check_seeds}"
        )
        + " For each seed the SITL's servos "
        "get `rat-hil sitl --miscalibrate SEED`'s errors (zero uniform in +-0.3 rad, direction "
        "flipped with probability 1/2, scale uniform in +-10 %); `rat-hil calibrate --only "
        "servos` then runs with the scripted operator of rat_hil/bench/calibration/operator.py (it "
        "reads the angle each twin servo holds and presses the jog keys; it knows nothing "
        "else of the errors), uploads the result and writes the file. Zero error: the angle "
        "the servo turns to when commanded to 0 with the recovered calibration. Scale error: "
        "recovered us/rad over the ideal one, minus 1.",
        "",
        f"Over {len(rows)} seeds x 8 servos = {zero.size} servos:",
        "",
        "| quantity | injected | after calibration | goal (issue 11) |",
        "|---|---|---|---|",
        f"| servo zero, max abs (rad) | {injected.max():.3f} | {zero.max():.4f} | <= 0.02 |",
        f"| servo zero, mean abs (rad) | {injected.mean():.3f} | {zero.mean():.4f} | |",
        f"| direction right | {sum(1 for _, _, errs, _ in rows for e in errs)}"
        f" servos, about half flipped | {dirs}/{zero.size} | always |",
        f"| scale error, max abs | <= 10 % | {100 * scale.max():.2f} % | |",
        f"| range ends vs the twin's stops less {RANGE_MARGIN:.2f} rad, max abs (rad) | "
        f"stops at the servo travel, +-pi/2 | {rng.max():.4f} | |",
        f"| tilt check, good zeros: estimate - true zero error, max abs (rad; {chk.size} "
        f"hips) | | {np.abs(chk).max():.4f} (std {chk.std():.4f}) | |",
        f"| tilt check, good zeros flagged (> {CHECK:.2f} rad) | | {flagged}/{chk.size} | none |",
        *[
            f"| tilt check, hips misjudged by {m:.2f} rad (seeds 1..{a.check_seeds}): "
            f"flagged; estimate - true, max abs (rad) | | {mis_row(m)} | "
            f"{'about half: at the threshold' if abs(m - CHECK) < 1e-9 else 'all'} |"
            for m in sorted({abs(v) for v in MISJUDGE.values()})
        ],
        f"| gyro bias, max abs (rad/s; `--only imu`) | {gyro_bias.max():.4f} | "
        f"{gyro_err.max():.5f} | <= 0.005 |",
        f"| accelerometer bias, max abs (m/s^2) | {col('acc_bias').max():.3f} | "
        f"{col('acc_err').max():.4f} | <= 0.05 |",
        f"| accelerometer scale error, max abs | {100 * col('acc_scale').max():.2f} % | "
        f"{100 * col('acc_scale_err').max():.3f} % | |",
        f"| IMU mounting tilt (deg) | {col('tilt_deg').max():.2f} | "
        f"{col('tilt_err_deg').max():.3f} | <= 0.5 |",
        f"| foot sensor offset, max abs (N; `--only feet`) | {col('foot_offset').max():.3f} | "
        f"{col('foot_offset_err').max():.4f} | |",
        f"| foot sensor gain error, max abs | {100 * col('foot_gain').max():.1f} % | "
        "(not needed for a threshold) | |",
        f"| feet: standing readings, turned back into N with the injected errors, vs the "
        f"robot's weight | | {100 * col('weight_err').max():.2f} % | |",
        "| feet: threshold over the foot's load at the settled start pose | | "
        f"{min(t[0] for t in col_t('threshold_fraction')):.2f}.."
        f"{max(t[1] for t in col_t('threshold_fraction')):.2f} | 0.3 (THRESHOLD_FRACTION) |",
        "",
        "The IMU's values are the IMU model's own (mujoco_twin.ImuSpec: the turn-on bias and "
        "scale of the episode, drawn at every arm as a real part's at every power-up, plus "
        "the injected fixed parts: gyro bias up to 0.05 rad/s, accelerometer bias up to "
        "0.3 m/s^2 and scale up to 3 % per axis, mounting tilt up to 5 deg), read from the "
        "twin after the step (so the bias walk over the step's 12 s, about 0.35 mrad/s for the "
        "gyro, counts as error); `--only imu` is one armed session (calibration/imu.py): the gyro "
        "bias standing (1.5 s settle, 2 s averaged after a stillness check), then six faces "
        "(each 0.5 s settle, 1 s averaged, still and the right way up), in which the scripted "
        "operator has the SITL's test stand (Sitl.hold, SITL-only) hold the trunk still in the "
        "air. The tilt error is the angle between the recovered and the true trunk vertical in "
        "the sensor's axes (the mounting's yaw is not observable from gravity and not "
        "recovered: none is injected). Foot sensors: `--only feet` after the servo step "
        "(lifted 1 s settle + 1 s, standing the same); offset error: the lifted reading minus "
        "the injected offset (the twin's foot sensors have no noise, so it is exact); a foot's "
        "share of the weight depends on how it stands (four feet on a plane are statically "
        "indeterminate: the start pose's 0.02 rad leg noise moved them by up to 23 % in a trial "
        "run), so the gain is checked through their sum, the weight.",
        "",
        f"Seeds run again from the start after a step failed ({len(retried)}): "
        + ("; ".join(f"seed {k}: {why}" for k, why in retried) or "none")
        + ". The failures "
        "seen while this was written were the firmware's watchdog (15 ticks) tripping on a "
        "loaded machine (the SITL and the host share one Python process here); a seed's "
        "result is its last, complete run.",
        "",
        "Per seed (max over its 8 servos; key presses of the whole procedure; wall time of "
        "the seed including its policy runs):",
        "",
        "| seed | max abs zero error (rad) | max abs scale error | directions right | range "
        "error (rad) | tilt check error (rad) | key presses | gyro bias error (rad/s) | accel "
        "bias error (m/s^2) | tilt error (deg) | foot offset error (N) | s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for seed, presses, errs, secs in rows:
        e0 = errs[0]
        lines.append(
            f"| {seed} | {max(abs(e['zero_rad']) for e in errs):.4f} | "
            f"{100 * max(abs(e['scale_err']) for e in errs):.2f} % | "
            f"{sum(e['direction_ok'] for e in errs)}/8 | "
            f"{max(e['range_err'] for e in errs):.4f} | "
            f"{max(abs(e.get('check_err', 0.0)) for e in errs):.4f} | {presses} | "
            f"{e0['gyro_err']:.5f} | {e0['acc_err']:.4f} | {e0['tilt_err_deg']:.3f} | "
            f"{e0['foot_offset_err']:.4f} | {secs:.0f} |"
        )
    lines += [
        "",
        "The zero is a whole microsecond (about 2 mrad at 500 us/rad) and the operator stops "
        "within half a fine step (1 us), so the zero error is bounded by pulse quantisation. "
        "Range: the robot lifted (the SITL's test stand), each servo jogged through a table "
        "of its own (its fitted zero and direction over the firmware's 400..2600 us) until "
        "the scripted operator sees the joint's angle stop following (a coarse step moving it "
        "by less than a quarter of the first) and back until it moves again; the range is "
        f"{RANGE_MARGIN} rad inside, at most +-pi/2. The default twin has no joint stop inside "
        "a servo's travel, so the stops found are the travel's ends (+-pi/2 of the joint, "
        "where the twin clips the command): the expected range is those, turned into the "
        "recovered calibration's angles through the injected errors, less the margin "
        "(tests/test_calibrate_servo_range.py adds stops inside the travel). Tilt check "
        "(calibration/refine.py): standing, each hip swung +-0.3 rad about its jogged zero, "
        "the accelerometer's tilt difference fitted to the twin's prediction (TWIN_TILT); "
        "error: its estimate of the hip's zero error minus the true one. Its scatter is about "
        "ten times the jog's own error, so it checks the jog and does not refine it: it flags "
        f"a hip estimated more than {CHECK} rad off. The careless operator (MISJUDGE, seeds "
        f"1..{a.check_seeds}, a second calibration after the other steps) sees the hips' "
        "reference poses "
        + ", ".join(f"servo {k} {v:+.2f} rad" for k, v in MISJUDGE.items())
        + " off. "
        "What this does not show: a human's accuracy at matching a reference pose by eye, "
        "and the servo's behaviour under load (the operator reads the servo's own set point, "
        "as of a robot on its stand).",
        "",
        f"## The shipped plane policy in the miscalibrated SITL ({a.episodes} episodes each)",
        "",
        "Episodes seeded 0..N-1 (start pose noise 0.02 rad, as RatEnv's default); the "
        "reference row is the SITL without injected errors. *default tables*: the firmware "
        "as it boots (default servo table, identity IMU calibration, the port's contact bits, "
        "which on a miscalibrated SITL come from the foot sensors' wrong readings); "
        "*calibrated*: after `calibrate --only servos` (zero, direction, scale and the jogged "
        "safe range, which the safety filter then clamps to), `--only imu` and `--only feet`, "
        "all three uploaded.",
        "",
        "| seed | calibration | mean forward distance (m) | min..max (m) | success |",
        "|---|---|---|---|---|",
        f"| none | (no errors) | {_policy_cells(reference)} |",
    ]
    for seed, before, after in policy_rows:
        lines.append(f"| {seed} | default tables | {_policy_cells(before)} |")
        lines.append(f"| {seed} | calibrated | {_policy_cells(after)} |")
    if policy_rows:
        before = [e for _, b, _ in policy_rows for e in b]
        after = [e for _, _, c in policy_rows for e in c]
        lines.append(f"| all | default tables | {_policy_cells(before)} |")
        lines.append(f"| all | calibrated | {_policy_cells(after)} |")
    return "\n".join(lines) + "\n"
