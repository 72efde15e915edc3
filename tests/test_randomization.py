"""Domain randomisation (rat_hil/sim/randomization.py): seeded, reproducible, within its ranges,
off by default, applied through the twin's parameters, recorded in a trained policy."""

from __future__ import annotations

import json
import tomllib
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from mujoco_twin.params import TwinParams
from rat_hil.sim.env import RatEnv
from rat_hil.sim.randomization import DEFAULT_RANGES, Randomization, nominal_mass_kg


def test_nominal_mass_is_the_models() -> None:
    assert nominal_mass_kg() == pytest.approx(0.2314, abs=1e-6)


def test_samples_are_seeded_and_reproducible() -> None:
    r = Randomization.from_toml()
    assert r.sample(7) == r.sample(7)
    assert r.sample(7) == Randomization.from_toml(DEFAULT_RANGES).sample(7)
    assert len({repr(r.sample(s)) for s in range(20)}) == 20


def test_samples_stay_within_the_ranges_and_cover_them() -> None:
    r = Randomization.from_toml()
    g = r.ranges
    samples = [r.sample(s) for s in range(300)]

    def check(values: list[float], lo_hi: tuple[float, float]) -> None:
        lo, hi = lo_hi
        assert min(values) >= lo and max(values) <= hi
        assert min(values) < lo + 0.1 * (hi - lo) and max(values) > hi - 0.1 * (hi - lo)

    check([p.servo.kp for p in samples], g["servo"]["kp"])
    check([p.servo.stall_torque_nm for p in samples], g["servo"]["stall_torque_nm"])
    check([p.servo.no_load_speed_rad_s for p in samples], g["servo"]["no_load_speed_rad_s"])
    check([p.servo.speed_rad_s for p in samples], g["servo"]["speed_rad_s"])
    check([p.servo.deadband_rad for p in samples], g["servo"]["deadband_rad"])
    assert {p.servo.latency_ticks for p in samples} == {0, 1, 2}
    check([p.mass_scale * nominal_mass_kg() for p in samples], g["body"]["total_mass_kg"])
    check([p.com_shift_x_m for p in samples], g["body"]["com_shift_x_m"])
    check([p.friction_scale for p in samples], g["body"]["friction_scale"])
    check([p.imu_bias_scale for p in samples], g["imu"]["bias_scale"])
    check([p.imu_noise_scale for p in samples], g["imu"]["noise_scale"])
    check([t for p in samples for t in p.imu_tilt_deg], g["imu"]["tilt_deg"])
    check([p.initial_heading_deg for p in samples], g["start"]["heading_deg"])
    for p in samples:  # the DC motor's back-EMF comes from the curve, not kv
        assert p.servo.no_load_speed_rad_s is not None and p.servo.kv == 0.0


def test_bad_ranges_are_refused(tmp_path: Path) -> None:
    d = Randomization.from_toml().as_dict()
    bad = json.loads(json.dumps(d))
    bad["body"]["friction_scale"] = [1.5, 0.5]
    with pytest.raises(ValueError, match="friction_scale"):
        Randomization.from_dict(bad)
    bad = json.loads(json.dumps(d))
    del bad["servo"]["kp"]
    with pytest.raises(ValueError, match="kp"):
        Randomization.from_dict(bad)
    bad = json.loads(json.dumps(d))
    bad["servo"]["latency_ticks"] = [0, 1.5]
    with pytest.raises(ValueError, match="whole"):
        Randomization.from_dict(bad)
    assert Randomization.from_dict(json.loads(Randomization.from_toml().to_json())) == (
        Randomization.from_toml()
    )


def test_env_randomises_per_episode_reproducibly_and_is_off_by_default() -> None:
    plain = RatEnv("plane", episode_ticks=50)
    plain.reset(seed=1)
    assert plain.randomization is None and plain.robot.twin.params == TwinParams()
    r = Randomization.from_toml()
    runs = []
    for _ in range(2):
        env = RatEnv("plane", episode_ticks=50, randomization=r)
        params, obs = [], []
        for seed in (1, 2):
            o, _ = env.reset(seed=seed)
            params.append(env.twin_params)
            obs.append(o)
            o, *_ = env.step(np.full(8, 0.3, np.float32))
            obs.append(o)
        runs.append((params, np.array(obs)))
        env.close()
    assert runs[0][0] == runs[1][0] and runs[0][0][0] != runs[0][0][1]
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    p = runs[0][0][1]
    twin = env.robot.twin  # the sample went into the twin's own parameters
    assert twin.params == p
    base = plain.robot.twin.model
    np.testing.assert_allclose(twin.model.geom_friction, base.geom_friction * p.friction_scale)
    np.testing.assert_allclose(
        twin.model.body_mass.sum() - base.body_mass.sum(),
        (p.mass_scale - 1) * nominal_mass_kg(),
        rtol=1e-9,
    )


def test_trained_policy_records_the_ranges(tmp_path: Path) -> None:
    pytest.importorskip("torch")
    import onnx

    from rat_hil.training.config import TrainConfig
    from rat_hil.training.learner import Trainer

    ranges = Randomization.from_toml().to_json()
    cfg = TrainConfig(
        steps=256,
        seed=0,
        buffer_size=256,
        epochs=1,
        minibatch=256,
        n_envs=2,
        n_workers=1,
        episode_ticks=100,
        randomization=ranges,
    )
    t = Trainer(cfg, tmp_path, resume=False, command="rat-hil train --randomize x")
    t.train()
    meta = {m.key: m.value for m in onnx.load(str(t.export_onnx())).metadata_props}
    assert json.loads(meta["randomization"]) == Randomization.from_toml().as_dict()
    assert json.loads(meta["train_config"])["randomization"] == ranges
    assert asdict(cfg)["randomization"] == ranges


def test_cli_train_refuses_a_bad_ranges_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("torch")
    from rat_hil.cli.main import main

    bad = tmp_path / "r.toml"
    bad.write_text("[servo]\nkp = [1, 2]\n")
    assert main(["train", "--out", str(tmp_path / "run"), "--randomize", str(bad)]) == 2
    assert "randomisation sections" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_legs_setting_reaches_the_twin_and_keeps_the_draws(tmp_path: Path) -> None:
    from dataclasses import replace

    from mujoco_twin.params import TwinParams as TP

    legacy = Randomization.from_toml()
    assert legacy.legs == "legacy" and "twin" not in legacy.as_dict()  # the JSON of before
    text = DEFAULT_RANGES.read_text().replace('legs = "legacy"', 'legs = "realistic"')
    assert text != DEFAULT_RANGES.read_text()
    (tmp_path / "r.toml").write_text(text)
    real = Randomization.from_toml(tmp_path / "r.toml")
    assert real == replace(legacy, legs="realistic")
    for seed in (3, 4):  # seeded, reproducible; only the legs differ from the legacy sample
        p = real.sample(seed)
        assert p == real.sample(seed) and p.legs == "realistic"
        assert p == replace(legacy.sample(seed), legs="realistic")
    # recorded in the metadata JSON and read back from it; old metadata without [twin] is legacy
    assert Randomization.from_dict(json.loads(real.to_json())) == real
    assert real.as_dict()["twin"] == {"legs": "realistic"}
    old = legacy.as_dict()
    assert Randomization.from_dict({**old, "twin": {"legs": "legacy"}}) == legacy
    for bad in ({"legs": "stilts"}, {"legs": "realistic", "mass": 1}):
        with pytest.raises(ValueError, match="twin"):
            Randomization.from_dict({**old, "twin": bad})
    env = RatEnv("plane", episode_ticks=50, randomization=real)
    env.reset(seed=3)
    twin = env.robot.twin
    assert twin.params == env.twin_params and twin.params.legs == "realistic"
    # the realistic volumes collide now: the legacy foot tips do not
    tip = twin.model.geom("fl_tip").id
    sole = twin.model.geom("fl_sole").id
    assert twin.model.geom_conaffinity[tip] == 0 and twin.model.geom_conaffinity[sole] != 0
    env.close()
    assert TP().legs == "legacy"


def test_nominal_share_runs_that_share_on_the_unperturbed_twin() -> None:
    from dataclasses import replace

    from mujoco_twin.params import TwinParams as TP

    base = Randomization.from_toml()
    assert base.nominal_share == 0.0 and "twin" not in base.as_dict()
    mixed = replace(base, nominal_share=0.3)
    seeds = range(400)
    nominal = [
        s
        for s in seeds
        if mixed.sample(s) == TP(initial_heading_deg=mixed.sample(s).initial_heading_deg)
    ]
    # the share within 5 sigma of 400 coins (sigma 2.3 %); no drawn twin is nominal by chance
    assert abs(len(nominal) / len(seeds) - 0.3) < 0.115
    assert not any(
        base.sample(s) == TP(initial_heading_deg=base.sample(s).initial_heading_deg)
        for s in seeds[:50]
    )
    for s in seeds[:50]:  # the other episodes draw what they drew without a share
        if s not in nominal:
            assert mixed.sample(s) == base.sample(s)
        else:  # and the nominal ones keep their start heading draw
            assert mixed.sample(s).initial_heading_deg == base.sample(s).initial_heading_deg
    assert Randomization.from_dict(json.loads(mixed.to_json())) == mixed
    assert mixed.as_dict()["twin"] == {"nominal_share": 0.3}
    assert all(replace(base, nominal_share=1.0).sample(s).servo == TP().servo for s in seeds[:20])
    for bad in (-0.1, 1.5, "half"):
        with pytest.raises(ValueError, match="nominal_share"):
            Randomization.from_dict({**base.as_dict(), "twin": {"nominal_share": bad}})


def test_train_profile_reaches_the_env_the_metadata_and_evaluate(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("torch")
    import onnx

    from mujoco_twin.params import PROFILES
    from rat_hil.cli.main import main
    from rat_hil.cli.options import resolve_profile
    from rat_hil.sim.evaluation import policy_env_kwargs
    from rat_hil.training.config import TrainConfig
    from rat_hil.training.learner import make_rat_env

    env = make_rat_env("plane", 5, "mean", 60.0, 50, 0.02, "", "realistic")
    env.reset(seed=0)
    assert env.robot.twin.params == PROFILES["realistic"]
    env.close()
    legacy_json = Randomization.from_toml().to_json()
    with pytest.raises(ValueError, match="legs"):  # the samples' legs must be the profile's
        TrainConfig(randomization=legacy_json, profile="realistic")
    with pytest.raises(ValueError, match="profile"):
        TrainConfig(profile="stilts")

    out = tmp_path / "run"
    args = [
        "train",
        "--out",
        str(out),
        "--steps",
        "256",
        "--buffer",
        "256",
        "--minibatch",
        "256",
        "--epochs",
        "1",
        "--episode-ticks",
        "100",
        "--randomize",
        str(DEFAULT_RANGES),
        "--profile",
        "realistic",
    ]
    assert main(args) == 0
    policy = out / "policy.onnx"
    meta = {m.key: m.value for m in onnx.load(str(policy)).metadata_props}
    assert meta["twin_profile"] == "realistic"
    assert json.loads(meta["randomization"])["twin"] == {"legs": "realistic"}
    assert json.loads(meta["train_config"])["profile"] == "realistic"
    # evaluate and run simulate the recorded profile unless asked otherwise, with a warning
    assert policy_env_kwargs(policy)["twin_params"] == PROFILES["realistic"]
    assert resolve_profile(None, "realistic", "p") == ("realistic", None)
    profile, note = resolve_profile("legacy", "realistic", "p")
    assert profile == "legacy" and note is not None and "realistic" in note
    with pytest.raises(ValueError, match="--profile"):
        resolve_profile("stilts", "legacy", "p")
    capsys.readouterr()
    run = [
        "run",
        "--backend",
        "sim",
        "--policy",
        str(policy),
        "--episode-ticks",
        "30",
        "--viewer",
        "off",
        "--json",
    ]
    assert main([*run, "--profile", "legacy"]) == 0
    assert "trained on the realistic twin" in capsys.readouterr().err
    assert main(run) == 0
    assert "trained on the realistic twin" not in capsys.readouterr().err
    assert main(["evaluate", str(policy), "--profile", "legacy", "--record"]) == 2
    assert "--record" in capsys.readouterr().err


def test_legs_drawn_per_episode_in_their_share_keeping_the_other_draws() -> None:
    """[twin] legs = ["legacy", "realistic"]: each episode draws one, each equally likely,
    from its own stream of the seed, so every other draw is the fixed-legs file's (recorded
    evaluations stay reproducible); the list round-trips through the metadata JSON and a
    one-entry list is the fixed legs."""
    from dataclasses import replace

    fixed = Randomization.from_toml()
    text = DEFAULT_RANGES.read_text().replace('legs = "legacy"', 'legs = ["legacy", "realistic"]')
    drawn = Randomization.from_dict(tomllib.loads(text))
    assert drawn == replace(fixed, legs=("legacy", "realistic"))
    assert drawn.leg_variants == ("legacy", "realistic") and fixed.leg_variants == ("legacy",)
    seeds = range(1000)
    legs = [drawn.sample(s).legs for s in seeds]
    # the share within 5 sigma of 1000 coins (sigma 1.6 %)
    assert abs(legs.count("realistic") / len(seeds) - 0.5) < 0.08
    assert set(legs) == {"legacy", "realistic"}
    for s in seeds[:100]:  # only the legs differ from the fixed file's sample of the seed
        p = drawn.sample(s)
        assert p == drawn.sample(s) and p.legs == drawn.legs_of(s)
        assert replace(p, legs="legacy") == fixed.sample(s)
    assert drawn.as_dict()["twin"] == {"legs": ["legacy", "realistic"]}
    assert Randomization.from_dict(json.loads(drawn.to_json())) == drawn
    assert replace(fixed, legs=["realistic"]).legs == "realistic"  # a fixed variant
    # with a nominal share the nominal episodes run the unperturbed twin of their drawn legs
    mixed = replace(drawn, nominal_share=0.5)
    nominal = [mixed.sample(s) for s in seeds[:200] if mixed.sample(s).servo == TwinParams().servo]
    assert {p.legs for p in nominal} == {"legacy", "realistic"}
    for bad in (["legacy", "legacy"], [], ["stilts"], "legacy,realistic", [1]):
        with pytest.raises(ValueError, match="twin"):
            Randomization.from_dict({**fixed.as_dict(), "twin": {"legs": bad}})


def test_an_env_reset_on_a_drawn_variant_runs_that_variants_legs() -> None:
    """Every reset applies the episode's legs to the twin's model: the drawn variant's
    geoms collide and the other's do not, the foot sensors are its feet, and an episode
    right after the other variant's is bit for bit a fresh env's (the switch leaves nothing
    behind), in both directions."""
    from dataclasses import replace

    from mujoco_twin.names import FOOT_NAMES

    drawn = replace(Randomization.from_toml(), legs=("legacy", "realistic"))
    env = RatEnv("plane", episode_ticks=50, randomization=drawn)
    twin = env.robot.twin
    m = twin.model
    feet = {"legacy": "tip", "realistic": "sole"}
    switches: set[tuple[str, str]] = set()
    prev = None
    rng = np.random.default_rng(0)
    for seed in range(16):
        obs, _ = env.reset(seed=seed)
        legs = env.twin_params.legs
        other = "legacy" if legs == "realistic" else "realistic"
        assert twin.params.legs == legs
        assert (m.geom_conaffinity[twin.leg_geoms(legs)] != 0).all()
        assert (m.geom_conaffinity[twin.leg_geoms(other)] == 0).all()
        assert list(twin.foot_geoms) == [m.geom(f"{f}_{feet[legs]}").id for f in FOOT_NAMES]
        if prev is not None and prev != legs and (prev, legs) not in switches:
            switches.add((prev, legs))
            fresh = RatEnv("plane", episode_ticks=50, randomization=drawn)
            obs_f, _ = fresh.reset(seed=seed)
            np.testing.assert_array_equal(obs, obs_f)
            for _ in range(6):
                a = rng.uniform(-1, 1, 8).astype(np.float32)
                np.testing.assert_array_equal(env.step(a)[0], fresh.step(a)[0])
            fresh.close()
        prev = legs
    env.close()
    assert switches == {("legacy", "realistic"), ("realistic", "legacy")}, switches


def test_train_with_drawn_legs_records_the_draw_and_the_first_variants_profile(
    tmp_path: Path,
) -> None:
    """`train --randomize` with legs drawn: the metadata records the list, the profile is
    the first variant (what evaluate simulates by default), --profile names another drawn
    variant without replacing the draw; TrainConfig refuses a profile outside fixed legs."""
    pytest.importorskip("torch")
    from dataclasses import replace

    import onnx

    from rat_hil.cli.main import main
    from rat_hil.training.config import TrainConfig

    drawn = replace(Randomization.from_toml(), legs=("legacy", "realistic"))
    for profile in ("legacy", "realistic"):  # both are among the drawn legs
        assert TrainConfig(randomization=drawn.to_json(), profile=profile).profile == profile
    with pytest.raises(ValueError, match="legs"):
        TrainConfig(randomization=replace(drawn, legs="legacy").to_json(), profile="realistic")
    ranges = tmp_path / "r.toml"
    ranges.write_text(
        DEFAULT_RANGES.read_text().replace('legs = "legacy"', 'legs = ["legacy", "realistic"]')
    )
    small = ["--steps", "128", "--buffer", "128", "--minibatch", "128", "--epochs", "1"]
    for extra, profile in (([], "legacy"), (["--profile", "realistic"], "realistic")):
        out = tmp_path / f"run_{profile}"
        args = ["train", "--out", str(out), *small, "--episode-ticks", "100"]
        assert main([*args, "--randomize", str(ranges), *extra]) == 0
        meta = {m.key: m.value for m in onnx.load(str(out / "policy.onnx")).metadata_props}
        assert meta["twin_profile"] == profile
        assert Randomization.from_dict(json.loads(meta["randomization"])) == drawn


DEPLOY_RANGES = DEFAULT_RANGES.with_name("randomization_deploy.toml")
#: a robustness row's TwinParams field -> the randomisation's (section, name); a mass scale
#: is compared in kg (x the nominal mass)
ROW_FIELDS: dict[str, tuple[str, str]] = {
    "mass_scale": ("body", "total_mass_kg"),
    "friction_scale": ("body", "friction_scale"),
    "com_shift_x_m": ("body", "com_shift_x_m"),
    "servo.kp": ("servo", "kp"),
    "servo.stall_torque_nm": ("servo", "stall_torque_nm"),
    "servo.speed_rad_s": ("servo", "speed_rad_s"),
    "servo.no_load_speed_rad_s": ("servo", "no_load_speed_rad_s"),
    "servo.latency_ticks": ("servo", "latency_ticks"),
    "imu_bias_scale": ("imu", "bias_scale"),
    "imu_noise_scale": ("imu", "noise_scale"),
}
#: the rows the deploy file need not hold (the file's header says why)
NOT_HELD = {"nominal", "combined", "heading_45"}


def _outside(r: Randomization, row: str) -> list[str]:
    """The fields of the robustness row (on the legacy twin, as the bench runs the
    deployable set) that the ranges do not hold."""
    from rat_hil.bench.robustness import BY_NAME, condition_params

    p = condition_params(row)
    out = []
    for f in BY_NAME[row].fields:
        if f == "legs":
            if p.legs not in r.leg_variants:
                out.append(f"legs {p.legs}")
            continue
        sec, name = ROW_FIELDS[f]
        obj, attr = (p.servo, f[6:]) if f.startswith("servo.") else (p, f)
        v = float(getattr(obj, attr)) * (nominal_mass_kg() if f == "mass_scale" else 1.0)
        lo, hi = r.ranges[sec][name]
        if not lo <= v <= hi:
            out.append(f"{name} {v:.4g} not in [{lo}, {hi}]")
    return out


def test_deploy_ranges_hold_every_robustness_row_and_widen_no_more() -> None:
    """randomization_deploy.toml: every robustness row but the three its header names lies
    inside its ranges (randomization.toml misses some, so the check is not empty), the legs
    are drawn at even odds, and every range is randomization.toml's or widened only to a
    row's value (within 1 % of it)."""
    from rat_hil.bench.robustness import BY_NAME, condition_params

    base, deploy = Randomization.from_toml(), Randomization.from_toml(DEPLOY_RANGES)
    rows = [n for n in BY_NAME if n not in NOT_HELD]
    assert {n: _outside(deploy, n) for n in rows} == {n: [] for n in rows}
    missed = {n for n in rows if _outside(base, n)}
    assert missed == {"servo_speed_5", "mass_x0.8", "mass_x1.5", "legs_realistic"}, missed
    assert deploy.leg_variants == ("legacy", "realistic") and deploy.nominal_share == 0.25
    legs = [deploy.legs_of(s) for s in range(1000)]
    assert abs(legs.count("realistic") / 1000 - 0.5) < 0.08  # 5 sigma of 1000 coins
    # the row values each widened bound was widened to
    values: dict[tuple[str, str], list[float]] = {}
    for n in rows:
        p = condition_params(n)
        for f in BY_NAME[n].fields:
            if f in ROW_FIELDS:
                obj, attr = (p.servo, f[6:]) if f.startswith("servo.") else (p, f)
                k = nominal_mass_kg() if f == "mass_scale" else 1.0
                values.setdefault(ROW_FIELDS[f], []).append(float(getattr(obj, attr)) * k)
    for sec, names in base.ranges.items():
        for name, (lo, hi) in names.items():
            dlo, dhi = deploy.ranges[sec][name]
            assert dlo <= lo and dhi >= hi, (sec, name)
            for new, old in ((dlo, lo), (dhi, hi)):
                if new != old:  # widened: to a row's value, rounded outwards by < 1 %
                    near = [v for v in values.get((sec, name), []) if abs(new - v) <= 0.01 * v]
                    assert near, f"[{sec}] {name}: {new} is no row's value"
    # each widened entry says so in the file, naming the row it is for
    lines = DEPLOY_RANGES.read_text().splitlines()
    widened = " ".join(" ".join(lines[i : i + 2]) for i, x in enumerate(lines) if "widened:" in x)
    for row in missed - {"legs_realistic"}:
        assert row in widened, row
