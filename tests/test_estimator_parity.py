"""The C estimator (libratfw through ctypes) vs its Python reference (filterpy) on twin
traces of all five scenes, the generated C header against its Python owner, and the attitude
against an independent filter (imufusion, x-io's Fusion AHRS).

Both estimators get identical float32 inputs; the C core runs in float32, the reference in
float64, so they agree to rounding, specified as <= 1e-4 on every output over whole episodes.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

import mujoco_twin
from rat_hil.bench.estimator import cluster_means, rms
from rat_hil.estimation import gen_c
from rat_hil.estimation.c_estimator import CEstimator
from rat_hil.estimation.compare import imufusion_quats, tilt_error_deg
from rat_hil.estimation.params import DEFAULT_PARAMS, SERVO_LATENCY_MAX, EstimatorParams
from rat_hil.estimation.reference import ReferenceEstimator
from rat_hil.sim.estimator_traces import Trace, record

pytestmark = pytest.mark.timeout(300)

TICKS = 1500  # 25 s per scene: the shipped policy's episodes, restarted at the course end
PARITY_ATOL = 1e-4


@pytest.fixture(scope="module")
def traces() -> dict[str, Trace]:
    return {scene: record(scene, TICKS, seed=100 + k) for k, scene in enumerate(mujoco_twin.SCENES)}


def run_both(
    trace: Trace, servo_model: EstimatorParams | None = None, rearm_every: int = 0
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Both estimators over the trace, reset at its episode starts; with rearm_every, also
    rearmed (an episode's start on a robot) every that many ticks."""
    c = CEstimator(servo_model=servo_model)
    py = ReferenceEstimator(params=servo_model or DEFAULT_PARAMS)
    outs: dict[str, dict[str, list[np.ndarray]]] = {"c": {}, "py": {}}
    for t in range(trace.ticks):
        if trace.episode_start[t]:
            c.reset()
            py.reset()
        elif rearm_every and t % rearm_every == rearm_every // 2:
            c.rearm()
            py.rearm()
        acc = trace.acc[t].astype(np.float32)
        gyro = trace.gyro[t].astype(np.float32)
        angles = trace.angles[t].astype(np.float32)
        for name, est in (("c", c), ("py", py)):
            o = est.step(
                acc.astype(np.float64),
                gyro.astype(np.float64),
                trace.contact[t],
                angles.astype(np.float64),
            )
            for key in ("vel", "gyro", "quat", "acc_bias", "gyro_bias"):
                outs[name].setdefault(key, []).append(np.asarray(getattr(o, key), np.float64))
    return (
        {k: np.array(v) for k, v in outs["c"].items()},
        {k: np.array(v) for k, v in outs["py"].items()},
    )


def test_generated_header_is_current() -> None:
    assert gen_c.main(["--check"]) == 0, "run python -m rat_hil.estimation.gen_c"


@pytest.mark.parametrize("scene", mujoco_twin.SCENES)
def test_c_matches_the_python_reference(traces: dict[str, Trace], scene: str) -> None:
    trace = traces[scene]
    assert trace.contact.any(axis=1).mean() > 0.3 and trace.episode_start.sum() >= 1
    c, py = run_both(trace)
    worst = {k: float(np.abs(c[k] - py[k]).max()) for k in c}
    print(f"{scene}: max |C - Python| = {worst}")
    for key, diff in worst.items():
        assert diff <= PARITY_ATOL, f"{scene} {key}: |C - Python| = {diff:.3g} > {PARITY_ATOL}"
    # the filter is doing something: the velocity varies and follows the truth's sign forwards
    assert np.std(py["vel"][:, 0]) > 0.01
    assert np.corrcoef(py["vel"][:, 0], trace.vel[:, 0])[0, 1] > 0.5
    # and as accurately as tuned: the cluster-mean forward velocity, as the policy sees it,
    # measured 0.046-0.082 m/s RMS on these traces (observing zeros: 0.15-0.36)
    est_c = cluster_means(py["vel"], trace.episode_start)[:, 0]
    true_c = cluster_means(trace.vel, trace.episode_start)[:, 0]
    err, zeros = float(rms(est_c - true_c)), float(rms(true_c))
    print(f"{scene}: forward cluster-mean RMSE {err:.3f} m/s, zeros {zeros:.3f}")
    assert err <= 0.10 and err <= 0.5 * zeros


@pytest.mark.parametrize(
    "scene, latency", [("plane", 1), ("stairs", 2), ("logs", SERVO_LATENCY_MAX)]
)
def test_c_matches_the_python_reference_with_a_servo_model(
    traces: dict[str, Trace], scene: str, latency: int
) -> None:
    """The servo model is the robot's (ratfw_est_set_servo_model): C and Python agree with
    the commands late, a slower slew and another joint lag as well."""
    model = replace(DEFAULT_PARAMS, servo_latency_ticks=latency, servo_speed=8.7, joint_tau=0.008)
    c, py = run_both(traces[scene], model)
    worst = {k: float(np.abs(c[k] - py[k]).max()) for k in c}
    print(f"{scene} latency {latency}: max |C - Python| = {worst}")
    for key, diff in worst.items():
        assert diff <= PARITY_ATOL, f"{scene} {key}: |C - Python| = {diff:.3g} > {PARITY_ATOL}"
    trace, default = traces[scene], CEstimator()
    vel = []
    for t in range(trace.ticks):
        if trace.episode_start[t]:
            default.reset()
        vel.append(default.step(trace.acc[t], trace.gyro[t], trace.contact[t], trace.angles[t]).vel)
    assert float(np.abs(np.array(vel) - c["vel"]).max()) > 1e-3  # the model is used


@pytest.mark.parametrize("scene", ["plane", "stairs"])
def test_c_matches_the_python_reference_with_a_leg_table_and_rearms(
    traces: dict[str, Trace], scene: str
) -> None:
    """The leg table is the robot's (ratfw_est_set_legs, RAT_EST_LEGS_SET) and episodes start
    with a rearm (the estimator runs from power-up): C and Python agree."""
    legs = DEFAULT_PARAMS.leg_table() * 1.08 + 0.002
    model = DEFAULT_PARAMS.with_legs(legs)
    c, py = run_both(traces[scene], model, rearm_every=300)
    worst = {k: float(np.abs(c[k] - py[k]).max()) for k in c}
    print(f"{scene} leg table, rearms: max |C - Python| = {worst}")
    for key, diff in worst.items():
        assert diff <= PARITY_ATOL, f"{scene} {key}: |C - Python| = {diff:.3g} > {PARITY_ATOL}"
    default, _ = run_both(traces[scene], None, rearm_every=300)
    assert float(np.abs(default["vel"] - c["vel"]).max()) > 1e-3  # the table is used
    # a rearm zeroes the heading and the velocity, and keeps the tilt
    k = 300 + 150
    assert abs(float(c["quat"][k, 3])) < 0.02 and float(np.abs(c["vel"][k]).max()) < 0.3


def test_c_matches_the_python_reference_with_lin_acc_comp(traces: dict[str, Trace]) -> None:
    """The run-time option lin_acc_comp (ratfw_est_set_lin_acc_comp): the velocity filter's
    own change over the last tick out of the accelerometer before the Mahony error. C and
    Python agree with it, with rearms, on every scene; and it lowers the tilt error on these
    traces: measured 2.49 -> 2.24, 2.78 -> 2.39, 2.82 -> 2.52, 2.20 -> 2.00, 2.46 -> 2.51 deg
    RMS (plane, planks, uphill, logs, stairs; mean -0.22 deg), held to -0.1 deg on the mean
    and to at most +0.15 deg on any scene; the forward velocity to the tuned bound and
    within 0.01 m/s of the default's (measured -0.010 to +0.004 m/s)."""
    comp = replace(DEFAULT_PARAMS, lin_acc_comp=1.0)
    gains: list[float] = []
    for scene, trace in traces.items():
        c, py = run_both(trace, comp, rearm_every=600)
        worst = {k: float(np.abs(c[k] - py[k]).max()) for k in c}
        for key, diff in worst.items():
            assert diff <= PARITY_ATOL, f"{scene} {key}: |C - Python| = {diff:.3g}"
        default, _ = run_both(trace, None, rearm_every=600)
        tilt = float(rms(tilt_error_deg(c["quat"], trace.quat)))
        tilt0 = float(rms(tilt_error_deg(default["quat"], trace.quat)))
        true_c = cluster_means(trace.vel, trace.episode_start)[:, 0]
        fwd, fwd0 = (
            float(rms(cluster_means(v, trace.episode_start)[:, 0] - true_c))
            for v in (c["vel"], default["vel"])
        )
        print(f"{scene}: tilt {tilt0:.2f} -> {tilt:.2f} deg, forward {fwd0:.3f} -> {fwd:.3f}")
        gains.append(tilt - tilt0)
        assert fwd <= 0.10 and fwd <= fwd0 + 0.01
    assert float(np.mean(gains)) <= -0.1 and max(gains) <= 0.15, gains


def test_lin_acc_comp_out_of_range_is_refused() -> None:
    for bad in (-0.1, 1.5, math.nan):
        with pytest.raises(ValueError, match="lin_acc_comp"):
            replace(DEFAULT_PARAMS, lin_acc_comp=bad)
    c = CEstimator()
    for bad in (-0.1, 1.5, math.nan, math.inf):
        assert c._lib.ratfw_est_set_lin_acc_comp(c._e, bad) == -1
    assert c._lib.ratfw_est_set_lin_acc_comp(c._e, 0.5) == 0


def test_a_leg_table_out_of_bounds_is_refused() -> None:
    legs = DEFAULT_PARAMS.leg_table().copy()
    legs[1, 2, 3] = np.nan
    with pytest.raises(ValueError, match="finite"):
        DEFAULT_PARAMS.with_legs(legs)
    with pytest.raises(ValueError, match="shape"):
        DEFAULT_PARAMS.with_legs(legs[:3])
    legs[1, 2, 3] = 1.5
    with pytest.raises(ValueError, match="1.5"):
        DEFAULT_PARAMS.with_legs(legs)


def test_c_refuses_a_servo_model_out_of_range() -> None:
    with pytest.raises(ValueError, match="servo_latency_ticks"):
        replace(DEFAULT_PARAMS, servo_latency_ticks=SERVO_LATENCY_MAX + 1)
    with pytest.raises(ValueError, match="servo_speed"):
        replace(DEFAULT_PARAMS, servo_speed=0.0)


@pytest.mark.parametrize("scene", mujoco_twin.SCENES)
def test_attitude_agrees_with_imufusion(traces: dict[str, Trace], scene: str) -> None:
    pytest.importorskip("imufusion")
    trace = traces[scene]
    _, py = run_both(trace)
    fusion_q = imufusion_quats(trace.acc, trace.gyro, trace.episode_start)
    assert fusion_q is not None
    ours = tilt_error_deg(py["quat"], trace.quat)
    theirs = tilt_error_deg(fusion_q, trace.quat)
    between = tilt_error_deg(py["quat"], fusion_q)
    rms = lambda v: float(math.sqrt(np.mean(v**2)))  # noqa: E731
    print(
        f"{scene}: tilt RMS ours {rms(ours):.2f} deg, imufusion {rms(theirs):.2f} deg, "
        f"between {rms(between):.2f} deg"
    )
    # the goal is 2 deg; measured 2.2-2.8 deg here (the reset cluster's settling
    # leaves 1.5-2 deg at the start, and the tick-mean accelerometer is 50 deg RMS off
    # vertical while walking; docs/estimation.md), imufusion 2.4-7.4 deg: held to 3.5 deg
    # and to the independent filter (+0.5 deg: it is better on uphill by 0.4 deg)
    assert rms(ours) <= 3.5
    assert rms(ours) <= rms(theirs) + 0.5
    if rms(theirs) <= 4.0:  # where Fusion itself is off by more, its error dominates this
        assert rms(between) <= 5.0
