"""Twin parameters (mujoco_twin/params.py) and the robustness benchmark's perturbations.

The shipped policies were trained on the legacy twin: the default parameters, and "nominal",
must leave it bit for bit as rat.xml compiles it. Each named perturbation must change the
parameter it names and nothing else.
"""

from __future__ import annotations

import json
import math
from dataclasses import fields
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest

from mujoco_twin import ImuSpec, Twin, load_model
from mujoco_twin.params import ServoModel, TwinParams
from rat_hil.bench import robustness
from rat_hil.bench.robustness import BY_NAME, PERTURBATIONS, condition_params

#: model arrays mj_setConst derives from masses and inertias (what a mass change may touch)
MASS_DERIVED = {
    "actuator_acc0",
    "body_invweight0",
    "body_subtreemass",
    "cam_poscom0",
    "dof_M0",
    "dof_invweight0",
    "light_poscom0",
    "tendon_invweight0",
}
#: the model arrays each TwinParams field may change (none: it acts in Twin's own code)
MODEL_ARRAYS: dict[str, set[str]] = {
    "mass_scale": {"body_mass", "body_inertia"} | MASS_DERIVED,
    "com_shift_x_m": {"body_ipos"} | MASS_DERIVED,
    "friction_scale": {"geom_friction"},
    "servo.kp": {"actuator_gainprm", "actuator_biasprm"},
    "servo.kv": {"actuator_biasprm"},
    "servo.stall_torque_nm": {"actuator_forcerange"},
    "servo.no_load_speed_rad_s": {"dof_damping"},
    "legs": {"geom_contype", "geom_conaffinity", "jnt_range"},
}


def model_arrays(twin: Twin) -> dict[str, bytes]:
    m = twin.model
    return {
        n: getattr(m, n).tobytes()
        for n in dir(m)
        if not n.startswith("_") and isinstance(getattr(m, n), np.ndarray)
    }


def flat(p: TwinParams) -> dict[str, Any]:
    out = {f.name: getattr(p, f.name) for f in fields(p) if f.name != "servo"}
    out.update({f"servo.{f.name}": getattr(p.servo, f.name) for f in fields(p.servo)})
    return out


def twin_state(twin: Twin) -> tuple[Any, ...]:
    """What Twin keeps outside the model: the servo model's numbers and the IMU's spec."""
    spec = twin.imu.spec if twin.imu is not None else None
    return (
        twin.servo_speed_rad_s,
        twin.deadband_rad,
        twin.latency_ticks,
        twin._slew.tobytes(),
        spec,
    )


def trajectory(twin: Twin, ticks: int = 90) -> bytes:
    """qpos over a fixed open-loop command sequence, as bytes (bitwise comparison)."""
    twin.reset(seed=3, noise=0.02)
    rng = np.random.default_rng(7)
    out = []
    for _ in range(ticks):
        twin.set_servo_targets(rng.uniform(-0.6, 0.6, 8))
        twin.step_tick()
        out.append(twin.data.qpos.copy())
    return np.array(out).tobytes()


def test_default_and_nominal_params_leave_the_twin_as_compiled() -> None:
    plain, model = Twin("plane", imu=ImuSpec()), load_model("plane")  # (once: not per array)
    compiled = {n: getattr(model, n).tobytes() for n in model_arrays(plain)}
    for params in (None, TwinParams(), TwinParams.legacy(), condition_params("nominal")):
        twin = Twin("plane", params=params, imu=ImuSpec())
        assert model_arrays(twin) == compiled
        assert twin_state(twin) == twin_state(plain)
    assert twin.imu is not None and twin.imu.spec == ImuSpec()


def test_nominal_after_a_perturbation_steps_bitwise_like_a_fresh_twin() -> None:
    fresh = Twin("plane")
    reference, arrays = trajectory(fresh), model_arrays(fresh)
    twin = Twin("plane", params=condition_params("combined"))
    perturbed = trajectory(twin)
    assert perturbed != reference
    twin.set_params(condition_params("mass_x1.5"))
    twin.set_params(TwinParams(com_shift_x_m=0.02, friction_scale=0.5))
    twin.set_params(condition_params("nominal"))
    assert model_arrays(twin) == arrays
    assert twin_state(twin) == twin_state(fresh)
    assert trajectory(twin) == reference


@pytest.mark.parametrize("pert", PERTURBATIONS, ids=lambda p: p.name)
def test_each_perturbation_changes_what_it_names_and_only_it(pert: robustness.Perturbation) -> None:
    base = TwinParams()
    params = pert.apply(base)
    changed = {k for k, v in flat(params).items() if flat(base)[k] != v}
    assert changed == set(pert.fields)
    twin = Twin("plane", imu=ImuSpec())
    before, state = model_arrays(twin), twin_state(twin)
    twin.set_params(params)
    after = model_arrays(twin)
    touched = {n for n in before if before[n] != after[n]}
    allowed = set().union(*(MODEL_ARRAYS.get(f, set()) for f in pert.fields))
    assert touched <= allowed
    for f in pert.fields:  # every model field it names did move
        direct = MODEL_ARRAYS.get(f, set()) - MASS_DERIVED
        assert not direct or touched & direct, f
    in_twin = {f for f in pert.fields if f not in MODEL_ARRAYS and f != "initial_heading_deg"}
    assert (twin_state(twin) != state) == bool(in_twin)


def test_perturbation_values_are_the_named_ones() -> None:
    base = TwinParams()
    assert condition_params("mass_x0.8").mass_scale == 0.8
    assert condition_params("friction_x1.5").friction_scale == 1.5
    assert condition_params("servo_speed_5").servo.speed_rad_s == 5.0
    assert condition_params("stall_x0.5").servo.stall_torque_nm == 0.5 * base.servo.stall_torque_nm
    assert condition_params("stiffness_x2").servo.kp == 2 * base.servo.kp
    assert condition_params("latency_2").servo.latency_ticks == 2
    twin = Twin("plane", imu=ImuSpec(), params=condition_params("imu_bias_noise"))
    assert twin.imu is not None
    assert twin.imu.spec.gyro_bias_sigma == pytest.approx(3 * ImuSpec().gyro_bias_sigma)
    assert twin.imu.spec.acc_noise_density == pytest.approx(3 * ImuSpec().acc_noise_density)
    with pytest.raises(ValueError, match="unknown condition"):
        condition_params("moon_gravity")


def test_heading_turns_the_start_pose_about_the_vertical() -> None:
    twin = Twin("plane", params=condition_params("heading_45"))
    twin.reset(seed=0)
    w, x, y, z = twin.read_sample().quat
    yaw = math.degrees(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
    assert yaw == pytest.approx(45.0, abs=0.5)
    assert twin.trunk_position()[:2] == pytest.approx([0.0, 0.0], abs=1e-9)


def test_latency_delays_the_command_by_whole_ticks() -> None:
    q = np.zeros(8)
    q[0] = 0.5
    moved = []
    for lat in (0, 1, 2):
        twin = Twin("plane", params=TwinParams(servo=ServoModel(latency_ticks=lat)))
        twin.set_servo_targets(q)
        sp = []
        for _ in range(4):
            twin.step_tick()
            sp.append(twin.servo_setpoints()[0])
        moved.append(next(i for i, v in enumerate(sp) if v > 0))
    assert moved == [0, 1, 2]


def test_torque_speed_curve_caps_the_servo_at_its_no_load_speed() -> None:
    """A step command with no slew limit: the legacy flat 0.4 N m limit lets the hip reach
    about 5x the rated speed; the DC-motor curve holds it under the no-load speed."""
    peaks = []
    for no_load in (None, 10.47):
        kv = ServoModel().kv if no_load is None else 0.0
        servo = ServoModel(speed_rad_s=1000.0, no_load_speed_rad_s=no_load, kv=kv)
        twin = Twin("plane", params=TwinParams(servo=servo))
        q = np.zeros(8)
        q[0] = 1.2
        twin.set_servo_targets(q)
        peak = 0.0
        for _ in range(30):
            twin.step_tick()
            peak = max(peak, abs(float(twin.data.qvel[twin._servo_dadr[0]])))
        assert twin.servo_positions()[0] == pytest.approx(1.2, abs=0.02)  # it still gets there
        peaks.append(peak)
        if no_load is not None:  # the drive clips, the back-EMF is joint damping outside it
            m, d = twin.model, twin.data
            mujoco.mj_forward(m, d)  # the actuator force of the current state
            dof = twin._servo_dadr[0]
            assert m.dof_damping[dof] == pytest.approx(0.0005 + 0.4 / no_load)
            err = d.ctrl[0] - d.qpos[twin._servo_qadr[0]]
            assert d.actuator_force[0] == pytest.approx(np.clip(5.0 * err, -0.4, 0.4), abs=1e-9)
    assert peaks[0] > 2 * 10.47
    assert peaks[1] <= 10.47 * 1.02


def test_realistic_profile_is_an_mg90s_class_servo() -> None:
    s = TwinParams.realistic().servo
    assert 0.17 <= s.stall_torque_nm <= 0.23
    assert s.no_load_speed_rad_s == pytest.approx(math.radians(60) / 0.1)
    assert s.kv == 0.0  # the back-EMF is the curve's: joint damping stall / no-load
    assert s.latency_ticks == 1 and s.deadband_rad > 0
    with pytest.raises(ValueError):
        ServoModel(latency_ticks=4)  # MAX_LATENCY_TICKS + 1


def test_bench_smoke_two_conditions(tmp_path: Path) -> None:
    out = tmp_path / "r.json"
    code = robustness.main(
        [
            "--episodes",
            "2",
            "--conditions",
            "nominal,latency_2",
            "--episode-ticks",
            "150",
            "--json",
            str(out),
        ]
    )
    assert code == 0
    rows = json.loads(out.read_text())["rows"]
    assert {r["condition"] for r in rows} == {"nominal", "latency_2"}
    for r in rows:
        assert r["terrain"] == "plane" and r["episodes"] == 2
        assert 0.0 <= r["success_rate"] <= 1.0
        assert math.isfinite(r["mean_forward_velocity_cm_s"])
    assert set(BY_NAME) >= {r["condition"] for r in rows}


def _row(policy: str, condition: str, rate: float) -> dict[str, Any]:
    return {
        "condition": condition,
        "success_rate": rate,
        "mean_forward_velocity_cm_s": 10.0,
        "policy": policy,
    }


def test_summary_puts_the_three_sets_side_by_side_and_sets_the_heading_row_aside(
    tmp_path: Path,
) -> None:
    """robustness --summary reads each scene's two files (the privileged and randomised
    policies', the deployable set's), names each row's set by its policy's path, and judges
    the goals without the heading row; a deployable policy that ships without its file is
    named, one that does not ship leaves its column empty."""
    from mujoco_twin import SCENES
    from rat_hil.policies import POLICY_DIR, RANDOMIZED_DIR

    results, deployable = tmp_path / "results", tmp_path / "deployable"
    results.mkdir()
    deployable.mkdir()
    dirs = {"old": POLICY_DIR, "randomized": RANDOMIZED_DIR, "deployable": deployable}
    from rat_hil.bench.common import RESULTS_DIR
    from rat_hil.core.provenance import portable_path

    # the rows name the policies as the bench writes them (portable_path)
    dep_name = {t: portable_path(deployable / f"{t}.onnx", RESULTS_DIR.parents[1]) for t in SCENES}

    def write(name: str, rows: list[dict[str, Any]]) -> None:
        (results / f"{name}.json").write_text(json.dumps({"date": "d", "rows": rows}))

    conditions = ("nominal", "combined", "heading_45")
    for t in SCENES:
        write(
            f"robustness_{t}",
            [_row(f"rat_hil/policies/{t}.onnx", c, 0.5) for c in conditions]
            + [_row(f"rat_hil/policies/randomized/{t}.onnx", c, 0.6) for c in conditions],
        )
    data, text = robustness.summary(results, dirs)  # no deployable policy ships: no column
    assert {r["which"] for r in data["rows"]} == {"old", "randomized"}
    assert data["goals"]["deployable"] == {}
    for t in SCENES:
        (deployable / f"{t}.onnx").write_bytes(b"")  # it ships: its file must be there
    with pytest.raises(FileNotFoundError, match="_deployable"):
        robustness.summary(results, dirs)
    for t in SCENES:
        write(
            f"robustness_{t}_deployable",
            [_row(dep_name[t], "nominal", 0.9)]
            + [_row(dep_name[t], "combined", 0.85)]
            + [_row(dep_name[t], "heading_45", 0.2)],
        )
    data, text = robustness.summary(results, dirs)
    assert len(data["rows"]) == 9 * len(SCENES)
    assert {r["which"] for r in data["rows"]} == {"old", "randomized", "deployable"}
    for t in SCENES:
        dep, rand = data["goals"]["deployable"][t], data["goals"]["randomized"][t]
        assert dep["worst_row"] == "combined" and dep["met"]  # heading_45's 20 % set aside
        assert rand["worst"] == 0.6 and not rand["met"]
    assert "| plane old | plane rand | plane dep |" in text
