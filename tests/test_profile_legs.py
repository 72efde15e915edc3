"""A twin profile's estimator leg table and servo model (issue 30 item 4): fitted on the
profile's twin (rat_hil.sim.fit_legs --twin, which also records the twin's servo model),
kept in the profile (its hash, the TOML round trip, the old profile kept), bad tables and
models refused with the reason, and reaching the estimated observation of evaluate/train
through profile_env_kwargs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rat_hil.estimation.params import DEFAULT_PARAMS
from rat_hil.protocol import leg_table_hash, servo_model_hash
from rat_hil.sim import fit_legs
from rat_hil.sim import profile as tp
from rat_hil.sim.evaluation import profile_env_kwargs
from rat_hil.sim.profile_space import values_of

pytestmark = pytest.mark.timeout(300)

ROBOT = "0000002a"
DEFAULT_HASH = 0xD190C86D  # docs/protocol.md section 8


def _profile(legs: np.ndarray | None = None, variant: str = "realistic") -> tp.TwinProfile:
    from mujoco_twin.params import PROFILES

    values = values_of(PROFILES[variant])
    return tp.TwinProfile(ROBOT, values, legs=None if legs is None else legs.tolist())


def test_a_profile_without_legs_expects_the_generated_table() -> None:
    prof = _profile()
    assert prof.legs is None and prof.leg_table_hash() == DEFAULT_HASH
    assert "estimator" not in prof.content()  # the hash of older profiles is unchanged
    # the servo model: none recorded, that of the profile's servos (the realistic twin's
    # MG90S behind a 50 Hz frame: one tick of latency), the shipped joint lag
    want = DEFAULT_PARAMS.with_servo_of(prof.twin_params())
    assert prof.servo_model() == want.servo_model() and want.servo_latency_ticks == 1
    assert prof.servo_model_hash() == servo_model_hash(*want.servo_model())
    assert prof.estimator_params() == want and want.legs is None


def test_the_leg_table_round_trips_in_the_profile(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("RAT_HIL_DATA_DIR", str(tmp_path))
    table = DEFAULT_PARAMS.leg_table() * 1.03
    plain, fitted = _profile(), _profile(table)
    assert fitted.hash != plain.hash  # the table is part of what the name pins
    path = fitted.write(tmp_path / "p.toml")
    back = tp.load(path)
    assert back.content() == fitted.content() and back.name == fitted.name
    np.testing.assert_array_equal(back.leg_table(), table)
    assert back.leg_table_hash() == leg_table_hash(table) != DEFAULT_HASH
    params = back.estimator_params()
    np.testing.assert_array_equal(params.leg_table(), table)
    # a saved profile with a table reaches the estimated observation of evaluate and train
    tp.save_for_robot(plain)
    report = tp.save_for_robot(fitted)
    assert report.replaced is not None and report.replaced.name == plain.name  # kept
    kwargs = profile_env_kwargs(fitted.name)
    assert kwargs["twin_params"] == fitted.twin_params()
    np.testing.assert_array_equal(kwargs["estimator_params"].leg_table(), table)
    # a profile without a table: its servo model all the same (what deploy uploads)
    params = profile_env_kwargs(plain.name)["estimator_params"]
    assert params.legs is None and params.servo_model() == plain.servo_model()
    assert "estimator_params" not in profile_env_kwargs("realistic")  # a variant: shipped


def test_a_bad_table_is_refused_with_the_reason() -> None:
    bad = DEFAULT_PARAMS.leg_table().copy()
    bad[0, 2, 1] = 3.0
    with pytest.raises(tp.ProfileError, match=r"leg table.*\|c\| <= 1.*fit it again"):
        _profile(bad)
    with pytest.raises(tp.ProfileError, match="shape"):
        _profile(bad[:2])


def test_the_servo_model_round_trips_in_the_profile(tmp_path: Path) -> None:
    plain = _profile()
    servo = {"speed_rad_s": 8.5, "joint_tau_s": 0.012, "latency_ticks": 2}
    recorded = tp.TwinProfile(ROBOT, plain.values, servo=servo)
    assert recorded.hash != plain.hash and recorded.content()["estimator"] == {"servo": servo}
    back = tp.load(recorded.write(tmp_path / "p.toml"))
    assert back.content() == recorded.content() and back.servo == servo
    assert back.servo_model() == (8.5, 0.012, 2) != plain.servo_model()
    params = back.estimator_params()
    assert (params.servo_speed, params.joint_tau, params.servo_latency_ticks) == (8.5, 0.012, 2)


@pytest.mark.parametrize(
    ("servo", "match"),
    [
        ({"speed_rad_s": 0.0, "joint_tau_s": 0.01, "latency_ticks": 0}, "servo_speed"),
        ({"speed_rad_s": 5e3, "joint_tau_s": 0.01, "latency_ticks": 0}, r"servo_speed.*1000"),
        ({"speed_rad_s": 9.0, "joint_tau_s": 2.0, "latency_ticks": 0}, r"joint_tau.*0\.\.1"),
        ({"speed_rad_s": 9.0, "joint_tau_s": 0.01, "latency_ticks": 4}, "latency_ticks"),
        ({"speed_rad_s": 9.0, "joint_tau_s": 0.01}, "keys"),
    ],
)
def test_a_bad_servo_model_is_refused_with_the_reason(servo: dict, match: str) -> None:
    with pytest.raises(tp.ProfileError, match=rf"servo model.*{match}.*fit_legs --twin"):
        tp.TwinProfile(ROBOT, _profile().values, servo=servo)


def test_fit_legs_on_a_profile_gives_that_twins_legs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """On the realistic twin (other leg volumes and servo) the fit is another table than the
    legacy twin's, and fits its stance feet to a few millimetres; --twin saves it as a new
    profile and keeps the old one."""
    monkeypatch.setenv("RAT_HIL_DATA_DIR", str(tmp_path))
    old = _profile()
    tp.save_for_robot(old)
    new = fit_legs.fit_profile(old, ticks_per_run=300, seed=3)
    assert new.legs is not None and new.hash != old.hash and new.values == old.values
    # one profile carries both: the servo model of its servos, recorded
    assert new.servo is not None and new.servo_model() == old.servo_model()
    assert new.servo["latency_ticks"] == 1
    table = new.leg_table()
    assert float(np.abs(table - DEFAULT_PARAMS.leg_table()).max()) > 1e-3
    for leg in range(4):
        assert new.legs_fit[f"leg{leg}_stance_ticks"] > 100
        assert new.legs_fit[f"leg{leg}_rms_mm"] < 10.0
    # the CLI: fits, saves (the old one kept, the change reported) and says how to upload
    assert fit_legs.main(["--twin", ROBOT, "--ticks", "300", "--seed", "3"]) == 0
    out = capsys.readouterr().out
    assert f"replaces {old.name}" in out and f"{DEFAULT_HASH:08x} ->" in out
    assert "--upload-calibration" in out
    assert f"servo model {old.servo_model_hash():08x} ->" in out and "latency 1 ticks" in out
    saved = tp.load_for_robot(ROBOT)
    np.testing.assert_allclose(saved.leg_table(), table)
    assert fit_legs.main(["--twin", "00000bad"]) == 2  # no profile: one line, exit 2
    assert "no twin profile of robot 00000bad" in capsys.readouterr().err


def test_an_unlimited_servo_is_configured_at_the_firmwares_bound() -> None:
    """A twin servo without a speed limit (the identification's t60 = 0) gives a slew that
    never binds, SERVO_SPEED_MAX, which the firmware takes; a finite one is kept."""
    import dataclasses
    import math

    from mujoco_twin.params import TwinParams
    from rat_hil.estimation.params import SERVO_SPEED_MAX

    legacy = TwinParams()
    unlimited = dataclasses.replace(
        legacy, servo=dataclasses.replace(legacy.servo, speed_rad_s=math.inf)
    )
    model = DEFAULT_PARAMS.with_servo_of(unlimited).servo_model()
    assert model == (SERVO_SPEED_MAX, DEFAULT_PARAMS.joint_tau, legacy.servo.latency_ticks)
    assert DEFAULT_PARAMS.with_servo_of(legacy).servo_speed == legacy.servo.speed_rad_s


def _first_observations(env: object, seed: int, clusters: int = 4) -> np.ndarray:
    obs, _ = env.reset(seed=seed)  # type: ignore[attr-defined]
    rows = [obs]
    action = np.full(8, 0.5, np.float32)
    for _ in range(clusters):
        obs, *_ = env.step(action)  # type: ignore[attr-defined]
        rows.append(obs)
    env.close()  # type: ignore[attr-defined]
    return np.array(rows)


def test_training_envs_run_the_robots_estimator(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`rat-hil train --twin`: the envs of a robot's profile observe through the estimator the
    robot's firmware runs once deploy --twin uploaded the profile's servo model and leg table
    (as evaluate runs the policy afterwards), with and without randomisation; a twin variant
    keeps the shipped estimator."""
    from rat_hil.sim.env import RatEnv
    from rat_hil.sim.evaluation import twin_env_kwargs
    from rat_hil.sim.randomization import Randomization
    from rat_hil.training.learner import make_rat_env

    monkeypatch.setenv("RAT_HIL_DATA_DIR", str(tmp_path))
    servo = {"speed_rad_s": 8.5, "joint_tau_s": 0.03, "latency_ticks": 2}
    prof = tp.TwinProfile(
        ROBOT, _profile().values, legs=(DEFAULT_PARAMS.leg_table() * 1.05).tolist(), servo=servo
    )
    tp.save_for_robot(prof)
    kwargs = twin_env_kwargs(prof.name)
    assert kwargs["estimator_params"] == prof.estimator_params()
    assert twin_env_kwargs("realistic")["estimator_params"] is None
    common = ("plane", 5, "estimated", 60.0, 600, 0.0)

    def env(**kw: object) -> RatEnv:  # make_rat_env's env, its twin and estimator given
        return RatEnv(
            "plane", n_step=5, obs_mode="estimated", episode_ticks=600, reset_noise=0.0, **kw
        )

    robot = _first_observations(make_rat_env(*common, "", prof.name), 7)
    want = _first_observations(env(**kwargs), 7)
    np.testing.assert_array_equal(robot, want)
    # the same twin with the shipped estimator observes other velocities (9:12, vel)
    shipped = env(twin_params=prof.twin_params())
    assert np.abs(_first_observations(shipped, 7)[1:, 9:12] - robot[1:, 9:12]).max() > 1e-4
    # randomised: the samples carry the twin, the estimator stays the robot's
    ranges = Path(__file__).resolve().parents[1] / "rat_hil/training/randomization.toml"
    rand = Randomization.from_toml(ranges)
    drawn = _first_observations(make_rat_env(*common, rand.to_json(), prof.name), 7)
    est = prof.estimator_params()
    want = env(randomization=rand, estimator_params=est)
    np.testing.assert_array_equal(drawn, _first_observations(want, 7))
    plain = env(randomization=rand)
    assert np.abs(_first_observations(plain, 7)[1:, 9:12] - drawn[1:, 9:12]).max() > 1e-4
