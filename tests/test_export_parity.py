"""Parity of one policy as torch, onnxruntime and generated C, to 1e-5 on 10,000 states.

States: 2,000 recorded from a twin rollout (the open-loop gait on the plane) and 8,000 random
ones that also exceed the training range. The policy is a randomly initialised network of the
learner's architecture (rat_hil.training.stand_in.random_checkpoint) exported with
`rat-hil export`, and each shipped policy when there is one.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import mujoco_twin
from rat_hil.cli.main import main as cli
from rat_hil.policies import shipped_policy
from rat_hil.policy.to_c import onnx_to_c
from rat_hil.training.export import torch_module
from rat_hil.training.parity import (
    TOLERANCE,
    build_c,
    max_abs,
    ort_run,
    random_states,
    recorded_states,
    torch_run,
)
from rat_hil.training.stand_in import random_checkpoint

N_STATES, N_RECORDED = 10_000, 2_000


@pytest.fixture(scope="module")
def states() -> np.ndarray:
    rec = recorded_states(N_RECORDED, "plane", seed=0)
    x = np.concatenate([rec, random_states(N_STATES - N_RECORDED, np.random.default_rng(1))])
    assert x.shape == (N_STATES, 23) and x.dtype == np.float32
    return x


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    tmp = tmp_path_factory.mktemp("export")
    ckpt = random_checkpoint(tmp / "run" / "checkpoint.pt", seed=3)
    onnx_path, c_dir = tmp / "policy.onnx", tmp / "c"
    assert cli(["export", str(ckpt), "-o", str(onnx_path), "--c", str(c_dir), "--no-check"]) == 0
    return ckpt, onnx_path, c_dir


def test_torch_ort_c_agree_on_10000_states(
    exported: tuple[Path, Path, Path], states: np.ndarray, tmp_path: Path
) -> None:
    ckpt, onnx_path, c_dir = exported
    y_torch = torch_run(torch_module(ckpt), states)
    y_ort = ort_run(onnx_path, states)
    y_c = build_c(c_dir, workdir=tmp_path).run(states)
    # Not a trivial policy: actions spread over the range, some clipped.
    assert y_ort.std() > 0.2 and np.mean(np.abs(y_ort) == 1.0) > 0.01
    errors = {
        "torch-ort": max_abs(y_torch, y_ort),
        "ort-c": max_abs(y_ort, y_c),
        "torch-c": max_abs(y_torch, y_c),
    }
    print(errors)
    assert all(e <= TOLERANCE for e in errors.values()), errors
    # The recorded part on its own too (the states a deployed policy actually sees).
    assert max_abs(y_ort[:N_RECORDED], y_c[:N_RECORDED]) <= TOLERANCE


def test_libm_tanh_variant_agrees(
    exported: tuple[Path, Path, Path], states: np.ndarray, tmp_path: Path
) -> None:
    _, onnx_path, c_dir = exported
    lib = build_c(c_dir, workdir=tmp_path, extra_flags=["-DRATFW_POLICY_USE_LIBM", "-lm"])
    assert max_abs(ort_run(onnx_path, states), lib.run(states)) <= TOLERANCE


def test_own_tanh_error_bound(exported: tuple[Path, Path, Path], tmp_path: Path) -> None:
    lib = build_c(exported[2], workdir=tmp_path)
    x = np.concatenate(
        [
            np.linspace(-12, 12, 100_001, dtype=np.float32),
            np.float32(2.0) ** -np.arange(1, 60, dtype=np.float32),
            -(np.float32(2.0) ** -np.arange(1, 60, dtype=np.float32)),
            np.array([0.0, 2.44140625e-04, 9.0, -9.0, 1e30, -1e30], np.float32),
        ]
    )
    err = np.abs(lib.tanh(x).astype(np.float64) - np.tanh(x.astype(np.float64)))
    assert err.max() < 2.5e-7, (err.max(), x[err.argmax()])


def test_generated_c_is_freestanding(exported: tuple[Path, Path, Path]) -> None:
    src = (exported[2] / "policy.c").read_text()
    header = (exported[2] / "policy.h").read_text()
    includes = re.findall(r"#include\s+(\S+)", src + header)
    assert includes == ['"policy.h"', "<math.h>"]  # math.h only under RATFW_POLICY_USE_LIBM
    assert "#ifdef RATFW_POLICY_USE_LIBM\n#include <math.h>" in src
    for word in ("malloc", "free(", "double", "printf"):
        assert word not in src
    assert "static const float k_w" in src  # weights in flash
    assert "void ratfw_policy_run(const float in[RATFW_POLICY_N_IN]" in header
    assert "#define RATFW_POLICY_N_STEP 5" in header


def test_c_vectors_header_matches(exported: tuple[Path, Path, Path]) -> None:
    text = (exported[2] / "policy_vectors.h").read_text()
    assert "#define RATFW_POLICY_N_VECTORS 16" in text


# one architecture for every scene: the plane's in the default run, the others extended
@pytest.mark.parametrize(
    "terrain",
    [
        t if t == "plane" else pytest.param(t, marks=pytest.mark.extended)
        for t in mujoco_twin.SCENES
    ],
)
def test_shipped_policy_ort_vs_c(terrain: str, tmp_path: Path) -> None:
    path = shipped_policy(terrain)
    if path is None:
        pytest.skip(f"no shipped policy for {terrain} yet")
    rec = recorded_states(N_RECORDED, terrain, policy=path)
    x = np.concatenate([rec, random_states(N_STATES - N_RECORDED, np.random.default_rng(2))])
    onnx_to_c(path, tmp_path / "c")
    y_c = build_c(tmp_path / "c", workdir=tmp_path).run(x)
    assert max_abs(ort_run(path, x), y_c) <= TOLERANCE


def test_other_mlp_ops_match_onnxruntime(tmp_path: Path) -> None:
    """MatMul + Add, Relu, Sigmoid, Mul, constant-left Sub, one-sided Clip, Identity."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    rng = np.random.default_rng(5)

    def const(name: str, a: np.ndarray) -> onnx.TensorProto:
        return numpy_helper.from_array(np.asarray(a, np.float32), name)

    inits = [
        const("w1", rng.normal(0, 0.4, (23, 32))),
        const("b1", rng.normal(0, 0.1, 32)),
        const("s", rng.uniform(0.5, 2, 32)),
        const("c", [0.25]),
        const("w2", rng.normal(0, 0.4, (32, 8))),
        const("lo", -0.5),
    ]
    nodes = [
        helper.make_node("MatMul", ["state", "w1"], ["m"]),
        helper.make_node("Add", ["m", "b1"], ["a"]),
        helper.make_node("Relu", ["a"], ["r"]),
        helper.make_node("Mul", ["r", "s"], ["p"]),
        helper.make_node("Sub", ["c", "p"], ["q"]),  # constant on the left
        helper.make_node("Sigmoid", ["q"], ["g"]),
        helper.make_node("Identity", ["g"], ["g2"]),
        helper.make_node("Gemm", ["g2", "w2"], ["y"], alpha=0.5),
        helper.make_node("Clip", ["y", "lo", ""], ["action"]),
    ]
    graph = helper.make_graph(
        nodes,
        "ops",
        [helper.make_tensor_value_info("state", TensorProto.FLOAT, ["batch", 23])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", 8])],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    path = tmp_path / "ops.onnx"
    onnx.save(model, str(path))
    onnx_to_c(path, tmp_path / "c")
    x = random_states(5000, np.random.default_rng(6))
    y_ort = ort_run(path, x)
    assert np.mean(y_ort == -0.5) > 0.01  # the clip is active
    assert max_abs(y_ort, build_c(tmp_path / "c", workdir=tmp_path).run(x)) <= TOLERANCE


def test_firmware_policy_builds_and_on_board_loop_matches_host(
    exported: tuple[Path, Path, Path], tmp_path: Path
) -> None:
    """firmware/policy with CMake: the generated C against ORT vectors, and the on-board loop
    (state building + reward + policy in C) against the host loop on twin clusters."""
    import shutil
    import subprocess

    from export.autonomous_vectors import record, write_header

    if shutil.which("cmake") is None:
        pytest.skip("cmake not installed")
    _, onnx_path, c_dir = exported
    gen = tmp_path / "gen"
    shutil.copytree(c_dir, gen)
    data = record(onnx_path, clusters=200, episode_ticks=400)
    assert data["reset"].sum() >= 2  # crosses an episode boundary
    write_header(data, gen / "autonomous_vectors.h", onnx_path.name)
    src = Path(__file__).resolve().parents[1] / "firmware" / "policy"
    build = tmp_path / "build"
    for cmd in (
        ["cmake", "-S", str(src), "-B", str(build), f"-DRATFW_POLICY_DIR={gen}"],
        ["cmake", "--build", str(build), "-j", "2"],
        ["ctest", "--test-dir", str(build), "--output-on-failure"],
    ):
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert "2 tests passed" in res.stdout or "100% tests passed" in res.stdout
