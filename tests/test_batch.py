"""Batched stepping (issue 29 item 4): a time cluster as one mujoco.rollout call and the
batched, threaded runner give the single env's transitions bit for bit."""

from __future__ import annotations

import functools
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from rat_hil.core.cluster import ClusterState, TimeCluster
from rat_hil.core.config import N_SERVOS, TimingConfig
from rat_hil.robot.sim import ACTION_TO_RAD, SimRobot
from rat_hil.training.batch import BatchRunner
from rat_hil.training.learner import make_rat_env
from rat_hil.training.vec import VecRunner

RANDOMIZATION = Path(__file__).resolve().parents[1] / "rat_hil/training/randomization.toml"


def _rand_json(legs: list[str] | None = None) -> str:
    """The default ranges as JSON; `legs`: [twin] legs drawn per episode from these."""
    with RANDOMIZATION.open("rb") as f:
        d = tomllib.load(f)
    if legs is not None:
        d["twin"]["legs"] = legs
    return json.dumps(d)


def tick_by_tick_cluster(robot: SimRobot, action: np.ndarray) -> ClusterState:
    """The reference: SimRobot's cluster as the SITL runs it, one step_tick, read_sample and
    TimeCluster.add per tick, and the C estimator's step() per tick (the code SimRobot ran
    before its clusters became one rollout call)."""
    twin = robot.twin
    targets = action * ACTION_TO_RAD
    twin.set_servo_targets(targets)
    commanded = robot.commanded_angles(action)
    for _ in range(robot.timing.n_step):
        twin.step_tick()
        s = twin.read_sample()
        if robot._estimator is not None:
            robot._truth_cluster.add(s)
            est = robot._estimator.step(s.imu_acc, s.imu_gyro, s.contact, commanded)
            robot._cluster.add(
                type(s)(s.t, s.acc, est.gyro, est.vel, est.quat, s.foot_force, s.contact)
            )
        else:
            robot._cluster.add(s)
    state = robot._cluster.close(robot._cluster_id)
    if robot._truth_cluster is not None:
        truth = robot._truth_cluster.close(robot._cluster_id)
        state.truth.update(vel=truth.vel, gyro=truth.gyro, quat=truth.quat)
    robot._cluster_id += 1
    state.truth["position"] = twin.trunk_position().copy()
    return state


def _same_cluster(a: ClusterState, b: ClusterState) -> None:
    for f in ("vel", "gyro", "quat", "contact"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    assert (a.n_air, a.n_ticks) == (b.n_air, b.n_ticks)
    for k in ("vel", "gyro", "quat", "position"):
        if k in b.truth:
            np.testing.assert_array_equal(a.truth[k], b.truth[k], err_msg=f"truth {k}")


@pytest.mark.parametrize("obs_mode", ["mean", "last", "estimated"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cluster_rollout_is_tick_by_tick(obs_mode: str, seed: int) -> None:
    from rat_hil.sim.randomization import Randomization

    params = Randomization.from_dict(json.loads(_rand_json())).sample(seed) if seed else None
    robots = [
        SimRobot("planks", TimingConfig(60.0, 5, obs_mode), reset_noise=0.02, twin_params=params)
        for _ in range(2)
    ]
    for r in robots:
        r.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(40):
        a = rng.uniform(-1, 1, N_SERVOS)
        _same_cluster(robots[0].step(a), tick_by_tick_cluster(robots[1], a))
    np.testing.assert_array_equal(robots[0].twin.data.qpos, robots[1].twin.data.qpos)
    for r in robots:
        r.close()


def test_time_cluster_add_ticks_is_add() -> None:
    rng = np.random.default_rng(3)
    rows = rng.normal(size=(7, 10))
    contact = rng.random((7, 4)) < 0.3
    for mode in ("mean", "last"):
        a, b = TimeCluster(mode), TimeCluster(mode)
        a.add_ticks(rows[:, :3], rows[:, 3:6], rows[:, 6:], contact)
        for r, c in zip(rows, contact, strict=True):
            b.add(ClusterState(0, r[:3], r[3:6], r[6:], c, 0, 1))  # a reading's fields
        sa, sb = a.close(0), b.close(0)
        _same_cluster(sa, sb)


def _legs(runner: VecRunner | BatchRunner) -> list[tuple[str, bool]]:
    """Each env's episode legs and whether its twin's model has the realistic soles on."""
    out = []
    for env in runner.envs():
        twin = env.unwrapped.robot.twin
        sole = twin.model.geom("fl_sole").id
        out.append((twin.params.legs, bool(twin.model.geom_conaffinity[sole])))
    return out


def _transitions(runner: VecRunner | BatchRunner, steps: int, seed: int) -> list[tuple]:
    rng = np.random.default_rng(seed)
    out: list[tuple] = [(runner.reset(),), tuple(_legs(runner))]
    for _ in range(steps):
        a = rng.uniform(-1, 1, (runner.n_envs, N_SERVOS)).astype(np.float32)
        out.append(tuple(runner.step(a)))
        out.append(tuple(_legs(runner)))
    out.append((runner.episodes(),))
    runner.close()
    return out


def _assert_same(x: object, y: object) -> None:
    if isinstance(x, np.ndarray):
        assert isinstance(y, np.ndarray) and x.dtype == y.dtype
        np.testing.assert_array_equal(x, y)
    elif isinstance(x, (tuple, list)):
        assert type(x) is type(y) and len(x) == len(y)  # type: ignore[arg-type]
        for a, b in zip(x, y, strict=True):  # type: ignore[call-overload]
            _assert_same(a, b)
    elif x is not None and hasattr(x, "__dataclass_fields__"):
        assert x == y or all(
            _assert_same(getattr(x, f), getattr(y, f)) is None for f in x.__dataclass_fields__
        )
    else:
        assert x == y or (x != x and y != y), (x, y)  # NaN == NaN here


@pytest.mark.parametrize(
    ("obs_mode", "randomized", "n_envs", "threads", "seed"),
    [
        ("mean", "", 1, 1, 0),
        ("mean", "", 3, 2, 1),
        ("estimated", "fixed", 1, 1, 2),
        ("estimated", "fixed", 4, 2, 3),
        ("estimated", "", 5, 3, 4),
        ("estimated", "legs", 4, 2, 5),
        ("mean", "legs", 3, 2, 6),
        ("last", "fixed", 3, 2, 7),
        ("estimated", "fixed", 8, 2, 8),  # groups of 4: latency and dead band in each
    ],
)
def test_batched_transitions_are_the_single_envs(
    obs_mode: str, randomized: str, n_envs: int, threads: int, seed: int
) -> None:
    """Same seeds, same actions: every StepResult (obs, reward, done flags, final obs,
    episode record), each env's legs after every step and the episode counters equal
    VecRunner's, with short episodes so that auto-resets (and, randomised, new twins) happen
    inside the run. "legs": the legs drawn per episode too, both variants coming up."""
    rand = {"": "", "fixed": _rand_json(), "legs": _rand_json(["legacy", "realistic"])}
    env_fn = functools.partial(
        make_rat_env, "planks", 5, obs_mode, 60.0, 60, 0.02, rand[randomized], "legacy"
    )
    ref = _transitions(VecRunner(env_fn, n_envs, 1, seed), 30, seed)
    runner = BatchRunner(env_fn, n_envs, threads, seed)
    assert runner._batch is not None  # vectorised, not env by env
    got = _transitions(runner, 30, seed)
    _assert_same(got, ref)
    seen = {legs for row in ref[1::2] if isinstance(row[0], tuple) for legs in row}
    # each env's model has the soles on exactly when its episode's legs are realistic
    assert all(on == (legs == "realistic") for legs, on in seen)
    if randomized == "legs":
        assert {legs for legs, _ in seen} == {"legacy", "realistic"}, seen


@pytest.mark.parametrize(
    ("obs_mode", "history", "privileged"),
    [("estimated", 0, True), ("estimated", 3, False), ("mean", 2, True)],
)
def test_batched_history_and_privileged_envs_are_the_single_envs(
    obs_mode: str, history: int, privileged: bool
) -> None:
    """A student's history ring and a teacher's privileged features (both built from the env
    after its step) through the vectorised step, with the deployable randomisation (its
    nominal share: unperturbed twins beside drawn ones) on stairs."""
    with (RANDOMIZATION.parent / "randomization_deploy.toml").open("rb") as f:
        rand = json.dumps(tomllib.load(f))
    env_fn = functools.partial(
        make_rat_env, "stairs", 5, obs_mode, 60.0, 60, 0.02, rand, "legacy", history, privileged
    )
    ref = _transitions(VecRunner(env_fn, 4, 1, 9), 40, 9)
    runner = BatchRunner(env_fn, 4, 2, 9)
    assert runner._batch is not None
    _assert_same(_transitions(runner, 40, 9), ref)


def test_envs_the_vectorised_step_cannot_take_are_stepped_one_by_one() -> None:
    """An env whose robot computes something of its own (here its commanded angles, as the
    SITL parity harness sets them) is not vectorised: its group steps env by env, and the
    transitions are still the single env's."""
    from rat_hil.robot.sim import firmware_angles
    from rat_hil.sim.batched import batchable

    def env_fn() -> object:
        env = make_rat_env("planks", 5, "estimated", 60.0, 60, 0.02)
        env.robot.commanded_angles = lambda a: firmware_angles(np.asarray(a) * 0.5)
        return env

    runner = BatchRunner(env_fn, 3, 2, 4)
    assert runner._batch is None
    assert not batchable([env_fn()]) and batchable(
        [make_rat_env("plane", 5, "mean", 60.0, 60, 0.0)]
    )
    _assert_same(_transitions(runner, 20, 4), _transitions(VecRunner(env_fn, 3, 1, 4), 20, 4))


def test_batched_c_calls_are_the_single_calls() -> None:
    """ratfw_host_servo_map_batch and ratfw_host_est_step_batch (one C call for a batch)
    against servo_map per value and CEstimator.step_ticks per estimator."""
    from rat_hil.estimation.c_estimator import CEstimator, step_ticks_batch
    from rat_hil.robot.sim import firmware_angles, firmware_angles_batch

    rng = np.random.default_rng(2)
    actions = rng.uniform(-1.3, 1.3, (50, N_SERVOS))
    want = np.stack([firmware_angles(a) for a in actions])
    np.testing.assert_array_equal(
        firmware_angles_batch(actions).view(np.uint32), want.view(np.uint32)
    )
    a, b = [CEstimator() for _ in range(5)], [CEstimator() for _ in range(5)]
    for _ in range(30):
        acc = rng.normal([0, 0, 9.8], 0.5, (5, 5, 3))
        gyro, contact = rng.normal(0, 0.3, (5, 5, 3)), rng.random((5, 5, 4)) < 0.5
        angles = firmware_angles_batch(rng.uniform(-1, 1, (5, N_SERVOS)))
        got = step_ticks_batch(a, acc, gyro, contact, angles)
        for i, e in enumerate(b):
            for x, y in zip(got, e.step_ticks(acc[i], gyro[i], contact[i], angles[i]), strict=True):
                np.testing.assert_array_equal(x[i].view(np.uint32), y.view(np.uint32))


def test_trainer_with_threads_is_the_trainer(tmp_path: Path) -> None:
    """The learner's whole run (weights, normaliser, curve) is the same with --threads 2 as
    with VecRunner: the batched runner changes where envs run, never the data."""
    import torch

    from rat_hil.training.config import TrainConfig
    from rat_hil.training.learner import Trainer

    out = {}
    for threads in (0, 2):
        cfg = TrainConfig(
            terrain="planks",
            steps=128,
            seed=5,
            obs_mode="estimated",
            n_envs=4,
            buffer_size=64,
            minibatch=32,
            epochs=2,
            episode_ticks=100,
            threads=threads,
        )
        tr = Trainer(cfg, tmp_path / f"t{threads}", resume=False)
        tr.train()
        out[threads] = (tr.model.state_dict(), tr.rms.state_dict(), tr.rows)
    (m0, r0, rows0), (m2, r2, rows2) = out[0], out[2]
    for k in m0:
        assert torch.equal(m0[k], m2[k]), k
    np.testing.assert_array_equal(r0["mean"], r2["mean"])
    np.testing.assert_array_equal(r0["var"], r2["var"])
    drop = {"wall_s", "clusters_per_s"}  # the only columns that may differ: timing

    def kept(rows: list[dict]) -> str:  # as JSON: NaN (no episode ended) equals NaN
        return json.dumps([{k: v for k, v in r.items() if k not in drop} for r in rows])

    assert kept(rows0) == kept(rows2)


@pytest.mark.parametrize("seed", [0, 1])
def test_imu_sample_ticks_is_sample_tick_by_tick(seed: int) -> None:
    from mujoco_twin.imu import ImuModel, ImuSpec

    spec = ImuSpec(mount_rpy_deg=(1.5, -2.0, 4.0), gyro_offset=(0.01, 0.0, -0.02))
    a, b = ImuModel(spec, 480.0), ImuModel(spec, 480.0)
    a.reset(seed)
    b.reset(seed)
    exact = np.random.default_rng(seed).normal(0, 5, (5, 8, 6))
    ref = np.stack([a.sample(np.ascontiguousarray(e)) for e in exact])
    np.testing.assert_array_equal(b.sample_ticks(exact), ref)
    np.testing.assert_array_equal(a.bias, b.bias)
    np.testing.assert_array_equal(a.sample(exact[0]), b.sample(exact[0]))  # same stream after


def test_overlapped_updates_are_deterministic(tmp_path: Path) -> None:
    """--overlap (each update while the next buffer is collected by the policy before it):
    two runs give the same weights and curve, and the lag makes them differ from the
    serial learner's after the first update."""
    import torch

    from rat_hil.training.config import TrainConfig
    from rat_hil.training.learner import Trainer

    def run(name: str, overlap: bool) -> Trainer:
        cfg = TrainConfig(
            terrain="plane",
            steps=192,
            seed=2,
            n_envs=4,
            buffer_size=64,
            minibatch=32,
            epochs=2,
            episode_ticks=100,
            threads=2,
            overlap=overlap,
        )
        tr = Trainer(cfg, tmp_path / name, resume=False)
        tr.train()
        return tr

    a, b, serial = run("a", True), run("b", True), run("s", False)
    assert a.update == b.update == 3 and a.clusters == 192
    for k, v in a.model.state_dict().items():
        assert torch.equal(v, b.model.state_dict()[k]), k
    assert json.dumps(a.rows[0]["ep_reward"]) == json.dumps(serial.rows[0]["ep_reward"])
    assert not torch.equal(a.model.mu[0].weight, serial.model.mu[0].weight)
