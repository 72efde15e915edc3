"""Randomisation centred on an identified profile (issue 29 item 3, issue 30 item 3): for the
profile identified from each mystery twin (the fits recorded in docs/results/identify.json,
turned into profiles as `python -m rat_hil.bench.identify --from-record` does, no new
identification), the centred ranges hold that twin's true servo and body parameters and its
legs; and the default widening factors are what those fits need, not much more."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from mujoco_twin import mystery
from rat_hil.bench.identify_loop import profile_from_fit
from rat_hil.sim import profile as tp
from rat_hil.sim.randomization import Randomization, nominal_mass_kg

RECORD = Path(__file__).resolve().parents[1] / "docs" / "results" / "identify.json"
#: (section, range) -> the profile parameter whose uncertainty and flag widen it
RANGE_PARAM: dict[tuple[str, str], str] = {
    ("servo", "kp"): "kp",
    ("servo", "stall_torque_nm"): "stall_torque_nm",
    ("servo", "speed_rad_s"): "t60_s",
    ("servo", "no_load_speed_rad_s"): "t60_s",
    ("servo", "latency_ticks"): "latency_ticks",
    ("servo", "deadband_rad"): "deadband_rad",
    ("body", "total_mass_kg"): "mass_scale",
    ("body", "com_shift_x_m"): "com_shift_x_m",
    ("body", "friction_scale"): "friction_scale",
}


def _recorded() -> list[tuple[int, Any, Any]]:
    """(seed, identified profile, true mystery TwinParams) of every recorded fit."""
    rec = json.loads(RECORD.read_text())
    out = []
    for fit in rec["fits"]:
        mine = [c for c in rec["cases"] if c["seed"] == fit["seed"]]
        out.append((fit["seed"], profile_from_fit(fit, mine), mystery.draw(fit["seed"])))
    return out


RECORDED = _recorded()


def _truth(t: Any) -> dict[tuple[str, str], float]:
    sv = t.servo
    v = {
        ("servo", "kp"): sv.kp,
        ("servo", "stall_torque_nm"): sv.stall_torque_nm,
        ("servo", "speed_rad_s"): sv.speed_rad_s,
        ("servo", "latency_ticks"): float(sv.latency_ticks),
        ("servo", "deadband_rad"): sv.deadband_rad,
        ("body", "total_mass_kg"): t.mass_scale * nominal_mass_kg(),
        ("body", "com_shift_x_m"): t.com_shift_x_m,
        ("body", "friction_scale"): t.friction_scale,
    }
    if sv.no_load_speed_rad_s is not None:  # a flat torque limit has no no-load speed
        v[("servo", "no_load_speed_rad_s")] = sv.no_load_speed_rad_s
    return v


def outside(rand: Randomization, truth: Any) -> list[str]:
    """The ranges of `rand` that do not hold the twin's value ("legs" if its legs are not
    drawn). A servo without a speed limit is held by a speed range reaching
    UNLIMITED_SPEED_RAD_S, the speed a profile's unlimited servo is randomised around."""
    out = []
    for (sec, name), v in _truth(truth).items():
        lo, hi = rand.ranges[sec][name]
        held = hi >= tp.UNLIMITED_SPEED_RAD_S if math.isinf(v) else lo <= v <= hi
        if not held:
            out.append(name)
    if truth.legs not in rand.leg_variants:
        out.append("legs")
    return out


def test_the_record_has_five_mystery_twins_or_more() -> None:
    assert len({s for s, _, _ in RECORDED}) >= 5
    from rat_hil.cli.identify import WHOLE

    assert tp.WHOLE_TWIN == WHOLE  # the entry `rat-hil identify` writes for a failed fit


@pytest.mark.parametrize("seed", [s for s, _, _ in RECORDED])
def test_centred_ranges_hold_the_mystery_twin(seed: int) -> None:
    _, prof, truth = next(r for r in RECORDED if r[0] == seed)
    rand = tp.centred_randomization(Randomization.from_toml(), prof)
    assert outside(rand, truth) == []
    assert rand.leg_variants[0] == ("legacy", "realistic")[int(prof.values["legs"])]


def test_the_old_centring_missed_some() -> None:
    """+-2 sigma for every parameter and the profile's legs only (the default before): the
    check above is not empty, those ranges missed parameters of 4 of the 5 twins."""
    from dataclasses import replace

    base = Randomization.from_toml()
    missed = {}
    for seed, prof, truth in RECORDED:
        rand = tp.centred_randomization(base, prof, 2.0, 2.0)
        rand = replace(rand, legs=rand.leg_variants[0])
        if out := outside(rand, truth):
            missed[seed] = out
    assert len(missed) >= 4, missed
    assert any("legs" in v for v in missed.values()) and any("kp" in v for v in missed.values())


def _needed(prof: Any, truth: Any, range_name: str, pinned: bool) -> float:
    """The smallest factor (bisection, to 0.001) at which the range holds the truth, on the
    sigma alone (the MIN_HALF_WIDTH floors off), the other kind's factor out of the way."""
    base = Randomization.from_toml()

    def held(x: float) -> bool:
        args = (x, 1e6) if pinned else (1e6, x)
        return range_name not in outside(tp.centred_randomization(base, prof, *args), truth)

    lo, hi = 0.0, 64.0
    assert held(hi), range_name
    while hi - lo > 1e-3:
        lo, hi = (lo, (lo + hi) / 2) if held((lo + hi) / 2) else ((lo + hi) / 2, hi)
    return hi


def test_the_default_factors_are_what_the_fits_need(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every parameter the fit pinned is held by WIDEN sigmas without the floors, every one it
    could not (its not_identifiable list; all of them for a whole twin not identifiable) by
    WIDEN_NOT_IDENTIFIABLE; each factor at most 25 % above the worst case it is for."""
    monkeypatch.setattr(tp, "MIN_HALF_WIDTH", 0.0)
    monkeypatch.setattr(tp, "MIN_COM_HALF_WIDTH_M", 0.0)
    worst = {True: 0.0, False: 0.0}
    for _, prof, truth in RECORDED:
        unsure = set(prof.not_identifiable)
        for (_, name), param in RANGE_PARAM.items():
            if name not in {n for _, n in _truth(truth)} or param == "latency_ticks":
                continue  # latency: whole ticks, exact in every recorded fit
            pinned = param not in unsure and tp.WHOLE_TWIN not in unsure
            worst[pinned] = max(worst[pinned], _needed(prof, truth, name, pinned))
    print(f"worst factor needed: pinned {worst[True]:.2f}, not pinned {worst[False]:.2f}")
    assert worst[True] <= tp.WIDEN <= 1.25 * worst[True], worst
    assert worst[False] <= tp.WIDEN_NOT_IDENTIFIABLE <= 1.25 * worst[False], worst


def test_the_bench_caches_fine_tunes_per_centring(tmp_path: Path) -> None:
    """The identify bench's fine-tune and closed-loop cache names follow the centred ranges,
    not only the profile file's name: a rerun never reports a fine-tune trained under other
    ranges."""
    from dataclasses import replace

    from rat_hil.bench import identify_loop as loop

    _, prof, _ = RECORDED[0]
    path = tmp_path / "mystery0_abc.toml"
    prof.write(path)
    now = loop.run_stem(path)
    assert now.startswith("mystery0_abc_") and now == loop.run_stem(path)
    wider = {**prof.uncertainty, "kp": 2 * prof.uncertainty["kp"]}
    replace(prof, uncertainty=wider).write(path)  # the same file name, other ranges
    assert loop.run_stem(path) != now
