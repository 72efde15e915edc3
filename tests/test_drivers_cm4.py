"""The drivers' instructions per tick on the Cortex-M4F (rat_hil.bench.drivers_cm4): the bare
image on QEMU netduinoplus2 runs every foot set-up, its counter self-check is exact, and the
fake chips' share is taken out (checked against a run with the fake as the bare leaf)."""

from __future__ import annotations

import shutil
from typing import Any

import pytest

from rat_hil.bench import drivers_cm4
from rat_hil.bench.board.rig import FEET_SETUPS

HAVE_TOOLS = all(shutil.which(t) for t in ("arm-none-eabi-gcc", "qemu-system-arm", "cmake"))
#: I2C transfers per tick with conversions that finish at once: PCA9685 MODE1 check + burst,
#: MPU-6050 INT_STATUS + FIFO_COUNT + one FIFO read; ADC: 3 per channel single-shot, 2 continuous
TRANSFERS = {
    "ads1015_single_shot_3300sps": 17,
    "ads1115_single_shot_860sps": 17,
    "ads1115_continuous_860sps": 7,
    "gpio_switches": 5,
}


@pytest.fixture(scope="module")
def record() -> dict[str, Any]:
    rec = drivers_cm4.measure()
    assert rec is not None
    return rec


@pytest.mark.skipif(not HAVE_TOOLS, reason="needs arm-none-eabi-gcc, qemu-system-arm, cmake")
def test_counter_self_check_is_exact(record: dict[str, Any]) -> None:
    cc = record["counter_check"]
    assert cc["loop_instructions"] == 2000
    assert cc["measured"] == cc["loop_instructions"]
    # the timing wrapper costs a handful of instructions per call, never nothing
    for leaf in drivers_cm4.LEAVES:
        cal = record["calibration"][leaf]
        assert 0 < cal["null_leaf_window"] < cal["wrapper_bookkeeping"] < 64


@pytest.mark.skipif(not HAVE_TOOLS, reason="needs arm-none-eabi-gcc, qemu-system-arm, cmake")
def test_every_feet_setup_reports_plausible_counts_per_tick(record: dict[str, Any]) -> None:
    setups = {s["feet"]: s for s in record["setups"]}
    assert set(setups) == {name for name, *_ in FEET_SETUPS}
    for name, s in setups.items():
        assert s["ticks"] == 240 and s["valid_samples"] == 240, name
        assert s["init_rc"] == 0
        assert s["transfers_per_tick"] == TRANSFERS[name]
        d = s["drivers_instructions_per_tick"]
        # a few hundred instructions per device, far below a 16.7 ms tick at 168 MHz
        assert 1000 < d["min"] <= d["p50"] <= d["max"] < 10_000, name
        assert s["output_instructions_per_tick"]["min"] > 200
        assert s["input_instructions_per_tick"]["min"] > 500
        assert d["max"] < s["measured_instructions_per_tick"]["min"]
        assert s["fake_instructions_per_tick"]["min"] > 0  # the fake was there, and taken out
        # the calibration holds at the drivers' own call sites, tick for tick
        assert s["bare_run_ticks_off_calibration"] == 0 and s["bare_run_max_abs_off"] == 0
        # 8 or 9 IMU frames a tick: the counts vary a little, not by a device's worth
        assert d["max"] - d["min"] < 200
    # single-shot conversions (4 channels x 3 transfers) cost more than the continuous read
    single = setups["ads1115_single_shot_860sps"]["input_instructions_per_tick"]["mean"]
    assert single > setups["ads1115_continuous_860sps"]["input_instructions_per_tick"]["mean"]


def _lines(bare_off: int = 0, with_check: bool = True) -> str:
    out = ["check 2000 2000 1"] if with_check else []
    out += ["cal xfer 21 9", "cal delay 16 5", "cal gpio 16 6"]
    # i, drivers out, drivers in, fake, measured, calls (xfer delay gpio), valid
    out += [
        "tick gpio_switches 0 700 1400 1600 3805 5 0 4 1",
        "tick gpio_switches 1 700 1400 1600 3805 5 0 4 1",
        "done gpio_switches 0",
        "bare gpio_switches 0 3636",
        f"bare gpio_switches 1 {3636 + bare_off}",
        "done gpio_switches 0",
    ]
    return "\n".join(out) + "\n"


def test_parse_statistics_and_the_bare_run_check() -> None:
    rec = drivers_cm4.parse(_lines())
    (s,) = rec["setups"]
    assert s["drivers_instructions_per_tick"] == {
        "n": 2,
        "mean": 2100,
        "p50": 2100.0,
        "min": 2100,
        "max": 2100,
    }
    assert s["leaf_calls_per_tick"] == {"xfer": 5, "delay": 0, "gpio": 4}
    # 3805 - 5 * 21 - 4 * 16 = 3636: the bare run agrees
    assert s["bare_run_ticks_off_calibration"] == 0
    off = drivers_cm4.parse(_lines(bare_off=3))["setups"][0]
    assert off["bare_run_ticks_off_calibration"] == 1 and off["bare_run_max_abs_off"] == 3


def test_parse_refuses_incomplete_output() -> None:
    with pytest.raises(RuntimeError, match="incomplete"):
        drivers_cm4.parse(_lines(with_check=False))
    with pytest.raises(RuntimeError, match="incomplete"):
        drivers_cm4.parse(_lines().replace("done gpio_switches 0", "done gpio_switches -5"))
