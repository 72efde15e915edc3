"""The policy file's checks before anything is armed: the full ONNX signature (rank 2, batch
symbolic or 1, exactly 23 inputs and 8 outputs) and a test inference on the neutral state;
and what deploy makes of a policy's raw output (nothing clips it before the NaN guard).

Each bad file is refused by `rat-hil deploy` at step 1, before the port is even opened
(exit 2), so these need no SITL.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from onnx import TensorProto, helper

from rat_hil.cli.main import main as cli_main
from rat_hil.policy.runtime import OnnxPolicy, PolicyLoadError, neutral_state

pytestmark = pytest.mark.filterwarnings("ignore:.*has no policy contract")


def _save(path: Path, nodes, inputs, outputs, inits) -> Path:
    import onnx

    graph = helper.make_graph(nodes, path.stem, inputs, outputs, inits)
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), path)
    return path


def _matmul_policy(path: Path, in_shape: list, out_shape: list, w_shape=(23, 8)) -> Path:
    x = helper.make_tensor_value_info("state", TensorProto.FLOAT, in_shape)
    y = helper.make_tensor_value_info("action", TensorProto.FLOAT, out_shape)
    w = helper.make_tensor(
        "w", TensorProto.FLOAT, list(w_shape), np.zeros(np.prod(w_shape)).tolist()
    )
    return _save(path, [helper.make_node("MatMul", ["state", "w"], ["action"])], [x], [y], [w])


def _lying_policy(path: Path) -> Path:
    """Declares [batch, 8] but returns 9 values: the width comes from the data (a Slice whose
    end is computed from the state), so no shape inference can catch it; only running can."""
    x = helper.make_tensor_value_info("state", TensorProto.FLOAT, ["batch", 23])
    y = helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", 8])
    w = helper.make_tensor("w", TensorProto.FLOAT, [23, 16], np.zeros(23 * 16).tolist())
    zero = helper.make_tensor("zero", TensorProto.FLOAT, [1], [0.0])
    nine = helper.make_tensor("nine", TensorProto.INT64, [1], [9])
    start = helper.make_tensor("start", TensorProto.INT64, [1], [0])
    axis = helper.make_tensor("axis", TensorProto.INT64, [1], [1])
    nodes = [
        helper.make_node("MatMul", ["state", "w"], ["z"]),
        helper.make_node("Mul", ["state", "zero"], ["s0"]),
        helper.make_node("ReduceSum", ["s0"], ["r"], keepdims=0),
        helper.make_node("Cast", ["r"], ["ri"], to=TensorProto.INT64),
        helper.make_node("Reshape", ["ri", "axis"], ["r1"]),
        helper.make_node("Add", ["r1", "nine"], ["end"]),
        helper.make_node("Slice", ["z", "start", "end", "axis"], ["action"]),
    ]
    return _save(path, nodes, [x], [y], [w, zero, nine, start, axis])


@pytest.fixture(scope="module")
def bad(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("bad")
    out = {
        "rank3": _matmul_policy(d / "rank3.onnx", ["batch", 1, 23], ["batch", 1, 8]),
        "batch2": _matmul_policy(d / "batch2.onnx", [2, 23], [2, 8]),
        "wide_out": _matmul_policy(d / "wide_out.onnx", ["batch", 23], ["batch", 9], (23, 9)),
        "lying": _lying_policy(d / "lying.onnx"),
        "ok_batch1": _matmul_policy(d / "ok1.onnx", [1, 23], [1, 8]),
    }
    # finite shapes, but NaN on the neutral state: log(0 * s) = -inf ... * 0 = NaN
    x = helper.make_tensor_value_info("state", TensorProto.FLOAT, ["batch", 23])
    y = helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", 8])
    w = helper.make_tensor("w", TensorProto.FLOAT, [23, 8], np.zeros(23 * 8).tolist())
    minus = helper.make_tensor("minus", TensorProto.FLOAT, [1], [-1.0])
    nodes = [
        helper.make_node("MatMul", ["state", "w"], ["z"]),
        helper.make_node("Add", ["z", "minus"], ["m"]),
        helper.make_node("Sqrt", ["m"], ["action"]),
    ]
    out["nan_at_rest"] = _save(d / "nan_at_rest.onnx", nodes, [x], [y], [w, minus])
    return out


@pytest.mark.parametrize(
    ("name", "words"),
    [
        ("rank3", "rank 3"),
        ("batch2", "fixed batch of 2"),
        ("wide_out", "9 outputs"),
        ("lying", "returned 9 values"),
        ("nan_at_rest", "non-finite"),
    ],
)
def test_bad_signatures_are_refused_at_load(bad: dict[str, Path], name: str, words: str) -> None:
    with pytest.raises(PolicyLoadError, match=words):
        OnnxPolicy(bad[name]).check_inference()


def test_batch_of_one_and_symbolic_batch_are_fine(bad: dict[str, Path]) -> None:
    y = OnnxPolicy(bad["ok_batch1"]).check_inference()
    assert y.shape == (8,) and np.all(y == 0.0)


@pytest.mark.parametrize("name", ["rank3", "batch2", "lying", "nan_at_rest"])
def test_deploy_refuses_them_before_opening_the_port(
    bad: dict[str, Path], name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    # the port does not exist: step 1 (the policy file) must refuse before step 2 looks at it
    rc = cli_main(["deploy", str(bad[name]), "--port", "/nonexistent/tty", "--json", "--quiet"])
    out = capsys.readouterr()
    assert rc == 2, out
    assert "refused before arming" in out.err and "no such port" not in out.err


def test_neutral_state_is_make_states_standing_robot() -> None:
    from rat_hil.core.cluster import ClusterState
    from rat_hil.sim.env import make_state

    cluster = ClusterState(
        cluster_id=0,
        vel=np.zeros(3, np.float32),
        gyro=np.zeros(3, np.float32),
        quat=np.array([1, 0, 0, 0], np.float32),
        contact=np.ones(4, bool),
        n_air=0,
        n_ticks=5,
    )
    assert np.array_equal(neutral_state(), make_state(np.zeros(8), 0.0, cluster))


def test_act_never_turns_inf_into_one(tmp_path: Path) -> None:
    """act() (run/evaluate) keeps a non-finite output non-finite; act_raw() is untouched."""
    x = helper.make_tensor_value_info("state", TensorProto.FLOAT, ["batch", 23])
    y = helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", 8])
    big = helper.make_tensor(
        "big", TensorProto.FLOAT, [8], [np.inf, -np.inf, 3.0, -3.0, 0.5, 0, 0, 0]
    )
    w = helper.make_tensor("w", TensorProto.FLOAT, [23, 8], np.zeros(23 * 8).tolist())
    nodes = [
        helper.make_node("MatMul", ["state", "w"], ["z"]),
        helper.make_node("Add", ["z", "big"], ["action"]),
    ]
    policy = OnnxPolicy(_save(tmp_path / "inf.onnx", nodes, [x], [y], [w, big]))
    raw = policy.act_raw(neutral_state())
    assert raw[0] == np.inf and raw[1] == -np.inf and raw[2] == 3.0
    a = policy.act(neutral_state())
    assert np.isnan(a[0]) and np.isnan(a[1]) and a[2] == 1.0 and a[3] == -1.0 and a[4] == 0.5
