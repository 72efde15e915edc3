"""A scripted operator for the calibration procedures (a test helper, not part of rat-hil).

It "looks at the leg" by reading the twin's truth, the angle each servo is holding (the
slewed set point of the twin's servo, not the loaded joint: a robot on its stand), and
presses keys as a careful human would: one coarse step to see which way the servo turns,
coarse steps while far, fine steps when near, "ok" within half a fine step. It has no other
knowledge of the injected errors.

For the STOP poses (the servo's range) it watches the leg itself, the joint's angle
(Twin.servo_positions, what a human sees): coarse steps in the pose's sense while a step
moves the leg by at least FOLLOW_FRACTION of what the first one did, then fine steps back
until one moves it by half a fine step's worth: ok. On the twin the leg stops following where
the servo's set point does, at the servo's travel end (+-pi/2: the twin clips the command);
no joint of the default ("legacy") legs has a stop inside it (the hips' are at +-1.75 rad, the
reels' at +-1.92).

It "places the robot" (IMU faces, feet lifted, standing) with the SITL's own test stand,
Sitl.hold (SITL-only, no firmware has it): the trunk held still in the air at the
placement's orientation, or back on its feet.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from calibration.operator import Placement, Pose
from calibration.servos import COARSE_STEP, FINE_STEP, OK
from rat_hil.sim.sitl import Fixture, Sitl, SitlOptions

#: a coarse step that moves the leg by less than this fraction of the first one: at the stop
FOLLOW_FRACTION = 0.25


class ScriptedOperator:
    def __init__(
        self,
        truth: Callable[[], np.ndarray],
        answers: Iterable[bool] = (True, True),
        sitl: Any = None,
        misplace: dict[str, Placement] | None = None,
        leg: Callable[[], np.ndarray] | None = None,
        misjudge: dict[int, float] | None = None,
    ) -> None:
        """sitl: the bridge whose test stand places the robot; misplace: placements done as
        another one (a careless operator: e.g. {"lifted": STANDING}); leg: the joint angles
        watched at the STOP poses (default: sitl's twin's); misjudge: servo -> rad by which
        this operator sees that servo's reference poses wrongly (a leg judged vertical that
        is not)."""
        self.truth = truth
        self.misjudge = misjudge or {}
        self.leg = leg if leg is not None or sitl is None else sitl.twin.servo_positions
        self._stop: dict[tuple[int, str], dict[str, Any]] = {}
        self.answers = list(answers)
        self.sitl = sitl
        self.misplace = misplace or {}
        self.placed: list[str] = []
        self.questions: list[str] = []
        self.said: list[str] = []
        self.presses = 0
        self._gain: dict[int, float] = {}  # servo -> rad per "++" (signed)
        self._last_fine: dict[int, str] = {}  # servo -> its last fine key at this pose
        self._probe: tuple[int, float] | None = None

    def say(self, text: str) -> None:
        self.said.append(text)

    def confirm(self, question: str, idle: Callable[[float], None]) -> bool:
        self.questions.append(question)
        return self.answers.pop(0)

    def key(self, servo: int, name: str, pose: Pose, idle: Callable[[float], None]) -> str:
        if pose.stop:
            return self._stop_key(servo, pose)
        q = float(self.truth()[servo])
        if servo not in self._gain:
            if self._probe is None or self._probe[0] != servo:
                self._probe = (servo, q)
                return self._press("++")  # which way does it turn?
            dq = q - self._probe[1]
            if abs(dq) < 1e-4:  # not moving (at a stop): see once more
                self._probe = None
                return self._press("--")
            self._gain[servo] = dq
            self._probe = None
        fine = self._gain[servo] * FINE_STEP / COARSE_STEP  # rad per "+"
        target = pose.angle_rad + self.misjudge.get(servo, 0.0)
        steps = (target - q) / fine  # signed, in "+" presses
        if abs(steps) >= COARSE_STEP / FINE_STEP:
            return self._press("++" if steps > 0 else "--")
        if abs(steps) >= 0.5:
            key = "+" if steps > 0 else "-"
            # a fine step finer than the pulse's 1 us (a table of fewer than 800 us per pi/2)
            # cannot always land within half of it: back and forth, it is as near as it gets
            if self._last_fine.get(servo) == {"+": "-", "-": "+"}[key]:
                self._last_fine.pop(servo)
                return OK
            self._last_fine[servo] = key
            return self._press(key)
        self._last_fine.pop(servo, None)
        return OK

    def _stop_key(self, servo: int, pose: Pose) -> str:
        if self.leg is None:
            raise RuntimeError("this ScriptedOperator has no leg to watch for the STOP poses")
        q = float(self.leg()[servo])
        st = self._stop.get((servo, pose.name))
        if st is None:  # which way does it turn?
            self._stop[(servo, pose.name)] = {"q": q, "phase": "probe"}
            return self._press("++")
        dq, st["q"] = q - st["q"], q
        if st["phase"] == "probe":
            if abs(dq) < 1e-4:  # not moving on the first step: already at that stop
                st["phase"], st["step"], st["out"] = "back", 0.0, "++"
                return self._press("-")
            st["out"] = "++" if dq * pose.stop > 0 else "--"
            st["step"], st["phase"] = abs(dq), "out"
            return self._press(st["out"])
        back = "-" if st["out"] == "++" else "+"
        if st["phase"] == "out":
            if dq * pose.stop >= FOLLOW_FRACTION * st["step"]:
                return self._press(st["out"])  # still following
            st["phase"] = "back"
            return self._press(back)
        if abs(dq) >= 0.5 * st["step"] * FINE_STEP / COARSE_STEP:
            return OK  # it moves again: just inside the stop
        return self._press(back)

    def place(self, placement: Placement, idle: Callable[[float], None]) -> None:
        if self.sitl is None:
            raise RuntimeError("this ScriptedOperator has no SITL to place the robot with")
        self.placed.append(placement.name)
        p = self.misplace.get(placement.name, placement)
        self.sitl.hold(Fixture.facing(p.up) if p.lifted else None)

    def _press(self, key: str) -> str:
        self.presses += 1
        return key


@contextlib.contextmanager
def sitl_in_thread(bridge: type = Sitl, **options: Any) -> Iterator[tuple[Any, str, list[dict]]]:
    """The SITL (or, bridge=rat_hil.sim.hitl.Hitl, the HITL) in this process (its twin is the
    truth the operator looks at), on its pty."""
    events: list[dict] = []
    sitl = bridge(SitlOptions(terrain="plane", **options), on_event=events.append)
    path = sitl.open_pty()
    thread = threading.Thread(target=sitl.run, daemon=True)
    thread.start()
    try:
        yield sitl, path, events
    finally:
        sitl.stop()
        thread.join(10)
        sitl.close()


# ---- docs/results/calibration.md ---------------------------------------------------------------
#: a seed whose procedure fails (exit code) is run again from the start, at most this often
SEED_TRIES = 3
#: the results' careless operator: hips whose reference poses it sees this far off (rad)
MISJUDGE = {0: 0.05, 2: -0.08, 4: 0.08, 6: -0.15}


def calibrate_in_sitl(
    sitl: Sitl, path: str, out: str, misjudge: dict[int, float] | None = None, ranges: bool = True
) -> tuple[int, dict[int, dict[str, Any]]]:
    """`rat-hil calibrate --only servos --json` on this SITL with the scripted operator
    (misjudge: ScriptedOperator's; ranges=False: with --no-range). Returns the key presses and
    each hip's tilt check (the JSON's: zero_error_rad, diff_rad, flagged)."""
    import io
    import json

    from rat_hil.cli import calibrate as cli
    from rat_hil.cli.main import build_parser

    argv = ["calibrate", "--port", path, "--robot-id", "0", "--out", out, "--json"]
    args = build_parser().parse_args(argv + ([] if ranges else ["--no-range"]))
    op = ScriptedOperator(sitl.twin.servo_setpoints, sitl=sitl, misjudge=misjudge)
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = cli.main(args, operator=op)
    if rc != cli.EXIT_OK:
        raise RuntimeError(f"calibrate exited {rc}")
    checks = {
        s["servo"]: s["tilt_check"] for s in json.loads(buf.getvalue())["servos"] if s["tilt_check"]
    }
    return op.presses, checks


def imu_in_sitl(sitl: Sitl, path: str, out: str) -> dict[str, float]:
    """`rat-hil calibrate --only imu` here: its errors against the IMU model (imu_errors)."""
    from calibration.file import load
    from rat_hil.cli import calibrate as cli
    from rat_hil.cli.main import build_parser

    args = build_parser().parse_args(
        ["calibrate", "--port", path, "--robot-id", "0", "--only", "imu", "--out", out]
    )
    rc = cli.main(args, operator=ScriptedOperator(sitl.twin.servo_setpoints, sitl=sitl))
    if rc != cli.EXIT_OK:
        raise RuntimeError(f"calibrate --only imu exited {rc}")
    return imu_errors(sitl, load(out).imu)


def imu_errors(sitl: Sitl, imu: Any) -> dict[str, float]:
    """Recovered vs the IMU model's own values after the run (its turn-on draws of this
    episode plus the injected fixed parts, the bias walk included): max abs per axis."""
    from calibration.imu import quat_matrix

    model = sitl.twin.imu
    mount = model.spec.mount_matrix()  # sensor axes in the trunk (site) frame
    up_true, up_got = mount[2, :], quat_matrix(imu.mounting)[2, :]  # trunk z in sensor axes
    tilt = float(np.degrees(np.arccos(np.clip(up_true @ up_got, -1.0, 1.0))))
    return {
        "gyro_err": float(np.abs(np.array(imu.gyro_bias) - model.bias[3:]).max()),
        "gyro_bias": float(np.abs(model.bias[3:]).max()),
        "acc_err": float(np.abs(np.array(imu.accel_offset) - model.bias[:3]).max()),
        "acc_bias": float(np.abs(model.bias[:3]).max()),
        "acc_scale_err": float(np.abs(np.array(imu.accel_scale) - 1.0 - model.scale[:3]).max()),
        "acc_scale": float(np.abs(model.scale[:3]).max()),
        "tilt_err_deg": tilt,
        "tilt_deg": float(np.degrees(np.arccos(np.clip(mount[2, 2], -1.0, 1.0)))),
    }


def feet_in_sitl(sitl: Sitl, path: str, out: str) -> dict[str, float]:
    """`rat-hil calibrate --only feet` here: the unloaded reading against the injected
    offset, and the threshold in true newtons as a fraction of the foot's standing load."""
    from calibration.file import load
    from rat_hil.cli import calibrate as cli
    from rat_hil.cli.main import build_parser

    args = build_parser().parse_args(
        ["calibrate", "--port", path, "--robot-id", "0", "--only", "feet", "--out", out]
    )
    rc = cli.main(args, operator=ScriptedOperator(sitl.twin.servo_setpoints, sitl=sitl))
    if rc != cli.EXIT_OK:
        raise RuntimeError(f"calibrate --only feet exited {rc}")
    import mujoco_twin

    e = sitl.foot_errors
    assert e is not None
    feet = load(out).feet
    offset, gain = np.asarray(e.offset_n), np.asarray(e.gain)
    lifted, loaded = np.array(feet.unloaded), np.array(feet.loaded)
    twin = mujoco_twin.Twin("plane")
    standing = twin.read_sample().foot_force  # the settled start pose
    th = (np.array(feet.threshold) - offset) / gain / standing  # of that standing load
    weight = float(twin.model.body_subtreemass[twin.model.jnt_bodyid[0]] * 9.81)
    return {
        "foot_offset": float(np.abs(offset).max()),
        "foot_gain": float(np.abs(gain - 1).max()),
        "foot_offset_err": float(np.abs(lifted - offset).max()),
        "weight_err": float(abs(((loaded - offset) / gain).sum() / weight - 1.0)),
        "threshold_fraction": (float(th.min()), float(th.max())),
    }


def ideal_servos(seed: int) -> Any:
    """The servo calibration that undoes `--miscalibrate seed`'s servo errors (a Calibration
    of robot 0): for tests of the steps that want calibrated servos (the feet stand on them)."""
    import math

    from calibration.file import Calibration, ServoCalibration
    from rat_hil.sim.sitl import ServoErrors

    rows = []
    for ideal in ServoErrors.draw(seed).ideal_calibration():
        c, d, per_rad = ideal["neutral_us"], int(ideal["direction"]), ideal["us_per_rad"]
        ends = sorted(c + d * per_rad * q for q in (-math.pi / 2, math.pi / 2))
        rows.append(
            ServoCalibration(
                neutral_us=c,
                direction=d,
                us_per_rad=per_rad,
                min_rad=-math.pi / 2,
                max_rad=math.pi / 2,
                min_us=max(400, math.floor(ends[0])),
                max_us=min(2600, math.ceil(ends[1])),
            )
        )
    return Calibration(robot_id=0, servos=tuple(rows))


def upload_ideal_servos(path: str, seed: int) -> Any:
    from calibration.upload import upload
    from rat_hil.robot.link import LinkRobot

    cal = ideal_servos(seed)
    with LinkRobot(path) as robot:
        upload(robot, cal)
    return cal


def servo_errors(
    seed: int, cal: Any, stops: list[tuple[float, float]] | None = None
) -> list[dict[str, float]]:
    """Recovered vs injected, per servo: zero (rad at a commanded 0), direction, scale, and
    (stops: joint_stops of the twin) the range's ends against range_truth."""
    from rat_hil.protocol import DEFAULT_SERVO_CALIBRATION
    from rat_hil.sim.sitl import ServoErrors

    errors = ServoErrors.draw(seed)
    centre, k0 = DEFAULT_SERVO_CALIBRATION[0], DEFAULT_SERVO_CALIBRATION[1]
    ideal = errors.ideal_calibration()
    out = []
    for k, s in enumerate(cal.servos):
        d, sc, z = errors.direction[k], errors.scale[k], errors.zero_rad[k]
        out.append(
            {
                "zero_rad": d * sc * (s.neutral_us - centre) / k0 + z,
                "injected_zero_rad": z,
                "direction_ok": s.direction == d,
                "scale_err": s.us_per_rad / ideal[k]["us_per_rad"] - 1.0,
            }
        )
    if stops is not None:
        for e, s, want in zip(out, cal.servos, range_truth(seed, cal, stops), strict=True):
            e["range_err"] = max(abs(s.min_rad - want[0]), abs(s.max_rad - want[1]))
            e["range"] = (s.min_rad, s.max_rad)
    return out


def joint_stops(twin: Any) -> list[tuple[float, float]]:
    """Per servo, the joint angles (rad, the twin's servo frame) where its leg stops following:
    the servo's travel (+-pi/2, the twin clips the command) within the joint's range."""
    from mujoco_twin.names import SERVO_LIMIT_RAD

    m = twin.model
    out = []
    for q in twin._servo_qadr:  # noqa: SLF001 - the test's view of the twin's truth
        j = int(np.nonzero(m.jnt_qposadr == q)[0][0])
        lo, hi = (float(x) for x in m.jnt_range[j])
        out.append((max(lo, -SERVO_LIMIT_RAD), min(hi, SERVO_LIMIT_RAD)))
    return out


def range_truth(
    seed: int | None, cal: Any, stops: list[tuple[float, float]]
) -> list[tuple[float, float]]:
    """The range the STOP poses should give (RANGE_MARGIN_RAD inside the stops, at most
    +-pi/2), in the angles of the recovered calibration `cal`: each joint stop turned into the
    pulse the miscalibrated servo needs for it (the firmware's 400..2600 us at most)."""
    from calibration.servos import ABS_MAX_US, ABS_MIN_US, HALF_PI_F32, RANGE_MARGIN_RAD
    from rat_hil.protocol import DEFAULT_SERVO_CALIBRATION
    from rat_hil.sim.sitl import ServoErrors

    centre, k0 = DEFAULT_SERVO_CALIBRATION[0], DEFAULT_SERVO_CALIBRATION[1]
    e = ServoErrors.draw(seed) if seed is not None else None
    out = []
    for k, s in enumerate(cal.servos):
        d, sc, z = (e.direction[k], e.scale[k], e.zero_rad[k]) if e else (1, 1.0, 0.0)
        pulses = [
            min(ABS_MAX_US, max(ABS_MIN_US, centre + k0 * (q - z) / (d * sc))) for q in stops[k]
        ]
        q = sorted((p - s.neutral_us) / (s.direction * s.us_per_rad) for p in pulses)
        out.append(
            (max(-HALF_PI_F32, q[0] + RANGE_MARGIN_RAD), min(HALF_PI_F32, q[1] - RANGE_MARGIN_RAD))
        )
    return out


def policy_episodes(path: str, episodes: int) -> list[Any]:
    from rat_hil.policy.runtime import OnnxPolicy
    from rat_hil.robot.link import LinkRobot
    from rat_hil.sim.env import RatEnv
    from rat_hil.sim.runner import run_episode

    policy = OnnxPolicy(Path(__file__).resolve().parents[1] / "rat_hil/policies/plane.onnx")
    env = RatEnv(robot=LinkRobot(path).connect())
    try:
        return [run_episode(env, policy, seed) for seed in range(episodes)]
    finally:
        env.close()


def main() -> None:
    import argparse
    import tempfile
    import time

    from calibration.file import load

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
        default=Path("docs/results/calibration.md"),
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
    a = p.parse_args()
    if a.servo_range:
        with tempfile.TemporaryDirectory() as tmp:
            rows, retried = range_rows(range(1, a.seeds + 1), a.check_seeds, tmp)
        section = range_report(rows, retried, a)
        marks = (RANGE_BEGIN, RANGE_END)
        a.out.write_text(with_section(a.out.read_text() if a.out.exists() else "", section, marks))
        print(f"wrote the servo range section of {a.out}")
        return
    if a.feet:
        with tempfile.TemporaryDirectory() as tmp:
            section = feet_report(feet_rows(range(1, a.seeds + 1), a.episodes, a.clusters, tmp), a)
        marks = (FEET_BEGIN, FEET_END)
        a.out.write_text(with_section(a.out.read_text() if a.out.exists() else "", section, marks))
        print(f"wrote the foot contacts section of {a.out}")
        return
    if a.estimator:
        with tempfile.TemporaryDirectory() as tmp:
            section = estimator_report(
                estimator_rows(range(1, a.seeds + 1), a.episodes, a.clusters, tmp), a
            )
        a.out.write_text(with_section(a.out.read_text() if a.out.exists() else "", section))
        print(f"wrote the estimator section of {a.out}")
        return
    rows, policy_rows = [], []
    retried: list[tuple[int, str]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(1, a.seeds + 1):
            t0 = time.monotonic()
            runs = seed <= a.policy_seeds
            for attempt in range(1, SEED_TRIES + 1):
                try:
                    with sitl_in_thread(miscalibrate=seed, reset_noise=0.02) as (sitl, path, _):
                        before = policy_episodes(path, a.episodes) if runs else []
                        out = f"{tmp}/cal-{seed}.toml"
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
                    break
                except RuntimeError as exc:  # a step's exit code or a LinkError: on a loaded
                    # machine the firmware's watchdog (15 ticks) can trip while descheduled
                    if attempt == SEED_TRIES:
                        raise
                    retried.append((seed, str(exc)))
                    print(f"seed {seed}: {exc}; again", flush=True)
            errs = servo_errors(seed, load(out), stops)
            for k, c in checks.items():
                errs[k]["check_err"] = c["zero_error_rad"] - errs[k]["zero_rad"]
                errs[k]["flagged"] = c["flagged"]
            if misjudged is not None:
                for k, c in misjudged[1].items():
                    errs[k]["mis"] = (
                        misjudged[0][k]["zero_rad"],
                        c["zero_error_rad"],
                        c["flagged"],
                    )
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
    kept = a.out.read_text() if a.out.exists() else ""  # the other sections stay
    marks = (RANGE_BEGIN, RANGE_END)
    text = with_section(report(rows, policy_rows, reference, a, retried), _section(kept))
    text = with_section(text, _section(kept, marks), marks)
    feet = (FEET_BEGIN, FEET_END)
    a.out.write_text(with_section(text, _section(kept, feet), feet))
    print(f"wrote {a.out}")


def _policy_cells(eps: list[Any]) -> str:
    dist = np.array([e.forward_distance_m for e in eps])
    ok = sum(e.success for e in eps)
    return f"{dist.mean():.3f} | {dist.min():.3f}..{dist.max():.3f} | {ok}/{len(eps)}"


def report(
    rows: list, policy_rows: list, reference: list, a: Any, retried: list[tuple[int, str]] = ()
) -> str:  # type: ignore[assignment]
    import datetime as _dt
    import os
    import platform

    import rat_hil
    from mujoco_twin import physics_version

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
        "Measured with `python tests/calibration_operator.py --seeds "
        f"{a.seeds} --policy-seeds {a.policy_seeds} --episodes {a.episodes} --check-seeds "
        f"{a.check_seeds}` "
        f"on {_dt.datetime.now(_dt.UTC):%Y-%m-%d} (rat-hil {rat_hil.__version__}, MuJoCo "
        f"{physics_version()}, numpy {np.__version__}, Python {platform.python_version()}, "
        f"{platform.machine()}, {os.cpu_count()} cores). For each seed the SITL's servos "
        "get `rat-hil sitl --miscalibrate SEED`'s errors (zero uniform in +-0.3 rad, direction "
        "flipped with probability 1/2, scale uniform in +-10 %); `rat-hil calibrate --only "
        "servos` then runs with the scripted operator of tests/calibration_operator.py (it "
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


# ---- the estimator without / with the uploaded IMU calibration ---------------------------------
#: marks the section of docs/results/calibration.md that `--estimator` writes (report() keeps it)
EST_BEGIN, EST_END = "<!-- estimator: begin -->", "<!-- estimator: end -->"


class TruthSitl(Sitl):
    """The SITL, recording the twin's exact trunk attitude and velocity at every cluster tick:
    the truth the firmware's estimate (from the IMU model's readings) is compared with."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.exact: list[tuple[np.ndarray, np.ndarray]] = []  # (quat, vel) per cluster tick
        self._exact_lock = threading.Lock()

    def _physics_tick(
        self, enabled: bool, pulse_us: Any, angle_rad: Any = None, in_cluster: bool = False
    ) -> Any:
        sample = super()._physics_tick(enabled, pulse_us, angle_rad, in_cluster)
        if in_cluster:
            with self._exact_lock:
                self.exact.append((np.array(sample.quat, float), np.array(sample.vel, float)))
        return sample

    def take_exact(self) -> list[tuple[np.ndarray, np.ndarray]]:
        with self._exact_lock:
            out, self.exact = self.exact, []
        return out


def estimator_errors(
    sitl: TruthSitl, path: str, seeds: Iterable[int], clusters: int, policy: Any = None
) -> dict[str, float]:
    """Episodes (lockstep, observation mode "estimated") standing (policy None: neutral
    actions) or walking; per cluster the estimated attitude and trunk-frame forward velocity
    against the cluster means of the twin's exact values (the reset cluster, where the
    estimator initialises, left out). RMS tilt error (deg), RMS forward-velocity error
    (m/s), and the mean estimated gyro of a robot standing (rad/s, max abs axis)."""
    from rat_hil.estimation.compare import tilt_error_deg
    from rat_hil.robot.link import LinkRobot
    from rat_hil.sim.env import make_state

    tilt, dv, gyro = [], [], []
    with LinkRobot(path, obs_mode="estimated", lockstep=True) as robot:
        n_step = robot.info.n_step
        for seed in seeds:
            sitl.take_exact()
            cs = robot.reset(seed=seed)
            action = np.zeros(8, np.float32)
            if policy is not None:
                policy.reset()
            states = []
            for _ in range(clusters):
                if policy is not None:
                    action = np.asarray(policy.act(make_state(action, 0.0, cs)), np.float32)
                cs = robot.step(action)
                states.append(cs)
            exact = sitl.take_exact()
            if len(exact) != n_step * (clusters + 1):
                raise RuntimeError(f"{len(exact)} cluster ticks for {clusters + 1} clusters")
            q_true = np.array(
                [
                    np.mean([q for q, _ in exact[k * n_step : (k + 1) * n_step]], 0)
                    for k in range(1, clusters + 1)
                ]
            )
            v_true = np.array(
                [
                    np.mean([v for _, v in exact[k * n_step : (k + 1) * n_step]], 0)
                    for k in range(1, clusters + 1)
                ]
            )
            q_est = np.array([s.quat for s in states], float)
            v_est = np.array([s.vel for s in states], float)
            tilt.append(tilt_error_deg(q_est, q_true))
            dv.append(v_est[:, 0] - v_true[:, 0])
            gyro.append(np.array([s.gyro for s in states], float))
    t, d, g = np.concatenate(tilt), np.concatenate(dv), np.concatenate(gyro)
    return {
        "tilt_rms_deg": float(np.sqrt(np.mean(t * t))),
        "tilt_max_deg": float(t.max()),
        "vel_rmse": float(np.sqrt(np.mean(d * d))),
        "gyro_mean": float(np.abs(g.mean(axis=0)).max()),
    }


@contextlib.contextmanager
def truth_sitl(seed: int) -> Iterator[tuple[TruthSitl, str]]:
    """A miscalibrated SITL; --seed 1000 * seed makes the calibration session's IMU turn-on
    draw reproducible (episodes without a requested seed use --seed + episode)."""
    with sitl_in_thread(TruthSitl, miscalibrate=seed, reset_noise=0.02, seed=1000 * seed) as (
        sitl,
        path,
        _,
    ):
        yield sitl, path


IDENTITY_IMU = {
    "gyro_bias": (0.0,) * 3,
    "acc_offset": (0.0,) * 3,
    "acc_scale": (1.0,) * 3,
    "mounting": (1.0, 0.0, 0.0, 0.0),
}


def estimator_rows(seeds: Iterable[int], episodes: int, clusters: int, tmp: str) -> list[dict]:
    """Per miscalibration seed: the estimator's errors standing and walking (the estimated
    plane policy) without and with `rat-hil calibrate --only imu`'s uploaded calibration
    (servos uploaded with their ideal calibration first, so only the IMU is miscalibrated).

    Two kinds of episode: `new` ones (seeds 100..: the SITL's IMU draws new turn-on offsets
    at every arm, as a part does at every power-up, so only the fixed parts and the mounting
    can be calibrated away) and the `same` one: the seed of the calibration session's own
    episode, so the IMU has the turn-on offsets it had while being calibrated (a robot
    calibrated since its last power-up)."""
    from calibration.file import load
    from rat_hil.link.messages import ImuCalibrationSet
    from rat_hil.policy.runtime import OnnxPolicy
    from rat_hil.robot.link import LinkRobot

    policy = OnnxPolicy(
        Path(__file__).resolve().parents[1] / "rat_hil/policies/estimated/plane.onnx"
    )
    rows = []
    for seed in seeds:
        new = range(100, 100 + episodes)
        with truth_sitl(seed) as (sitl, path):
            upload_ideal_servos(path, seed)
            row: dict[str, Any] = {"seed": seed}

            def measure(when: str, eps: Iterable[int], row: dict[str, Any] = row) -> None:
                eps = list(eps)
                row[f"stand_{when}"] = estimator_errors(sitl, path, eps, clusters)
                row[f"walk_{when}"] = estimator_errors(sitl, path, eps, clusters, policy)

            measure("without_new", new)
            out = f"{tmp}/imu-{seed}.toml"
            row["calib"] = imu_in_sitl(sitl, path, out)  # uploads after the confirmation
            same = sitl.episode_seed
            assert same is not None
            row["hash"] = f"{_firmware_imu_hash(path):08x}"
            assert row["hash"] == f"{_file_imu_hash(load(out)):08x}", "not uploaded"
            measure("with_new", new)
            measure("with_same", [same])
            with LinkRobot(path) as robot:
                robot.imu_calibration(ImuCalibrationSet(**IDENTITY_IMU))
            measure("without_same", [same])
        rows.append(row)
        print(
            f"seed {seed}: "
            + ", ".join(
                f"{k} tilt {v['tilt_rms_deg']:.2f} deg vel {v['vel_rmse']:.3f} m/s gyro "
                f"{v['gyro_mean']:.4f}"
                for k, v in row.items()
                if isinstance(v, dict) and "tilt_rms_deg" in v
            ),
            flush=True,
        )
    return rows


def _firmware_imu_hash(path: str) -> int:
    from rat_hil.robot.link import LinkRobot

    with LinkRobot(path) as robot:
        return int(robot.imu_calibration().imu_calibration_hash)


def _file_imu_hash(cal: Any) -> int:
    from calibration.upload import imu_hash

    return imu_hash(cal.imu)


# ---- the firmware's contact bits without / with the uploaded foot calibration ------------------
#: marks the section of docs/results/calibration.md that `--feet` writes (report() keeps it)
FEET_BEGIN, FEET_END = "<!-- foot contacts: begin -->", "<!-- foot contacts: end -->"


class ContactSitl(Sitl):
    """The SITL, recording the twin's true contact bits (its threshold on the true force) at
    every cluster tick: the truth the firmware's contact bits (from the miscalibrated foot
    readings) are compared with."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.truth: list[np.ndarray] = []  # (4,) bool per cluster tick
        self._truth_lock = threading.Lock()

    def _physics_tick(
        self, enabled: bool, pulse_us: Any, angle_rad: Any = None, in_cluster: bool = False
    ) -> Any:
        sample = super()._physics_tick(enabled, pulse_us, angle_rad, in_cluster)
        if in_cluster:
            contact = np.asarray(sample.contact, bool)
            e = self.foot_errors
            if e is not None:  # the reading undone: the true force (exact to ~1e-16 N)
                force = (np.asarray(sample.foot_force) - np.asarray(e.offset_n)) / np.asarray(
                    e.gain
                )
                contact = force > self.twin.contact_threshold_n
            with self._truth_lock:
                self.truth.append(contact)
        return sample

    def take_truth(self) -> list[np.ndarray]:
        with self._truth_lock:
            out, self.truth = self.truth, []
        return out


def contact_errors(
    sitl: ContactSitl, path: str, seeds: Iterable[int], clusters: int, policy: Any = None
) -> dict[str, float]:
    """Episodes (lockstep, observation mode "mean") standing (policy None: neutral actions)
    or walking; per cluster (the reset cluster included) the firmware's contact bits
    (RAT_CLUSTER_STATE.contacts, the OR over the cluster's ticks) against the OR of the
    twin's true bits over the same ticks. Returns the share of (cluster, foot) bits that
    differ, of clusters with any foot differing, and the clusters counted."""
    from rat_hil.robot.link import LinkRobot
    from rat_hil.sim.env import make_state

    wrong_bits = wrong_clusters = total = 0
    with LinkRobot(path, lockstep=True) as robot:
        n_step = robot.info.n_step
        for seed in seeds:
            sitl.take_truth()
            cs = robot.reset(seed=seed)
            action = np.zeros(8, np.float32)
            if policy is not None:
                policy.reset()
            states = [cs]
            for _ in range(clusters):
                if policy is not None:
                    action = np.asarray(policy.act(make_state(action, 0.0, cs)), np.float32)
                cs = robot.step(action)
                states.append(cs)
            truth = sitl.take_truth()
            if len(truth) != n_step * (clusters + 1):
                raise RuntimeError(f"{len(truth)} cluster ticks for {clusters + 1} clusters")
            for k, st in enumerate(states):
                want = np.any(truth[k * n_step : (k + 1) * n_step], axis=0)
                diff = np.asarray(st.contact, bool) != want
                wrong_bits += int(diff.sum())
                wrong_clusters += int(diff.any())
                total += 1
    return {"bits": wrong_bits / (4 * total), "clusters": wrong_clusters / total, "n": float(total)}


def feet_rows(seeds: Iterable[int], episodes: int, clusters: int, tmp: str) -> list[dict]:
    """Per miscalibration seed (servos uploaded with their ideal calibration first, so only
    the foot sensors are miscalibrated): contact_errors standing and walking (the plane
    policy) without a foot calibration, then `rat-hil calibrate --only feet` (scripted
    operator; uploads), the same episodes again."""
    from rat_hil.policy.runtime import OnnxPolicy

    policy = OnnxPolicy(Path(__file__).resolve().parents[1] / "rat_hil/policies/plane.onnx")
    rows = []
    for seed in seeds:
        for attempt in range(1, SEED_TRIES + 1):
            try:
                row = feet_row(seed, episodes, clusters, tmp, policy)
                break
            except RuntimeError as exc:  # a LinkError: the watchdog on a loaded machine
                if attempt == SEED_TRIES:
                    raise
                print(f"seed {seed}: {exc}; again", flush=True)
        rows.append(row)
        print(
            f"seed {seed}: "
            + ", ".join(
                f"{k} bits {v['bits']:.3f} clusters {v['clusters']:.3f}"
                for k, v in row.items()
                if isinstance(v, dict) and "bits" in v
            ),
            flush=True,
        )
    return rows


def feet_row(seed: int, episodes: int, clusters: int, tmp: str, policy: Any) -> dict[str, Any]:
    """One seed of feet_rows."""
    eps = list(range(100, 100 + episodes))
    with sitl_in_thread(ContactSitl, miscalibrate=seed, reset_noise=0.02) as (sitl, path, _):
        upload_ideal_servos(path, seed)
        assert sitl.foot_errors is not None
        row: dict[str, Any] = {
            "seed": seed,
            "feet_offset": sitl.foot_errors.offset_n,
            "offset_max": max(sitl.foot_errors.offset_n),
        }
        for when in ("without", "with"):
            if when == "with":
                row["calib"] = feet_in_sitl(sitl, path, f"{tmp}/feet-{seed}.toml")
                row["hash"] = f"{_firmware_feet_hash(path):08x}"
            row[f"stand_{when}"] = contact_errors(sitl, path, eps, clusters)
            row[f"walk_{when}"] = contact_errors(sitl, path, eps, clusters, policy)
    return row


def _firmware_feet_hash(path: str) -> int:
    from rat_hil.robot.link import LinkRobot

    with LinkRobot(path) as robot:
        return int(robot.foot_calibration().foot_calibration_hash)


def feet_report(rows: list[dict], a: Any) -> str:
    import datetime as _dt
    import os
    import platform

    import rat_hil
    from mujoco_twin import DEFAULT_CONTACT_THRESHOLD, physics_version

    def cells(key: str) -> str:
        b = np.array([r[key]["bits"] for r in rows])
        c = np.array([r[key]["clusters"] for r in rows])
        return f"{100 * b.mean():.1f} % ({100 * b.max():.1f}) | {100 * c.mean():.1f} %"

    wrong = sum(max(r["feet_offset"]) > DEFAULT_CONTACT_THRESHOLD for r in rows)
    worst_with = max(r["walk_with"]["bits"] for r in rows)
    worse = sum(r["walk_with"]["bits"] > r["walk_without"]["bits"] for r in rows)
    lines = [
        FEET_BEGIN,
        "## Foot contacts without and with the uploaded foot calibration",
        "",
        f"Measured with `python tests/calibration_operator.py --feet --seeds {a.seeds} "
        f"--episodes {a.episodes} --clusters {a.clusters}` on "
        f"{_dt.datetime.now(_dt.UTC):%Y-%m-%d} (rat-hil {rat_hil.__version__}, MuJoCo "
        f"{physics_version()}, numpy {np.__version__}, Python {platform.python_version()}, "
        f"{platform.machine()}, {os.cpu_count()} cores, shared with a training job). Per "
        f"miscalibration seed 1..{a.seeds}: the servos get their ideal calibration (so only the "
        "foot sensors are miscalibrated: offset up to 0.1 N, gain up to 20 %); the SITL's port "
        "gives the firmware an uncalibrated board's contact bits, reading > "
        f"{DEFAULT_CONTACT_THRESHOLD} N (the twin's own threshold, which its truth applies to "
        f"the true force). {a.episodes} episodes (seeds 100..) of {a.clusters} clusters "
        f"({a.clusters * 5 / 60:.0f} s, lockstep, observation mode mean) standing (neutral "
        "actions) and walking (rat_hil/policies/plane.onnx); every cluster's contact bits as "
        "the firmware reports them (RAT_CLUSTER_STATE.contacts, OR over the cluster) against "
        "the OR of the twin's true bits over the same ticks (ContactSitl; the reset cluster "
        "included). Then `rat-hil calibrate --only feet` runs (scripted operator), uploads "
        "(RAT_CALIB_FEET_SET; the firmware's RAT_CALIB_FEET hash checked against the file's) "
        "and the same episodes run again: the firmware's bits are then reading > its "
        "threshold, 0.3 of the way from the lifted to the standing reading.",
        "",
        "Share of (cluster, foot) bits that differ from the truth, mean over the seeds (max) | "
        "share of clusters with any foot wrong:",
        "",
        "| | standing without: bits | clusters | standing with: bits | clusters | walking "
        "without: bits | clusters | walking with: bits | clusters |",
        "|---|---|---|---|---|---|---|---|---|",
        f"| all seeds | {cells('stand_without')} | {cells('stand_with')} | "
        f"{cells('walk_without')} | {cells('walk_with')} |",
        "",
        f"Standing, every foot carries its load: no bit is wrong either way. Walking without "
        f"the calibration, the {wrong} seeds with a foot offset above "
        f'{DEFAULT_CONTACT_THRESHOLD} N are wrong (that foot reads "on the ground" all '
        "through its swing); a negative offset or a low gain only delays a touch-down by a tick "
        "or two, which the cluster's OR hides. With it every seed is at most "
        f"{100 * worst_with:.1f} % of the bits; on {worse} seeds that were (nearly) right "
        "without, it adds up to that: the calibrated threshold is higher than the truth's "
        "(about 0.3 of a foot's standing load, in true newtons), so a light, brief touch "
        "between the two within a cluster is the calibrated firmware's remaining "
        "disagreement.",
        "",
        "Per seed (share of bits wrong, walking without / with; the largest injected offset):",
        "",
        "| seed | largest offset (N) | walking without | walking with | standing without | "
        "standing with | foot hash |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['seed']} | {r['offset_max']:+.3f} | "
            f"{100 * r['walk_without']['bits']:.1f} % | "
            f"{100 * r['walk_with']['bits']:.1f} % | "
            f"{100 * r['stand_without']['bits']:.1f} % | "
            f"{100 * r['stand_with']['bits']:.1f} % | {r['hash']} |"
        )
    lines.append(FEET_END)
    return "\n".join(lines)


#: marks the section of docs/results/calibration.md that `--servo-range` writes
RANGE_BEGIN, RANGE_END = "<!-- servo range: begin -->", "<!-- servo range: end -->"


def _section(text: str, marks: tuple[str, str] = (EST_BEGIN, EST_END)) -> str:
    """The section between `marks` of a results file ("" if none; default the estimator's)."""
    if marks[0] not in text or marks[1] not in text:
        return ""
    return text[text.index(marks[0]) : text.index(marks[1]) + len(marks[1])]


def with_section(text: str, section: str, marks: tuple[str, str] = (EST_BEGIN, EST_END)) -> str:
    """text with its section between `marks` replaced by (or, without one, followed by)
    section."""
    old = _section(text, marks)
    if not section:
        return text
    if old:
        return text.replace(old, section)
    return text.rstrip("\n") + "\n\n" + section + "\n"


def range_rows(seeds: Iterable[int], check_seeds: int, tmp: str) -> tuple[list, list]:
    """Per miscalibration seed: `rat-hil calibrate --only servos` (scripted operator) and its
    errors (servo_errors with the twin's stops, the tilt check's against the truth), and for
    seeds <= check_seeds a second calibration by the careless operator (MISJUDGE)."""
    from calibration.file import load

    rows, retried = [], []
    for seed in seeds:
        for attempt in range(1, SEED_TRIES + 1):
            try:
                with sitl_in_thread(miscalibrate=seed, reset_noise=0.02) as (sitl, path, _):
                    out = f"{tmp}/cal-{seed}.toml"
                    presses, checks = calibrate_in_sitl(sitl, path, out)
                    stops = joint_stops(sitl.twin)
                misjudged = None
                if seed <= check_seeds:  # a robot of its own: from the default table
                    with sitl_in_thread(miscalibrate=seed, reset_noise=0.02) as (sitl, path, _):
                        mis = f"{tmp}/mis-{seed}.toml"
                        _, mis_checks = calibrate_in_sitl(sitl, path, mis, MISJUDGE)
                    misjudged = (servo_errors(seed, load(mis)), mis_checks)
                break
            except RuntimeError as exc:  # as main(): the watchdog on a loaded machine
                if attempt == SEED_TRIES:
                    raise
                retried.append((seed, str(exc)))
                print(f"seed {seed}: {exc}; again", flush=True)
        errs = servo_errors(seed, load(out), stops)
        for k, c in checks.items():
            errs[k]["check_err"] = c["zero_error_rad"] - errs[k]["zero_rad"]
            errs[k]["check"] = c["zero_error_rad"]
            errs[k]["flagged"] = c["flagged"]
        if misjudged is not None:
            for k, c in misjudged[1].items():
                errs[k]["mis"] = (misjudged[0][k]["zero_rad"], c["zero_error_rad"], c["flagged"])
        rows.append((seed, presses, errs))
        print(
            f"seed {seed}: range err {max(e['range_err'] for e in errs):.4f} rad, tilt "
            f"check err {max(abs(e.get('check_err', 0)) for e in errs):.4f} rad",
            flush=True,
        )
    return rows, retried


def range_report(rows: list, retried: list, a: Any) -> str:
    import datetime as _dt
    import os
    import platform

    import rat_hil
    from calibration.refine import CHECK_RAD, DELTA_RAD
    from calibration.servos import RANGE_MARGIN_RAD
    from mujoco_twin import physics_version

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
        f"Measured with `python tests/calibration_operator.py --servo-range --seeds {a.seeds} "
        f"--check-seeds {a.check_seeds}` on {_dt.datetime.now(_dt.UTC):%Y-%m-%d} (rat-hil "
        f"{rat_hil.__version__}, MuJoCo {physics_version()}, numpy {np.__version__}, Python "
        f"{platform.python_version()}, {platform.machine()}, {os.cpu_count()} cores, shared "
        f"with other jobs). Per miscalibration seed 1..{a.seeds} (`--miscalibrate SEED`, "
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
        "(tests/calibration_operator.py range_truth; tests/test_calibrate_servo_range.py "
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


def estimator_report(rows: list[dict], a: Any) -> str:
    import datetime as _dt
    import os
    import platform

    import rat_hil
    from mujoco_twin import physics_version

    def cells(key: str) -> str:
        e = [r[key] for r in rows]
        t = np.array([x["tilt_rms_deg"] for x in e])
        v = np.array([x["vel_rmse"] for x in e])
        return f"{t.mean():.2f} ({t.min():.2f}..{t.max():.2f}) | {v.mean():.3f}"

    def gyro(key: str) -> str:
        g = np.array([r[key]["gyro_mean"] for r in rows])
        return f"{g.mean():.4f} ({g.max():.4f})"

    lines = [
        EST_BEGIN,
        "## The estimator without and with the uploaded IMU calibration",
        "",
        f"Measured with `python tests/calibration_operator.py --estimator --seeds {a.seeds} "
        f"--episodes {a.episodes} --clusters {a.clusters}` on "
        f"{_dt.datetime.now(_dt.UTC):%Y-%m-%d} (rat-hil {rat_hil.__version__}, MuJoCo "
        f"{physics_version()}, numpy {np.__version__}, Python {platform.python_version()}, "
        f"{platform.machine()}, {os.cpu_count()} cores). Per miscalibration seed 1..{a.seeds}: "
        "the servos get their ideal calibration (so only the IMU is miscalibrated: the injected "
        "gyro bias, accelerometer bias and scale, mounting tilt on top of the IMU model's own "
        "turn-on draws), the firmware estimates in observation mode `estimated` (lockstep), "
        "and every cluster's estimated attitude and trunk-frame forward velocity are compared "
        "with the cluster means of the twin's exact values (TruthSitl; the reset cluster, "
        "where the estimator initialises, left out), standing (neutral actions) and walking "
        f"(rat_hil/policies/estimated/plane.onnx), {a.clusters} clusters "
        f"({a.clusters * 5 / 60:.0f} s) each. Then `rat-hil calibrate --only imu` runs "
        "(scripted operator), uploads (RAT_CALIB_IMU_SET; the firmware's RAT_CALIB_IMU hash "
        "checked against the file's) and the same episodes run again.",
        "",
        f"*new*: {a.episodes} episodes per seed with seeds of their own: the SITL's IMU draws "
        "new turn-on offsets at every arm (one sigma 0.2 m/s^2 and 1 deg/s per axis, as a "
        "BMI088 at every power-up), so the calibration removes the fixed parts and the "
        "mounting, and carries the calibration session's turn-on draw into the others. "
        "*same*: one episode with the calibration session's own seed: the IMU has the "
        "turn-on offsets it was calibrated with (a robot calibrated since its last power-up); "
        "its *without* row is measured after uploading the identity again.",
        "",
        "Mean over the seeds (min..max) of each seed's RMS tilt error (deg) | mean of the RMS "
        "forward-velocity error (m/s):",
        "",
        "| episodes | standing without: tilt | vel | standing with: tilt | vel | "
        "walking without: tilt | vel | walking with: tilt | vel |",
        "|---|---|---|---|---|---|---|---|---|",
        f"| new | {cells('stand_without_new')} | {cells('stand_with_new')} | "
        f"{cells('walk_without_new')} | {cells('walk_with_new')} |",
        f"| same | {cells('stand_without_same')} | {cells('stand_with_same')} | "
        f"{cells('walk_without_same')} | {cells('walk_with_same')} |",
        "",
        "Estimated gyro of the robot standing (the observation's bias-corrected gyro, mean over "
        "the episodes, max abs axis; rad/s), mean over the seeds (max):",
        "",
        "| episodes | without | with |",
        "|---|---|---|",
        f"| new | {gyro('stand_without_new')} | {gyro('stand_with_new')} |",
        f"| same | {gyro('stand_without_same')} | {gyro('stand_with_same')} |",
        "",
        "Per seed (RMS tilt error, deg; new episodes / same episode):",
        "",
        "| seed | injected tilt (deg) | standing without | standing with | walking without | "
        "walking with | IMU hash |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:

        def pair(key: str, r: dict = r) -> str:
            return f"{r[key + '_new']['tilt_rms_deg']:.2f} / {r[key + '_same']['tilt_rms_deg']:.2f}"

        lines.append(
            f"| {r['seed']} | {r['calib']['tilt_deg']:.2f} | {pair('stand_without')} "
            f"| {pair('stand_with')} | {pair('walk_without')} | {pair('walk_with')} "
            f"| {r['hash']} |"
        )
    lines.append(EST_END)
    return "\n".join(lines)


if __name__ == "__main__":
    main()
