"""The estimator without and with the uploaded IMU calibration (docs/results/calibration.md,
its estimator section: `python -m rat_hil.bench.calibration --estimator ...`): the firmware's
estimate on a miscalibrated SITL against the twin's exact attitude and velocity (TruthSitl)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterable, Iterator
from typing import Any

import numpy as np

from rat_hil.bench.calibration.in_sitl import imu_in_sitl, upload_ideal_servos
from rat_hil.bench.calibration.operator import sitl_in_thread
from rat_hil.bench.calibration.results import EST_BEGIN, EST_END, measured_with
from rat_hil.bench.calibration.ticks import TickRecordingSitl, lockstep_episodes
from rat_hil.core.config import DEFAULT_N_STEP, DEFAULT_TICK_HZ
from rat_hil.policies import ESTIMATED_DIR


class TruthSitl(TickRecordingSitl):
    """The SITL, recording the twin's exact trunk attitude and velocity at every cluster tick:
    the truth the firmware's estimate (from the IMU model's readings) is compared with."""

    def record(self, sample: Any) -> tuple[np.ndarray, np.ndarray]:
        return np.array(sample.quat, float), np.array(sample.vel, float)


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

    tilt, dv, gyro = [], [], []
    with LinkRobot(path, obs_mode="estimated", lockstep=True) as robot:
        for all_states, ticks in lockstep_episodes(robot, sitl, seeds, clusters, policy):
            states = all_states[1:]  # the reset cluster: the estimator initialises there
            q_true = np.array([np.mean([q for q, _ in t], 0) for t in ticks[1:]])
            v_true = np.array([np.mean([v for _, v in t], 0) for t in ticks[1:]])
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

    policy = OnnxPolicy(ESTIMATED_DIR / "plane.onnx")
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


def estimator_report(rows: list[dict], a: Any) -> str:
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
        measured_with(
            f"python -m rat_hil.bench.calibration --estimator --seeds {a.seeds} "
            f"--episodes {a.episodes} --clusters {a.clusters}"
        )
        + f" Per miscalibration seed 1..{a.seeds}: "
        "the servos get their ideal calibration (so only the IMU is miscalibrated: the injected "
        "gyro bias, accelerometer bias and scale, mounting tilt on top of the IMU model's own "
        "turn-on draws), the firmware estimates in observation mode `estimated` (lockstep), "
        "and every cluster's estimated attitude and trunk-frame forward velocity are compared "
        "with the cluster means of the twin's exact values (TruthSitl; the reset cluster, "
        "where the estimator initialises, left out), standing (neutral actions) and walking "
        f"(rat_hil/policies/estimated/plane.onnx), {a.clusters} clusters "
        f"({a.clusters * DEFAULT_N_STEP / DEFAULT_TICK_HZ:.0f} s) each. Then "
        "`rat-hil calibrate --only imu` runs "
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
