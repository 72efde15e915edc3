"""The policy contract: round trip through ONNX metadata, and refusals before arming."""

from __future__ import annotations

import dataclasses
import json
import warnings
from pathlib import Path

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from rat_hil.cli.main import main as cli
from rat_hil.core.config import N_SERVOS, STATE_SIZE
from rat_hil.core.contract import (
    CONTRACT_KEY,
    SCHEMA,
    SCHEMA_V0,
    ContractMismatch,
    PolicyContract,
    reward_constants,
)
from rat_hil.policy.runtime import OnnxPolicy, PolicyLoadError, load_policy_for_robot
from rat_hil.robot.base import RobotInfo
from rat_hil.sim.env import OBS_LAYOUT

#: the firmware in the SITL: it feeds the twin's velocimeter and pose into the sensor sample, so
#: it can run the privileged policies these tests build (a plain link robot refuses them:
#: tests/test_estimated_observation.py)
ROBOT = RobotInfo(
    backend="link",
    n_servos=8,
    tick_hz=60.0,
    n_step=5,
    obs_mode="mean",
    version="ratfw/0.1.0",
    protocol_version=1,
    capabilities=frozenset({"sitl"}),
)


def contract(**kw: object) -> PolicyContract:
    base: dict[str, object] = dict(
        obs_layout=OBS_LAYOUT,
        n_step=5,
        obs_mode="mean",
        tick_hz=60.0,
        opset=17,
        reward=reward_constants(),
        training_command="rat-hil train --terrain plane",
        code_revision="abc123",
        seed=7,
        evaluation={"success_rate": 0.9},
    )
    base.update(kw)
    return PolicyContract(**base)  # type: ignore[arg-type]


def tiny_onnx(
    path: Path,
    n_in: int = STATE_SIZE,
    n_out: int = N_SERVOS,
    meta: dict[str, str] | None = None,
    op: str = "Tanh",
) -> Path:
    """state (batch, n_in) -> Gemm -> op -> action (batch, n_out), built without torch."""
    rng = np.random.default_rng(0)
    w = numpy_helper.from_array(rng.normal(0, 0.3, (n_out, n_in)).astype(np.float32), "w")
    b = numpy_helper.from_array(np.zeros(n_out, np.float32), "b")
    nodes = [
        helper.make_node("Gemm", ["state", "w", "b"], ["h"], transB=1),
        helper.make_node(op, ["h"], ["action"]),
    ]
    graph = helper.make_graph(
        nodes,
        "tiny",
        [helper.make_tensor_value_info("state", TensorProto.FLOAT, ["batch", n_in])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", n_out])],
        [w, b],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    for k, v in (meta or {}).items():
        model.metadata_props.add(key=k, value=v)
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def test_round_trip_through_metadata() -> None:
    c = contract(obs_mean=tuple(range(23)), obs_std=(1.0,) * 23, obs_clip=10.0)
    meta = c.to_metadata()
    assert json.loads(meta[CONTRACT_KEY])["schema"] == SCHEMA
    assert meta["n_step"] == "5" and meta["seed"] == "7"  # flat keys for humans
    back = PolicyContract.from_metadata(meta)
    assert back == c
    assert PolicyContract.from_metadata({}) is None


def test_round_trip_through_onnx_file(tmp_path: Path) -> None:
    path = tiny_onnx(tmp_path / "p.onnx", meta=contract().to_metadata())
    policy = OnnxPolicy(path)
    assert policy.contract == contract()
    policy.check_robot(ROBOT)  # fits: no exception
    assert load_policy_for_robot(path, ROBOT).contract.n_step == 5


def test_schema0_flat_keys_are_read() -> None:
    meta = {
        CONTRACT_KEY: SCHEMA_V0,
        "state_layout": json.dumps(list(OBS_LAYOUT)),
        "n_step": "3",
        "obs_mode": "mean",
        "tick_hz": "60.0",
        "seed": "4",
        "training_command": "rat-hil train",
        "evaluation": '{"success_rate": 1.0}',
    }
    c = PolicyContract.from_metadata(meta)
    assert c is not None and c.schema == SCHEMA_V0 and c.n_step == 3 and c.seed == 4
    assert c.evaluation == {"success_rate": 1.0}


def test_n_step_mismatch_names_field_values_and_fix() -> None:
    with pytest.raises(ContractMismatch) as err:
        contract(n_step=5).check_against(dataclasses.replace(ROBOT, n_step=3))
    msg = str(err.value)
    assert "n_step" in msg and "5 ticks per cluster" in msg and "runs 3" in msg
    assert "N_step=5" in msg  # what to do
    assert isinstance(err.value, PolicyLoadError)


def test_layout_mismatch() -> None:
    other = (*OBS_LAYOUT[:9], "height", *OBS_LAYOUT[9:])
    with pytest.raises(
        ContractMismatch,
        match=r"obs_layout: policy expects 24 state entries, "
        r"this runtime builds 23 \(first difference at index 9",
    ):
        contract(obs_layout=other).check_against(ROBOT)
    with pytest.raises(ContractMismatch, match="lacks entries"):
        contract(obs_layout=OBS_LAYOUT[:22]).check_against(ROBOT)


def test_tick_rate_obs_mode_and_servo_mismatches_listed_together() -> None:
    robot = dataclasses.replace(ROBOT, tick_hz=50.0, obs_mode="last", n_servos=12)
    with pytest.raises(ContractMismatch) as err:
        contract().check_against(robot, policy="p.onnx")
    assert len(err.value.problems) == 3
    msg = str(err.value)
    assert "p.onnx does not fit" in msg
    assert "tick_hz: policy expects a 60 Hz servo tick, the robot runs 50 Hz" in msg
    assert "obs_mode" in msg and "'last'" in msg and "n_servos" in msg


def test_action_scale_mismatch() -> None:
    with pytest.raises(ContractMismatch, match="action_scale_rad"):
        contract(action_scale_rad=1.0).check_against(ROBOT)


def test_mismatched_onnx_refused_before_arming(tmp_path: Path) -> None:
    """What deploy does: handshake (info), load + check, and only then reset (= arm)."""

    class FakeLinkRobot:
        armed = False
        info = dataclasses.replace(ROBOT, n_step=3)

        def reset(self) -> None:
            self.armed = True

    robot = FakeLinkRobot()
    path = tiny_onnx(tmp_path / "p.onnx", meta=contract(n_step=5).to_metadata())
    with pytest.raises(ContractMismatch, match="n_step"):
        load_policy_for_robot(path, robot.info)
        robot.reset()
    assert not robot.armed


def test_policy_without_contract_warns_and_is_refused_unless_forced(tmp_path: Path) -> None:
    path = tiny_onnx(tmp_path / "old.onnx")
    with pytest.warns(UserWarning, match="no policy contract"):
        policy = OnnxPolicy(path)  # sim runs still work
    assert policy.contract is None
    assert policy.act(np.zeros(STATE_SIZE)).shape == (N_SERVOS,)
    with pytest.raises(ContractMismatch, match="no contract"):
        load_policy_for_robot(path, ROBOT)
    with pytest.warns(UserWarning, match="no contract"):
        load_policy_for_robot(path, ROBOT, force=True)


def test_forced_mismatch_warns() -> None:
    from rat_hil.core.contract import check_policy_contract

    with pytest.warns(UserWarning, match="forced past a contract mismatch: n_step"):
        check_policy_contract(contract(n_step=1), ROBOT, force=True)


def test_wrong_shape_onnx_refused(tmp_path: Path) -> None:
    with pytest.raises(PolicyLoadError, match="22 inputs to 8 outputs"):
        OnnxPolicy(tiny_onnx(tmp_path / "a.onnx", n_in=22))
    with pytest.raises(PolicyLoadError, match="23 inputs to 6 outputs"):
        OnnxPolicy(tiny_onnx(tmp_path / "b.onnx", n_out=6))


def test_contract_that_contradicts_graph_or_is_corrupt_refused(tmp_path: Path) -> None:
    lying = contract(obs_layout=OBS_LAYOUT[:22]).to_metadata()
    with pytest.raises(PolicyLoadError, match="contract says 22 inputs"):
        OnnxPolicy(tiny_onnx(tmp_path / "a.onnx", meta=lying))
    with pytest.raises(PolicyLoadError, match="unreadable policy contract"):
        OnnxPolicy(tiny_onnx(tmp_path / "b.onnx", meta={CONTRACT_KEY: "{not json"}))
    newer = json.loads(contract().to_json()) | {"schema": "rat-hil-policy/99"}
    with pytest.raises(PolicyLoadError, match="newer"):
        OnnxPolicy(tiny_onnx(tmp_path / "c.onnx", meta={CONTRACT_KEY: json.dumps(newer)}))


def test_export_cli_refuses_wrong_shape_and_untranslatable_ops(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tiny_onnx(tmp_path / "bad.onnx", n_in=22)
    assert cli(["export", str(bad), "--c", str(tmp_path / "c1"), "--no-check"]) == 2
    assert "must have shape (batch, 23)" in capsys.readouterr().err
    soft = tiny_onnx(tmp_path / "soft.onnx", op="Softmax", meta=contract().to_metadata())
    assert cli(["export", str(soft), "--c", str(tmp_path / "c2"), "--no-check"]) == 2
    assert "op Softmax cannot be translated to C" in capsys.readouterr().err
    # No contract and no --n-step etc.: the export says what is missing.
    assert (
        cli(
            [
                "export",
                str(tiny_onnx(tmp_path / "old.onnx")),
                "-o",
                str(tmp_path / "x.onnx"),
                "--no-check",
            ]
        )
        == 2
    )
    assert "--n-step, --obs-mode, --tick-hz" in capsys.readouterr().err


def test_export_cli_adds_contract_to_old_onnx(tmp_path: Path) -> None:
    out = tmp_path / "new.onnx"
    code = cli(
        [
            "export",
            str(tiny_onnx(tmp_path / "old.onnx")),
            "-o",
            str(out),
            "--n-step",
            "3",
            "--obs-mode",
            "mean",
            "--tick-hz",
            "60",
            "--c",
            str(tmp_path / "c"),
        ]
    )
    assert code == 0
    onnx.checker.check_model(onnx.load(str(out)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # has a contract now: no warning
        policy = OnnxPolicy(out)
    assert policy.contract is not None and policy.contract.n_step == 3
    assert policy.contract.reward == reward_constants()
    with pytest.raises(ContractMismatch, match="n_step"):
        policy.check_robot(ROBOT)
    assert "#define RATFW_POLICY_N_STEP 3" in (tmp_path / "c" / "policy.h").read_text()
