"""Mystery twins and per-robot twin profiles (issue 30, items 6 and 2)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from mujoco_twin import Twin, mystery
from mujoco_twin.params import MAX_LATENCY_TICKS
from rat_hil.sim import profile as tp
from rat_hil.sim.profile_space import ALL, PARAMS, twin_params, values_of


def test_mystery_twins_are_deterministic_and_reach_outside_the_training_ranges() -> None:
    draws = [mystery.draw(s) for s in range(60)]
    assert mystery.draw(7) == mystery.draw(7)
    kp = [p.servo.kp for p in draws]
    # x0.2 .. x40 of 5 N m/rad, against the training ranges' x0.5 .. x2
    assert min(kp) >= 1.0 and max(kp) <= 200.0 and min(kp) < 2.5 and max(kp) > 10.0
    assert any(math.isinf(p.servo.speed_rad_s) for p in draws)
    assert any(p.servo.speed_rad_s == pytest.approx(mystery.HALF_SPEED_RAD_S) for p in draws)
    assert {p.servo.latency_ticks for p in draws} == set(range(MAX_LATENCY_TICKS + 1))
    assert {p.legs for p in draws} == {"legacy", "realistic"}
    assert max(p.mass_scale for p in draws) > 1.45 and min(p.mass_scale for p in draws) < 0.9
    assert max(abs(p.com_shift_x_m) for p in draws) > 0.025
    for p in draws[:3]:  # every one of them steps
        t = Twin("plane", params=p)
        for _ in range(20):
            t.step_tick()
        assert math.isfinite(t.read_sample().acc[2])


@pytest.mark.parametrize("seed", range(8))
def test_fit_values_round_trip_through_twin_params(seed: int) -> None:
    p = mystery.draw(seed)
    v = values_of(p)
    q = twin_params(v)
    assert values_of(q) == pytest.approx(v)
    assert q.servo == p.servo and q.legs == p.legs and q.mass_scale == p.mass_scale
    for n in ALL:  # the search space maps every value inside the bounds back to itself
        par = PARAMS[n]
        x = min(max(v[n], par.low), par.high)
        assert par.from_search(par.to_search(x)) == pytest.approx(x, rel=1e-9, abs=1e-12)


def _profile(seed: int, robot: str = "0000002a") -> tp.TwinProfile:
    return tp.TwinProfile(
        robot,
        values_of(mystery.draw(seed)),
        uncertainty={"kp": 0.3},
        residuals={"total": 1.5},
        fit={"rollouts": 10, "profile": [1.0, 2.0]},
        logs=["a.mcap"],
    )


def test_profile_round_trips_and_is_kept_when_replaced(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("RAT_HIL_DATA_DIR", str(tmp_path))
    first = _profile(1)
    rep = tp.save_for_robot(first)
    assert rep.replaced is None and rep.path == tp.profile_path("2a")
    back = tp.resolve("0000002a")
    assert back.content() == first.content() and back.name == first.name
    assert tp.resolve(str(rep.path)).name == first.name
    assert back.twin_params() == twin_params(first.values)
    second = _profile(2)
    rep = tp.save_for_robot(second)
    assert rep.replaced is not None and rep.replaced.name == first.name
    assert rep.kept is not None and tp.load(rep.kept).name == first.name  # the old one is kept
    assert "kp" in rep.changes and any("->" in line for line in rep.lines())
    # the name a policy recorded still resolves to that exact profile
    assert tp.by_name(first.name).values == first.values
    assert tp.profile_params(second.name) == second.twin_params()
    assert tp.profile_params("realistic").legs == "realistic"


def test_profile_refuses_an_edited_or_foreign_file(tmp_path: Path) -> None:
    path = _profile(3).write(tmp_path / "p.toml")
    text = path.read_text()
    path.write_text(text.replace("kp = ", "kp = 1", 1))
    with pytest.raises(tp.ProfileError, match="hash"):
        tp.load(path)
    with pytest.raises(tp.ProfileError, match="does not exist"):
        tp.load(tmp_path / "missing.toml")
    with pytest.raises(tp.ProfileError, match="not on this host"):
        tp.by_name("robot:0000002b@deadbeef")
