"""The state estimator on twin traces: accuracy, C vs Python, cost, and what it does to the
shipped policies.

    python -m rat_hil.bench.estimator [--ticks 2000] [--episodes 20] [--no-policies]
                                      [--profile legacy|realistic]

Per scene, the twin (BMI088-like IMU model) is driven by the scene's shipped policy on its
privileged observation (so it walks as trained) and the C estimator (libratfw) runs on what a
robot measures. Reported against the twin's truth: the RMS error of the cluster-mean
trunk-frame velocity per axis (clusters of N_step = 5 ticks, as the policy sees it) beside the
zero-velocity baseline of the same clusters, the tilt RMS error per tick, the max |C - Python
reference| over all outputs, and the tilt of an independent filter (imufusion) on the same
samples. Cost: ratfw_estimator.c built for a Cortex-M4F (arm-none-eabi-gcc -Os, hard float):
flash and RAM; instructions per tick counted with callgrind on this host (x86-64, -O2), as no
Cortex-M simulator is at hand. Then every shipped policy is evaluated with the privileged and
with the estimated observation on the same seeds. Writes docs/results/estimation.{md,json};
with `--profile realistic` (mujoco_twin.params.PROFILES: the MG90S-class servo and the real
leg volumes) the traces and evaluations run on that twin and the results go to
docs/results/estimation_realistic.{md,json}, without the (profile-independent) cost section.
The shipped policies were trained on the legacy twin: on another profile they walk as they
can, which the policy table reports.

The firmware's estimator runs from power-up (issue 30 item 4): every trace episode is preceded
by `--warmup-s` of the robot standing still at its start pose, disarmed, and the estimator,
reset at the warm-up's first tick, is rearmed at the episode's first tick (heading zeroed,
velocity restarted, attitude and biases kept), as on a robot. The columns 'reset at arm' are
the same estimator started at the episode's first tick on the same trace (the SITL's and
SimRobot's way, whose twin jumps to its start pose at every arm), which is also how the
policy table's episodes run. The columns 'lin. acc. compensated' are the same estimator from
power-up with its run-time option lin_acc_comp = 1 (EstimatorParams.lin_acc_comp,
ratfw_est_set_lin_acc_comp: the velocity filter's own change over the last tick taken out of
the accelerometer before the attitude's correction); the default (0) is the shipped tuning.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from rat_hil.bench.common import write_result
from rat_hil.bench.estimator_cost import host_instructions, m4_footprint
from rat_hil.core.config import DEFAULT_N_STEP, DEFAULT_TICK_HZ

REPO = Path(__file__).resolve().parents[2]
N_STEP = DEFAULT_N_STEP
#: seconds the robot stands disarmed before each episode (the estimator from power-up)
WARMUP_S = 20.0
#: the run-time option the bench also reports (EstimatorParams.lin_acc_comp)
LIN_ACC_COMP = 1.0


def rms(v: np.ndarray, axis: int | None = None) -> Any:
    return np.sqrt(np.mean(np.square(v), axis=axis))


def cluster_means(x: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Means over consecutive N_step-tick clusters (episodes start on cluster boundaries)."""
    out, i, n = [], 0, x.shape[0]
    while i < n:
        j = min(i + N_STEP, n)
        out.append(x[i:j].mean(axis=0))
        i = j
    assert all(s % N_STEP == 0 for s in np.flatnonzero(starts))
    return np.array(out)


def ticks_since_start(starts: np.ndarray) -> np.ndarray:
    out, k = np.zeros(starts.shape[0], int), 0
    for t, s in enumerate(starts):
        k = 0 if s else k + 1
        out[t] = k
    return out


def true_feet_velocity(trace: Any) -> np.ndarray:
    """The same filter (the Python reference) with its leg model replaced by the twin's true
    foot tips: what is left of its velocity error is foot slip and bounce, the contact
    sensor's idea of stance and the IMU, i.e. the floor of leg odometry on this twin."""
    from rat_hil.estimation.reference import ReferenceEstimator

    class TrueFeet(ReferenceEstimator):
        tips = np.zeros((4, 3))

        def legs(self, s: np.ndarray) -> np.ndarray:
            return self.tips

    est, out = TrueFeet(), []
    for t in range(trace.ticks):
        if trace.episode_start[t]:
            est.reset()
        est.tips = trace.feet[t]
        out.append(est.step(trace.acc[t], trace.gyro[t], trace.contact[t], trace.angles[t]).vel)
    return np.array(out)


def run_estimators(
    trace: Any, params: Any = None, power_up: bool = False
) -> tuple[np.ndarray, np.ndarray, float]:
    """The C estimator and the Python reference on a trace, both with the servo model and leg
    table of `params` (None: the default): the C one's velocities and quaternions per episode
    tick, and the largest |C - Python| over every output. Without `power_up` both start at
    each episode's first tick (its warm-up ticks unseen); with it they are reset at the first
    warm-up tick, run through the warm-up and are rearmed at the episode's first tick."""
    from rat_hil.estimation.c_estimator import CEstimator
    from rat_hil.estimation.params import DEFAULT_PARAMS
    from rat_hil.estimation.reference import ReferenceEstimator

    warm = trace.warmup if power_up and trace.warmup is not None else None
    if warm is None:
        trace = trace.episode_ticks()
    c, py = CEstimator(servo_model=params), ReferenceEstimator(params=params or DEFAULT_PARAMS)
    cv, cq, diff = [], [], 0.0
    for t in range(trace.ticks):
        if warm is not None and warm[t] and (t == 0 or not warm[t - 1]):
            c.reset()  # a power-up before the episode (the robot put at its start pose)
            py.reset()
        elif trace.episode_start[t]:
            if warm is None or t == 0:
                c.reset()
                py.reset()
            else:
                c.rearm()
                py.rearm()
        args = (
            trace.acc[t].astype(np.float32).astype(float),
            trace.gyro[t].astype(np.float32).astype(float),
            trace.contact[t],
            trace.angles[t].astype(float),
        )
        a, b = c.step(*args), py.step(*args)
        for k in ("vel", "gyro", "quat", "acc_bias", "gyro_bias"):
            diff = max(diff, float(np.abs(np.asarray(getattr(a, k), float) - getattr(b, k)).max()))
        if warm is None or not warm[t]:
            cv.append(a.vel)
            cq.append(a.quat)
    return np.array(cv, float), np.array(cq, float), diff


def scene_accuracy(
    scene: str, ticks: int, seed: int, profile: str = "legacy", warmup_s: float = WARMUP_S
) -> dict[str, Any]:
    """On another profile than legacy also with the servo model of that twin's servo
    (EstimatorParams.with_servo_of: what a robot with those servos is configured with).
    The estimator from power-up after `warmup_s` standing, and reset at arm."""
    from mujoco_twin.params import PROFILES
    from rat_hil.estimation.compare import imufusion_quats, tilt_error_deg
    from rat_hil.estimation.params import DEFAULT_PARAMS
    from rat_hil.estimation.reference import INIT_TICKS
    from rat_hil.sim.estimator_traces import record

    # legacy: None, the twin's own default, so the committed legacy traces stay bitwise
    warmup = N_STEP * round(warmup_s * DEFAULT_TICK_HZ / N_STEP)
    full = record(
        scene,
        ticks,
        seed,
        params=None if profile == "legacy" else PROFILES[profile],
        warmup_ticks=warmup,
    )
    trace = full.episode_ticks()
    est_v, est_q, diff = run_estimators(full, power_up=True)
    arm_v, arm_q, arm_diff = run_estimators(full)
    comp = replace(DEFAULT_PARAMS, lin_acc_comp=LIN_ACC_COMP)
    comp_v, comp_q, comp_diff = run_estimators(full, comp, power_up=True)
    diff = max(diff, arm_diff, comp_diff)
    servo_model = None
    if profile != "legacy":
        model = DEFAULT_PARAMS.with_servo_of(PROFILES[profile])
        model_v, _, model_diff = run_estimators(full, model, power_up=True)
        diff = max(diff, model_diff)
        servo_model = {
            "servo_speed_rad_s": round(model.servo_speed, 3),
            "servo_latency_ticks": model.servo_latency_ticks,
            "joint_tau_s": model.joint_tau,
        }
    tilt = tilt_error_deg(est_q, trace.quat)
    arm_tilt = tilt_error_deg(arm_q, trace.quat)
    comp_tilt = tilt_error_deg(comp_q, trace.quat)
    since = ticks_since_start(trace.episode_start)
    floor_v = true_feet_velocity(trace)
    fusion_q = imufusion_quats(trace.acc, trace.gyro, trace.episode_start)
    fusion = None if fusion_q is None else tilt_error_deg(fusion_q, trace.quat)
    est_c = cluster_means(est_v, trace.episode_start)
    true_c = cluster_means(trace.vel, trace.episode_start)
    out = {
        "vel_rmse_m_s": [round(float(v), 4) for v in rms(est_c - true_c, axis=0)],
        "zero_baseline_vel_rmse_m_s": [round(float(v), 4) for v in rms(true_c, axis=0)],
        "true_forward_speed_m_s": round(float(np.mean(true_c[:, 0])), 4),
        "tilt_rmse_deg": round(float(rms(tilt)), 3),
        "tilt_max_deg": round(float(tilt.max()), 2),
        "tilt_rmse_after_reset_cluster_deg": round(float(rms(tilt[since >= INIT_TICKS])), 3),
        "warmup_s": round(warmup / DEFAULT_TICK_HZ, 3),
        "reset_at_arm": {
            "vel_rmse_m_s": [
                round(float(v), 4)
                for v in rms(cluster_means(arm_v, trace.episode_start) - true_c, axis=0)
            ],
            "tilt_rmse_deg": round(float(rms(arm_tilt)), 3),
            "tilt_max_deg": round(float(arm_tilt.max()), 2),
            "tilt_rmse_after_reset_cluster_deg": round(
                float(rms(arm_tilt[since >= INIT_TICKS])), 3
            ),
        },
        "lin_acc_comp": {
            "share": LIN_ACC_COMP,
            "vel_rmse_m_s": [
                round(float(v), 4)
                for v in rms(cluster_means(comp_v, trace.episode_start) - true_c, axis=0)
            ],
            "tilt_rmse_deg": round(float(rms(comp_tilt)), 3),
            "tilt_max_deg": round(float(comp_tilt.max()), 2),
        },
        "true_feet_vel_rmse_m_s": [
            round(float(v), 4)
            for v in rms(cluster_means(floor_v, trace.episode_start) - true_c, axis=0)
        ],
        "imufusion_tilt_rmse_deg": None if fusion is None else round(float(rms(fusion)), 3),
        "c_vs_python_max_abs": float(f"{diff:.3g}"),
        "ticks": trace.ticks,
        "episodes": int(trace.episode_start.sum()),
        "stance_fraction": round(float(trace.contact.any(axis=1).mean()), 3),
    }
    if servo_model is not None:
        model_c = cluster_means(model_v, trace.episode_start)
        out["servo_model"] = servo_model
        out["vel_rmse_servo_model_m_s"] = [
            round(float(v), 4) for v in rms(model_c - true_c, axis=0)
        ]
    return out


def policy_success(episodes: int, seed: int, profile: str = "legacy") -> dict[str, Any]:
    import mujoco_twin
    from mujoco_twin.params import PROFILES
    from rat_hil.estimation.params import DEFAULT_PARAMS
    from rat_hil.policies import shipped_policy
    from rat_hil.sim.evaluation import evaluate

    out: dict[str, Any] = {}
    for scene in mujoco_twin.SCENES:
        path = shipped_policy(scene)
        if path is None:
            continue
        row: dict[str, Any] = {}
        modes = ["mean", "estimated"] + (["estimated_servo_model"] if profile != "legacy" else [])
        for mode in modes:
            kw: dict[str, Any] = {"obs_mode": mode.removesuffix("_servo_model")}
            if profile != "legacy":
                kw["twin_params"] = PROFILES[profile]
            if mode == "estimated_servo_model":
                kw["estimator_params"] = DEFAULT_PARAMS.with_servo_of(PROFILES[profile])
            r = evaluate(path, scene, episodes, seed, env_kwargs=kw)
            row[mode] = {
                "success_rate": r.success_rate,
                "velocity_cm_s": round(r.mean_forward_velocity_cm_s, 2),
                "falls": sum(e.termination == "fall" for e in r.episodes),
            }
        out[scene] = row
    return out


def main(argv: list[str] | None = None) -> None:
    import mujoco

    import mujoco_twin
    from mujoco_twin.params import PROFILES

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=3000, help="ticks per scene trace")
    ap.add_argument("--episodes", type=int, default=20, help="evaluation episodes per mode")
    ap.add_argument("--seed", type=int, default=10000)
    ap.add_argument("--no-policies", action="store_true")
    ap.add_argument(
        "--profile",
        default="legacy",
        choices=sorted(PROFILES),
        help="twin parameter profile (mujoco_twin.params.PROFILES)",
    )
    ap.add_argument(
        "--warmup-s",
        type=float,
        default=WARMUP_S,
        help="seconds the robot stands disarmed before each episode, the estimator running",
    )
    args = ap.parse_args(argv)
    scenes = {
        s: scene_accuracy(s, args.ticks, args.seed + k, args.profile, args.warmup_s)
        for k, s in enumerate(mujoco_twin.SCENES)
    }
    for s, r in scenes.items():
        print(s, r)
    from rat_hil.sim.estimator_traces import record

    cost = None  # the cost is the C code's, the same on every profile: legacy file only
    if args.profile == "legacy":
        cost = {"cortex_m4f": m4_footprint(), "host": host_instructions(record("plane", 1200, 1))}
        print(cost)
    policies = None if args.no_policies else policy_success(args.episodes, args.seed, args.profile)
    try:
        import imufusion

        fusion_version = getattr(imufusion, "__version__", "installed")
    except ImportError:
        fusion_version = None
    data = {
        "profile": args.profile,
        "scenes": scenes,
        "cost": cost,
        "policies": policies,
        "policy_episodes": args.episodes,
        "versions": {
            "mujoco": mujoco.__version__,
            "imufusion": fusion_version,
            "twin": mujoco_twin.__version__,
        },
    }
    cmd = "python -m rat_hil.bench.estimator" + (
        f" --ticks {args.ticks}" if args.ticks != 3000 else ""
    )
    if args.episodes != 20:
        cmd += f" --episodes {args.episodes}"
    if args.no_policies:
        cmd += " --no-policies"
    if args.warmup_s != WARMUP_S:
        cmd += f" --warmup-s {args.warmup_s:g}"
    name = "estimation"
    if args.profile != "legacy":
        cmd += f" --profile {args.profile}"
        name += f"_{args.profile}"
    path = write_result(name, cmd, data, markdown(data))
    print(f"wrote {path.relative_to(REPO)}")


def markdown(d: dict[str, Any]) -> str:
    v = d["versions"]
    profile = d.get("profile", "legacy")
    warmup_s = next(iter(d["scenes"].values())).get("warmup_s", 0.0)
    title = "# State estimator on twin traces (docs/estimation.md)"
    about = ""
    if profile != "legacy":
        title = f"# State estimator on the {profile} twin (docs/estimation.md)"
        about = (
            f"Twin profile `{profile}` (mujoco_twin.params.PROFILES: the MG90S-class servo "
            "with torque-speed curve, dead band and one tick of latency, and the leg "
            "parts' real collision volumes). The shipped policies were trained on the "
            "legacy twin and walk here as they can (the policy table). Legacy numbers: "
            "docs/results/estimation.md; the estimator is the same, untuned. "
        )
    lines = [
        title,
        "",
        f"{about}MuJoCo {v['mujoco']}, mujoco_twin {v['twin']}, imufusion {v['imufusion']}. "
        "IMU model: "
        "mujoco_twin.ImuSpec() (BMI088-like). Each scene: the shipped policy on its privileged "
        "observation drives the twin; the C estimator runs on the IMU samples, contacts and "
        "commanded servo angles. Velocity: RMS error of the cluster-mean (5 ticks) trunk-frame "
        "velocity against the twin's velocimeter; 'zeros' is the RMS of the true cluster "
        "velocity (the error of observing 0); 'true feet' is the same filter (the Python "
        "reference) with its leg model replaced by the twin's true foot tips: the floor that "
        "foot slip, bounce and the contact sensor leave to leg odometry. Tilt: per tick, "
        "angle between estimated and true up direction (of the same tick: the IMU's tick "
        "sample integrates the tick, the truth is its end); 'after reset' leaves out the "
        "5-tick reset cluster in which the attitude is initialised from the settling robot's "
        "accelerometer. The estimator runs from power-up, as the firmware does: each episode "
        f"follows {warmup_s:g} s of the robot standing disarmed at its start pose, the "
        "estimator "
        "reset at its first tick and rearmed at the episode's (attitude and biases kept, "
        "heading and velocity restarted); 'reset at arm' is the same estimator started at "
        "the episode's first tick on the same trace (the SITL's and SimRobot's way: their "
        "twin jumps to its start pose at every arm; the policy table's episodes run so). "
        "'lin. acc. compensated': the same estimator from power-up with its run-time option "
        "lin_acc_comp = 1 (the velocity filter's own change over the last tick taken out of "
        "the accelerometer before the attitude's correction; off by default, the shipped "
        "tuning; docs/estimation.md).",
        "",
        "| scene | vel RMSE x / y / z (m/s) | true feet x / y / z | zeros x / y / z "
        "| true fwd speed | tilt RMSE (max) deg | after reset | reset at arm: vel x / y / z "
        "| tilt RMSE (max) | lin. acc. compensated: vel x / y / z | tilt RMSE (max) "
        "| imufusion tilt RMSE | C vs Python max abs |"
        + (" with the twin's servo model x / y / z | episodes |" if profile != "legacy" else ""),
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|"
        + ("---|---|" if profile != "legacy" else ""),
    ]
    for s, r in d["scenes"].items():
        f = lambda xs: " / ".join(f"{x:.3f}" for x in xs)  # noqa: E731
        lines.append(
            f"| {s} | {f(r['vel_rmse_m_s'])} | {f(r['true_feet_vel_rmse_m_s'])} | "
            f"{f(r['zero_baseline_vel_rmse_m_s'])} | "
            f"{r['true_forward_speed_m_s']:.3f} | {r['tilt_rmse_deg']:.2f} "
            f"({r['tilt_max_deg']:.1f}) | {r['tilt_rmse_after_reset_cluster_deg']:.2f} | "
            f"{f(r['reset_at_arm']['vel_rmse_m_s'])} | {r['reset_at_arm']['tilt_rmse_deg']:.2f} "
            f"({r['reset_at_arm']['tilt_max_deg']:.1f}) | "
            f"{f(r['lin_acc_comp']['vel_rmse_m_s'])} | {r['lin_acc_comp']['tilt_rmse_deg']:.2f} "
            f"({r['lin_acc_comp']['tilt_max_deg']:.1f}) | "
            f"{r['imufusion_tilt_rmse_deg']} | "
            f"{r['c_vs_python_max_abs']:.2g} |"
            + (
                f" {f(r['vel_rmse_servo_model_m_s'])} | {r['episodes']} |"
                if profile != "legacy"
                else ""
            )
        )
    if profile != "legacy":
        m = next(iter(d["scenes"].values()))["servo_model"]
        lines += [
            "",
            "'with the twin's servo model': the same C estimator configured with the "
            f"servo model of this twin's servo (ratfw_est_set_servo_model: latency "
            f"{m['servo_latency_ticks']} tick(s), slew {m['servo_speed_rad_s']} rad/s, "
            f"joint lag {1e3 * m['joint_tau_s']:g} ms; EstimatorParams.with_servo_of), "
            "as a robot with these servos would be; the other columns are the default "
            "(legacy) servo model. 'episodes': trace episodes in the scene's ticks (an "
            "episode ends at 2000 ticks, at the end mark or on a fall).",
        ]
    c = d["cost"] or {"cortex_m4f": None, "host": None}
    if d["cost"]:
        lines += ["", "## Cost", ""]
    if c["cortex_m4f"]:
        m = c["cortex_m4f"]
        lines.append(
            f"- Cortex-M4F ({m['compiler']}, `{m['flags']}`): ratfw_estimator.c "
            f"{m['flash_bytes']} B flash (.text + .rodata), state ratfw_est_t "
            f"{m['ram_bytes_state']} B RAM (inside ratfw_t)."
        )
    if c["host"]:
        h = c["host"]
        lines.append(
            f"- Instructions per tick: {h['instructions_per_tick']} ({h['tool']}, "
            f"{h['ticks']} ticks of a plane trace): x86-64 instructions. On the "
            "Cortex-M4F itself the step is counted exactly in HITL (QEMU, the "
            "firmware image): docs/results/hitl.md, `python -m "
            "rat_hil.bench.hitl`."
        )
    if d["policies"]:
        lines += [
            "",
            f"## Shipped policies, privileged vs estimated observation "
            f"({d['policy_episodes']} episodes each, seeds from 10000)",
            "",
            "| scene | privileged success | speed cm/s | estimated success | speed cm/s "
            "| falls (est.) |"
            + (
                " estimated, the twin's servo model: success | speed cm/s | falls |"
                if profile != "legacy"
                else ""
            ),
            "|---|---|---|---|---|---|" + ("---|---|---|" if profile != "legacy" else ""),
        ]
        for s, r in d["policies"].items():
            a, b = r["mean"], r["estimated"]
            line = (
                f"| {s} | {a['success_rate']:.0%} | {a['velocity_cm_s']:.1f} | "
                f"{b['success_rate']:.0%} | {b['velocity_cm_s']:.1f} | {b['falls']} |"
            )
            if "estimated_servo_model" in r:
                m = r["estimated_servo_model"]
                line += f" {m['success_rate']:.0%} | {m['velocity_cm_s']:.1f} | {m['falls']} |"
            lines.append(line)
    lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
