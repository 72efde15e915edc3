"""`rat-hil identify` recovers a known twin from an excitation log (issue 30, item 5 tests).

Default tier: the short excitation (14 s) on mystery twins, three parameters freed (servo
stiffness, mass, latency; the rest held at the truth), a small budget. Extended tier: the full
excitation, every parameter. The truth scores the fit only.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mujoco_twin import mystery
from rat_hil.identify import fit, logs
from rat_hil.identify.excitation import record, sim_robot
from rat_hil.sim import profile_space as space

ROBOT = "0000002a"
#: stated bounds (relative error) with the margin each had when set: mass within 25 % (these
#: fits were within 9 %), latency exact; kp within 40 % (within 27 %) or said not identifiable
#: (a servo saturating at its stall torque within a fraction of a degree does not show it)
MASS_BOUND, KP_BOUND = 0.25, 0.40


def _log(tmp: Path, seed: int, length: str) -> logs.ExcitationLog:
    path = tmp / f"m{seed}_{length}.mcap"
    rep = record(path, robot=sim_robot(mystery.draw(seed), ROBOT), length=length)
    assert rep.exit_code == 0, rep.message
    return logs.load(path, ROBOT)


@pytest.mark.parametrize("seed", [0, 2, pytest.param(4, marks=pytest.mark.extended)])
def test_fit_recovers_mass_and_latency_of_a_mystery_twin(seed: int, tmp_path: Path) -> None:
    lg = _log(tmp_path, seed, "short")
    truth = mystery.draw(seed)
    names = ("kp", "mass_scale", "latency_ticks")
    # a small budget: CMA-ES straight from the start (no random sample, one run)
    res = fit.fit(
        [lg],
        names,
        base=truth,
        max_rollouts=60,
        workers=1,
        seed=seed,
        n_init=1,
        starts=1,
        sigma0=2.5,
    )
    true = space.values_of(truth)
    err = {n: space.relative_error(n, true[n], res.values[n]) for n in names}
    assert err["latency_ticks"] == 0, (seed, res.latency_profile)
    assert err["mass_scale"] <= MASS_BOUND, (seed, true["mass_scale"], res.values["mass_scale"])
    assert err["kp"] <= KP_BOUND or "kp" in res.not_identifiable, (
        seed,
        true["kp"],
        res.values["kp"],
    )
    # the truth is at least as good as what was found (the loss is the fit's own judge)
    best = res.residuals["total"]
    assert fit.Replayer([lg]).losses(true)["total"] <= best * 1.05 + 1e-9


def test_a_parameter_the_log_cannot_show_is_said_so(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The first 8 s of the short excitation stand and step without sliding: the friction
    does not show, so the fit says so and writes no profile; the robot's last profile stays."""
    from rat_hil.cli.main import main
    from rat_hil.sim import profile as tp

    monkeypatch.setenv("RAT_HIL_DATA_DIR", str(tmp_path / "data"))
    lg = _log(tmp_path, 0, "short")
    old = tp.TwinProfile(ROBOT, space.values_of(mystery.draw(1)))
    tp.save_for_robot(old)
    args = [
        "identify",
        str(lg.path),
        "--robot-id",
        ROBOT,
        "--params",
        "friction_scale",
        "--rollouts",
        "24",
        "--workers",
        "1",
        "--seconds",
        "8",
        "--plot",
        str(tmp_path / "fit.png"),
    ]
    assert main(args) == 1
    out = capsys.readouterr()
    assert "not identifiable from these logs: friction_scale" in out.err
    assert tp.load_for_robot(ROBOT).name == old.name  # unchanged
    assert (tmp_path / "fit.png").stat().st_size > 1000
    # asked to keep it anyway: written, marked, the old one kept and the change reported
    assert main([*args, "--accept-partial"]) == 0
    out = capsys.readouterr().out
    new = tp.load_for_robot(ROBOT)
    assert not new.identifiable and "friction_scale" in new.not_identifiable
    assert f"replaces {old.name}" in out and tp.by_name(old.name).values == old.values


@pytest.mark.extended
@pytest.mark.parametrize("seed", [0, 2])
def test_full_fit_of_every_parameter(seed: int, tmp_path: Path) -> None:
    lg = _log(tmp_path, seed, "full")
    res = fit.fit([lg], space.ALL, max_rollouts=1600, workers=2, seed=seed)  # the bench's
    true = space.values_of(mystery.draw(seed))
    err = {n: space.relative_error(n, true[n], res.values[n]) for n in space.ALL}
    assert err["latency_ticks"] == 0 and err["legs"] == 0, err
    scored = sorted(err[n] for n in space.SERVO_BODY)
    assert scored[len(scored) // 2] <= 0.25, err  # the median over the servo/body parameters


def test_a_small_step_that_alone_moves_the_servo_counts() -> None:
    """The steps' losses leave out their worst quarter (a slip); the dead band's profile keeps
    every small-step transition: the dead band shows only in the few that straddle it."""
    from rat_hil.identify import features as ft

    measured = {g: [np.zeros(6) for _ in range(8)] for g in ("steps", "small_steps")}
    sim = {g: [np.zeros(6) for _ in range(8)] for g in ("steps", "small_steps")}
    for g in sim:
        sim[g][3] = np.full(6, 0.1)  # one transition differs, by twice the scale
    scale = {"steps": 0.05, "small_steps": 0.05}
    assert ft.group_losses(sim, measured, scale)["small_steps"] == 0.0
    out = ft.group_losses(sim, measured, scale, fit.DEADBAND_WHOLE)
    assert out["steps"] == 0.0
    assert out["small_steps"] == pytest.approx(ft.WEIGHTS["small_steps"] * 4.0 / 8)


@pytest.mark.parametrize("seed", [0, pytest.param(3, marks=pytest.mark.extended)])
def test_the_dead_band_is_the_middle_of_its_flat_stretch(seed: int, tmp_path: Path) -> None:
    """The dead band alone freed (the rest at the truth) on the short excitation: the loss is
    flat between the small steps' amplitudes, and the fit reports that stretch: the truth lies
    inside it (its half-width is sqrt(3) x the reported 1 sigma)."""
    lg = _log(tmp_path, seed, "short")
    truth = mystery.draw(seed)
    res = fit.fit([lg], ("deadband_rad",), base=truth, max_rollouts=10, workers=1, seed=seed)
    found, true = res.values["deadband_rad"], truth.servo.deadband_rad
    half = math.sqrt(3.0) * res.uncertainty["deadband_rad"]
    assert half >= fit.DEADBAND_GRID_RAD / 2  # a stretch, never a point
    assert abs(found - true) <= half + 1e-9, (seed, true, found, half)
