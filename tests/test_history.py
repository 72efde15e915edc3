"""A history of K cluster states (issue 29 item 2, training and export side): the ring, the
env's observation, the ONNX and C policy with the history input (C == ONNX == torch), the
contract's record of it and its refusal of a runtime that feeds another history."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import pytest

from rat_hil.core.config import N_SERVOS, STATE_SIZE
from rat_hil.core.contract import SCHEMA_HISTORY, ContractMismatch, PolicyContract
from rat_hil.core.history import HISTORY_INPUT, HistoryRing, history_spec
from rat_hil.policy.runtime import OnnxPolicy, PolicyLoadError, load_policy_for_robot
from rat_hil.policy.states import ort_run, random_states
from rat_hil.sim.env import OBS_LAYOUT, RatEnv
from rat_hil.training.parity import TOLERANCE, parity

K = 3


def test_ring_is_newest_first_and_filled_with_the_first_state() -> None:
    ring = HistoryRing(K, width=2)
    s = [np.full(2, i, np.float32) for i in range(6)]
    assert ring.empty
    np.testing.assert_array_equal(ring.view(s[0]), np.zeros(2 * K) + 0)  # s_0 everywhere
    ring.push(s[0])
    np.testing.assert_array_equal(ring.view(), [0, 0, 0, 0, 0, 0])
    for i in (1, 2, 3, 4):
        ring.push(s[i])
    np.testing.assert_array_equal(ring.view(), [4, 4, 3, 3, 2, 2])
    ring.reset()
    np.testing.assert_array_equal(ring.view(s[5]), [5] * 6)
    with pytest.raises(RuntimeError, match="first state"):
        HistoryRing(1).view()


@pytest.mark.parametrize("seed", [0, 1])
def test_env_observation_is_the_state_then_its_ring(seed: int) -> None:
    """s_t is the history-free env's state bit for bit; the ring after it is s_{t-1} ...
    s_{t-K} with the reset state in the slots before the episode's start."""
    plain = RatEnv("planks", obs_mode="estimated", episode_ticks=60)
    hist = RatEnv("planks", obs_mode="estimated", episode_ticks=60, history=K)
    assert hist.observation_space.shape == (STATE_SIZE * (K + 1),)
    rng = np.random.default_rng(seed)
    past: list[np.ndarray] = []
    for episode in range(2):  # the second episode must not see the first's states
        a, _ = plain.reset(seed=seed + 10 * episode)
        b, _ = hist.reset(seed=seed + 10 * episode)
        past = [a] * K
        for _ in range(15):
            np.testing.assert_array_equal(b[:STATE_SIZE], a)
            np.testing.assert_array_equal(b[STATE_SIZE:], np.concatenate(past))
            past = [a, *past[:-1]]
            act = rng.uniform(-1, 1, N_SERVOS)
            a, *_ = plain.step(act)
            b, *_ = hist.step(act)
    plain.close()
    hist.close()


@pytest.fixture(scope="module")
def history_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A tiny run with --history K: its checkpoint and exported ONNX."""
    from rat_hil.training.config import TrainConfig
    from rat_hil.training.learner import Trainer

    out = tmp_path_factory.mktemp("hist_run")
    cfg = TrainConfig(
        terrain="plane",
        steps=128,
        seed=3,
        obs_mode="estimated",
        n_envs=2,
        buffer_size=64,
        minibatch=32,
        epochs=2,
        episode_ticks=150,
        history=K,
    )
    tr = Trainer(cfg, out, resume=False)
    tr.train()
    return out / "checkpoint.pt", tr.export_onnx()


def _recorded(n: int, seed: int = 0) -> np.ndarray:
    """Observations with history from the twin under random actions (the parity's states)."""
    env = RatEnv("plane", obs_mode="estimated", episode_ticks=300, history=K)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    while len(out) < n:
        obs, _, term, trunc, _ = env.step(rng.uniform(-0.5, 0.5, N_SERVOS))
        out.append(obs)
        if term or trunc:
            obs, _ = env.reset(seed=seed + len(out))
            out.append(obs)
    env.close()
    return np.asarray(out[:n], np.float32)


def test_export_records_the_history(history_run: tuple[Path, Path]) -> None:
    _, path = history_run
    model = onnx.load(str(path))
    names = [i.name for i in model.graph.input]
    assert names == ["state", HISTORY_INPUT]
    dims = [d.dim_value for d in model.graph.input[1].type.tensor_type.shape.dim]
    assert dims[1] == K * STATE_SIZE
    contract = PolicyContract.from_metadata({p.key: p.value for p in model.metadata_props})
    assert contract is not None and contract.history == history_spec(K)
    assert contract.history["order"] == "newest_first" and contract.history_len == K
    assert contract.schema == SCHEMA_HISTORY  # an older runtime refuses it as newer
    assert len(contract.obs_mean or ()) == STATE_SIZE * (K + 1)


def test_c_equals_onnx_equals_torch_with_history(
    history_run: tuple[Path, Path], tmp_path: Path
) -> None:
    from rat_hil.policy.to_c import onnx_to_c
    from rat_hil.training.export import torch_module

    ckpt, path = history_run
    c_dir = tmp_path / "c"
    onnx_to_c(path, c_dir, vectors=4)
    header = (c_dir / "policy.h").read_text()
    assert f"#define RATFW_POLICY_HISTORY_LEN {K}" in header
    assert "const float hist[RATFW_POLICY_N_HISTORY]" in header
    assert "k_ratfw_policy_vec_hist" in (c_dir / "policy_vectors.h").read_text()
    rng = np.random.default_rng(1)
    states = np.concatenate(
        [
            _recorded(400),
            random_states(1600 * (K + 1), rng).reshape(1600, -1),
        ]
    )
    report = parity(path, states, torch_module=torch_module(ckpt), c_dir=c_dir)
    assert report["ok"], report
    assert report["ort_vs_c_max_abs"] <= TOLERANCE
    assert report["torch_vs_ort_max_abs"] <= TOLERANCE
    # the history matters: the same states with another history give other actions
    shuffled = states.copy()
    shuffled[:, STATE_SIZE:] = shuffled[::-1, STATE_SIZE:]
    assert np.max(np.abs(ort_run(path, shuffled) - ort_run(path, states))) > 1e-4


def test_onnx_policy_feeds_the_envs_history(history_run: tuple[Path, Path]) -> None:
    """OnnxPolicy given s_t alone (as run and evaluate give it) builds the same history as
    the training env: its action equals onnxruntime's on the env's observation, over two
    episodes with reset() between them."""
    _, path = history_run
    policy = OnnxPolicy(path)
    env = RatEnv("plane", obs_mode="estimated", episode_ticks=100, history=K)
    for episode in range(2):
        obs, _ = env.reset(seed=episode)
        policy.reset()
        for _ in range(12):
            a = policy.act(obs[:STATE_SIZE])
            want = np.clip(ort_run(path, obs[None])[0].astype(np.float64), -1, 1)
            np.testing.assert_array_equal(a, want)
            obs, *_ = env.step(a)
    env.close()
    policy.check_inference()  # a neutral state's own history, the ring untouched


def _sim_info() -> object:
    from rat_hil.core.config import TimingConfig
    from rat_hil.robot.sim import SimRobot

    robot = SimRobot("plane", TimingConfig(60.0, 5, "estimated"))
    info = robot.info
    robot.close()
    return info


def test_contract_refuses_a_history_mismatch(history_run: tuple[Path, Path]) -> None:
    _, path = history_run
    info = _sim_info()
    # deploy's loop feeds no history: refused, before anything is armed, naming the fix
    with pytest.raises(ContractMismatch) as exc:
        load_policy_for_robot(path, info)  # type: ignore[arg-type]
    msg = str(exc.value)
    assert f"history: the policy takes the last {K} cluster states (newest_first" in msg
    assert "this runtime feeds no history" in msg and "HistoryRing" in msg
    with pytest.raises(
        ContractMismatch, match=f"feeds the last {K + 1} cluster states.*--history {K + 1}"
    ):
        load_policy_for_robot(path, info, history=K + 1)  # type: ignore[arg-type]
    spec = dict(history_spec(K) or {}) | {"order": "oldest_first"}
    with pytest.raises(ContractMismatch, match="oldest_first"):
        load_policy_for_robot(path, info, history=spec)  # type: ignore[arg-type]
    load_policy_for_robot(path, info, history=K)  # type: ignore[arg-type]  # fits
    # a policy without history, a runtime that feeds one
    plain = PolicyContract(obs_layout=OBS_LAYOUT, n_step=5, obs_mode="estimated", tick_hz=60.0)
    problems = plain.mismatches(info, history=2)  # type: ignore[arg-type]
    assert any(p.startswith("history: the policy takes no history") for p in problems)


def test_a_graph_that_contradicts_its_contracts_history_is_refused(
    history_run: tuple[Path, Path], tmp_path: Path
) -> None:
    from rat_hil.core.contract import write_contract

    _, path = history_run
    lying = tmp_path / "lying.onnx"
    lying.write_bytes(path.read_bytes())
    c = OnnxPolicy(path).contract
    assert c is not None
    from dataclasses import replace

    write_contract(lying, replace(c, history=history_spec(K - 1)))
    with pytest.raises(
        PolicyLoadError,
        match=rf"history input 'history' has shape .*"
        rf"{(K - 1) * STATE_SIZE}",
    ):
        OnnxPolicy(lying)
    write_contract(lying, replace(c, history=None))
    with pytest.raises(PolicyLoadError, match="expected 1 input.*no history"):
        OnnxPolicy(lying)


def test_export_cli_writes_c_with_history(history_run: tuple[Path, Path], tmp_path: Path) -> None:
    from rat_hil.cli.main import main

    ckpt, _ = history_run
    out = tmp_path / "p.onnx"
    rc = main(["export", str(ckpt), "-o", str(out), "--c", str(tmp_path / "c"), "--json"])
    assert rc == 0
    assert "RATFW_POLICY_HISTORY_LEN 3" in (tmp_path / "c" / "policy.h").read_text()
    assert OnnxPolicy(out).contract.history_len == K  # type: ignore[union-attr]
