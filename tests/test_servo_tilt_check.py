"""The servo step's tilt check (calibration/refine.py): the IMU's view of the trunk while each
hip swings +-0.3 rad about its jogged zero, on a miscalibrated SITL.

The twin model it compares with (TWIN_TILT) is measured again here; a careful scripted
operator's zeros (about 1 mrad off) pass, and one who misjudges two hips by MISJUDGE_RAD (half
a spline tooth) is caught on those two and only those.

The calibrations here skip the STOP poses (--no-range): the range search is
tests/test_calibrate_servo_range.py's, and it takes more than half of a calibration's time. The
check does not depend on it: without it, good zeros' estimates were at most 0.021 rad off over
seeds 1..8 (with it 0.041; EST_TOL_RAD is 0.05).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calibration.file import load
from calibration.refine import CHECK_RAD, HIPS, TWIN_TILT, twin_model
from rat_hil.bench.calibration.in_sitl import calibrate_in_sitl, servo_errors
from rat_hil.bench.calibration.operator import sitl_in_thread

pytestmark = pytest.mark.timeout(300)

#: |estimate - the jogged zero's true error| (rad) of good zeros: up to 0.041 over seeds 1..8
#: (docs/results/calibration.md: seed 4's front-left hip; RMS 0.014); at CHECK_RAD, so a
#: good zero within it is never flagged
EST_TOL_RAD = 0.05
#: the misjudged hips' error: well beyond CHECK_RAD (0.05), since the estimate of a large
#: error falls short (seed 2's rear-right hip misjudged by -0.08 rad was estimated -0.048)
MISJUDGE_RAD = 0.15
#: TWIN_TILT measured again on an error-free SITL: its tilt differences (rad) to this, the
#: slopes to this fraction (the IMU model's noise and turn-on draws differ from run to run:
#: two runs agreed to 0.001 rad while this was written, a fresh-clone CI run differed by
#: 0.0041; 0.012 is three times that and a quarter of the check's own 0.05 rad threshold)
MODEL_D0_TOL_RAD = 0.012
MODEL_SLOPE_TOL = 0.2


def test_the_twin_model_is_the_twins() -> None:
    """TWIN_TILT is the twin's: measured again as `python -m rat_hil.bench.twin_tilt` does (a
    change of the twin's legs or servos that moves it fails here: measure it again)."""
    with sitl_in_thread() as (_, path, _events):
        model = twin_model(path)
    for k in HIPS:
        (d0, s, _), (want_d0, want_s, _) = model[k], TWIN_TILT[k]
        assert np.abs(np.subtract(d0, want_d0)).max() <= MODEL_D0_TOL_RAD, (k, d0, want_d0)
        assert np.linalg.norm(np.subtract(s, want_s)) <= MODEL_SLOPE_TOL * np.linalg.norm(want_s), (
            k,
            s,
            want_s,
        )


@pytest.mark.parametrize("seed", [2, pytest.param(4, marks=pytest.mark.extended)])
def test_the_tilt_check_passes_good_zeros_and_flags_misjudged_ones(
    seed: int, tmp_path: Path
) -> None:
    misjudge = {0: MISJUDGE_RAD, 6: -MISJUDGE_RAD}
    for mis in ({}, misjudge):
        out = tmp_path / f"cal-{len(mis)}.toml"
        with sitl_in_thread(miscalibrate=seed, reset_noise=0.02) as (sitl, path, _):
            _, checks = calibrate_in_sitl(sitl, path, str(out), misjudge=mis, ranges=False)
        truth = servo_errors(seed, load(out, robot_id=0))
        assert sorted(checks) == list(HIPS)
        for k in HIPS:
            err = truth[k]["zero_rad"]  # the jogged zero's true error
            assert abs(err - mis.get(k, 0.0)) <= 0.005, (k, err)  # the operator did so
            got = checks[k]["zero_error_rad"]
            if k not in mis:
                assert abs(got - err) <= EST_TOL_RAD, (mis, k, got, err)
            else:  # the same sign, and beyond the flag
                assert got * err > 0 and abs(got) > CHECK_RAD, (mis, k, got, err)
            assert checks[k]["flagged"] == (k in mis), (mis, k, got, CHECK_RAD)
