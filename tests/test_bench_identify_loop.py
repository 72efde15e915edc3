"""rat_hil.bench.identify_loop without physics: the profile a recorded fit becomes, its cache
key, and the goal verdicts of the report (issue 30's closed loop and estimator)."""

from __future__ import annotations

from typing import Any

from rat_hil.bench import identify_loop as loop
from rat_hil.bench import identify_report as report
from rat_hil.sim.profile_space import ALL, PARAMS


def _fit(seed: int = 3, loss: float = 0.2) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    cases = [
        {
            "seed": seed,
            "param": n,
            "identified": PARAMS[n].low + 0.25 * (PARAMS[n].high - PARAMS[n].low),
            "uncertainty": 0.01,
        }
        for n in ALL
    ]
    fit = {
        "seed": seed,
        "loss": loss,
        "residuals": {"total": loss},
        "not_identifiable": ["legs"],
        "rollouts": 100,
        "wall_s": 12.0,
    }
    return fit, cases


def test_profile_from_fit_keeps_the_fit_and_marks_a_bad_one() -> None:
    fit, cases = _fit()
    prof = loop.profile_from_fit(fit, cases)
    assert prof.robot_id == loop.robot_id(3)
    assert prof.values == {c["param"]: c["identified"] for c in cases}
    assert prof.not_identifiable == ["legs"]
    bad = loop.profile_from_fit({**fit, "loss": 5.0}, cases)
    assert bad.not_identifiable == ["legs", "twin"]


def test_fit_key_follows_the_values() -> None:
    fit, cases = _fit()
    key = loop.fit_key(fit, cases)
    assert key == loop.fit_key(fit, [dict(c) for c in cases])
    cases[0]["identified"] += 1e-9
    assert loop.fit_key(fit, cases) != key


def _cl(seed: int, before: int, after: int) -> dict[str, Any]:
    def detail(k: int) -> dict[str, Any]:
        return {"successes": k, "episodes": 20, "velocity_cm_s": 10.0, "success_rate": k / 20}

    return {
        "seed": seed,
        "terrain": "plane",
        "before": before / 20,
        "after": after / 20,
        "episodes": 20,
        "before_detail": detail(before),
        "after_detail": detail(after),
        "finetune_clusters": 1000,
        "finetune_wall_s": 5.0,
    }


def test_closed_loop_verdicts() -> None:
    met = report.closed_loop_reading([_cl(0, 4, 16), _cl(1, 10, 12)])
    assert "better on average: met" in met[0] and ">= 60 % after: met" in met[0]
    missed = report.closed_loop_reading([_cl(0, 10, 4), _cl(1, 10, 12)])
    assert "better on average: NOT met" in missed[0] and "worse on 1 of 2" in missed[0]


def test_estimator_verdicts() -> None:
    row = {
        "seed": 0,
        "true_legs": "realistic",
        "profile_legs": "realistic",
        "before_rmse": 0.10,
        "after_rmse": 0.06,
        "floor_rmse": 0.05,
        "after_servo_model_rmse": 0.055,
        "ticks_per_scene": 10,
        "fit_ticks_per_run": 10,
        "per_scene": {"plane": {"before": 0.1, "after": 0.06, "after_servo": 0.055, "floor": 0.05}},
    }
    text = "\n".join(report.estimator_markdown([row]))
    assert "on 1 of 1 twins (goal: every one: met)" in text
    far = "\n".join(report.estimator_markdown([{**row, "after_rmse": 0.07}]))
    assert "within 25 % of the true-feet floor on 0 of 1 (goal: every one: NOT met)" in far
