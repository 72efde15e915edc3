"""The drivers' instructions per tick on the Cortex-M4F (issue 28), for rat_hil.bench.board.

The image is ratdrv_bench.elf (firmware/ports/qemu-netduinoplus2/drivers_bench.c): the real
drivers and the board layer (firmware/drivers, ports/board) on an I2C ops table whose leaf is
the fake chips of the drivers' unit tests (firmware/drivers/tests/fake_chips.c), built with
the firmware's arm-none-eabi toolchain file and warning flags (MinSizeRel: -Os). QEMU runs it
on netduinoplus2 with `-icount shift=0` (1 ns of virtual time per guest instruction) and the
image reads TIM2 (1 GHz) around each call, as the HITL image does (rat_hil/sim/hitl.py).

Per tick, for each foot-sensor set-up of the board bench: ratboard_output (the PCA9685's MODE1
check and its one burst of 8 pulses, armed) and ratboard_input (the MPU-6050's INT_STATUS,
FIFO_COUNT, FIFO read of 8-9 frames and their mean; the feet). The fake's instructions are
taken out: TIM2 is read around every leaf call (I2C transfer, delay, GPIO read) and the timing
wrapper's own bookkeeping is measured against a leaf that returns at once, so "drivers" is
the tick with a bus leaf that costs nothing but its return. The image also checks the
counter: a loop of exactly 2000 instructions must measure 2000.

    python -m rat_hil.bench.drivers_cm4      # prints the record as JSON
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

from rat_hil.core.config import DEFAULT_TICK_HZ
from rat_hil.native.build import BUILD_ROOT, CROSS_GCC, QEMU, cross_build, qemu_argv

TARGET = "ratdrv_bench"
BUILD_DIR = BUILD_ROOT / "bench-drivers-cm4"
#: the image runs in well under a second; this only bounds a hung QEMU
RUN_TIMEOUT_S = 120.0
SYSCLK_HZ = 168e6
TICK_S = 1.0 / DEFAULT_TICK_HZ
#: the leaves behind the ops table, in the image's column order
LEAVES = ("xfer", "delay", "gpio")


class ImageUnavailable(RuntimeError):
    """qemu-system-arm, arm-none-eabi-gcc or cmake is missing."""


def check_tools() -> None:
    missing = [t for t in (QEMU, CROSS_GCC, "cmake") if shutil.which(t) is None]
    if missing:
        raise ImageUnavailable(
            f"needs {', '.join(missing)} (apt-get install qemu-system-arm "
            "gcc-arm-none-eabi libnewlib-arm-none-eabi cmake)"
        )


def build_image() -> Path:
    """Build (incrementally) ratdrv_bench.elf; its path."""
    check_tools()
    cross_build(BUILD_DIR, [TARGET], "-DRATFW_BUILD_QEMU=ON")
    return BUILD_DIR / "ports" / "qemu-netduinoplus2" / f"{TARGET}.elf"


def run_image(elf: Path) -> str:
    """The image's output (semihosting SYS_WRITE0 lines; QEMU prints them on stderr)."""
    check_tools()
    argv = [*qemu_argv(elf), "-serial", "null", "-icount", "shift=0,sleep=off"]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} exited {proc.returncode}:\n{proc.stderr[-2000:]}")
    return proc.stdout + proc.stderr


def _stats(values: list[int]) -> dict[str, float]:
    s = sorted(values)
    n = len(s)
    p50 = s[n // 2] if n % 2 else (s[n // 2 - 1] + s[n // 2]) / 2
    return {"n": n, "mean": sum(s) / n, "p50": p50, "min": s[0], "max": s[-1]}


def parse(text: str) -> dict[str, Any]:
    """The image's lines -> the counter check, the calibration and per-set-up statistics."""
    check: dict[str, int] = {}
    cal: dict[str, dict[str, int]] = {}
    ticks: dict[str, list[list[int]]] = {}
    bare: dict[str, list[int]] = {}
    init_rc: dict[str, int] = {}
    for line in text.splitlines():
        f = line.split()
        if not f:
            continue
        if f[0] == "check" and len(f) == 4:
            check = {
                "loop_instructions": int(f[1]),
                "measured": int(f[2]),
                "read_overhead": int(f[3]),
            }
        elif f[0] == "cal" and len(f) == 4:
            cal[f[1]] = {"wrapper_bookkeeping": int(f[2]), "null_leaf_window": int(f[3])}
        elif f[0] == "tick" and len(f) == 11:
            ticks.setdefault(f[1], []).append([int(v) for v in f[2:]])
        elif f[0] == "bare" and len(f) == 4:
            bare.setdefault(f[1], []).append(int(f[3]))
        elif f[0] == "done" and len(f) == 3:
            init_rc[f[1]] = init_rc.get(f[1]) or int(f[2])  # the first failure of both runs
    failed = {
        k: v
        for k, v in init_rc.items()
        if v != 0 or k not in ticks or len(bare.get(k, ())) != len(ticks[k])
    }
    if not check or not init_rc or failed or set(cal) != set(LEAVES):
        raise RuntimeError(
            f"the image's output is incomplete or an init failed ({failed}): {text[-1500:]}"
        )
    setups = []
    per_call = [cal[k]["wrapper_bookkeeping"] for k in LEAVES]
    for name, rows in ticks.items():
        # columns: i, drivers out, drivers in, fake, measured out+in, calls per leaf, valid
        drv = [r[1] + r[2] for r in rows]
        calls = [r[5:8] for r in rows]
        # the bare run (the fake straight behind the ops, no wrapper) must measure the wrapped
        # tick less exactly the calibrated bookkeeping of each call
        off = [
            r[4] - b - sum(n * c for n, c in zip(c3, per_call, strict=True))
            for r, b, c3 in zip(rows, bare[name], calls, strict=True)
        ]
        setups.append(
            {
                "feet": name,
                "ticks": len(rows),
                "init_rc": init_rc.get(name),
                "drivers_instructions_per_tick": _stats(drv),
                "output_instructions_per_tick": _stats([r[1] for r in rows]),
                "input_instructions_per_tick": _stats([r[2] for r in rows]),
                "fake_instructions_per_tick": _stats([r[3] for r in rows]),
                "measured_instructions_per_tick": _stats([r[4] for r in rows]),
                "transfers_per_tick": sum(c[0] for c in calls) / len(rows),
                "leaf_calls_per_tick": {
                    k: sum(c[i] for c in calls) / len(rows) for i, k in enumerate(LEAVES)
                },
                "valid_samples": sum(r[8] for r in rows),
                "bare_run_ticks_off_calibration": sum(1 for o in off if o != 0),
                "bare_run_max_abs_off": max(abs(o) for o in off),
                # what TIM2 measured is drivers + fake + the timing wrapper's bookkeeping
                "wrapper_instructions_per_tick": _stats([r[4] - r[1] - r[2] - r[3] for r in rows]),
                "us_at_168mhz_1_cpi": sum(drv) / len(drv) / SYSCLK_HZ * 1e6,
                "share_of_tick_at_1_5_cpi": 1.5 * max(drv) / SYSCLK_HZ / TICK_S,
            }
        )
    return {"counter_check": check, "calibration": cal, "setups": setups}


def measure() -> dict[str, Any] | None:
    """Build and run the image; the record for board.json (None without the tools)."""
    try:
        check_tools()
    except ImageUnavailable:
        return None
    from rat_hil.bench.firmware_footprint import elf_sizes

    elf = build_image()
    out = parse(run_image(elf))
    out["image"] = {"target": f"{TARGET}.elf", **elf_sizes(elf)}
    out["method"] = (
        "QEMU netduinoplus2 -icount shift=0 (1 ns of virtual time per instruction), TIM2 at "
        "1 GHz read around ratboard_output and ratboard_input; TIM2 also read around every "
        "leaf behind the ops table (I2C transfer, delay, GPIO read: the fake chips of "
        "drivers/tests/fake_chips.c), whose windows and the timing wrapper's bookkeeping "
        "(measured against a null leaf) are subtracted"
    )
    out["note"] = (
        "instructions, not cycles: a 168 MHz Cortex-M4 needs about 1.1-1.5 cycles per "
        "instruction plus flash wait states (QEMU has no cycle model). Left out: the I2C "
        "peripheral's own code, waits and interrupts (the leaf; its bus time is the "
        "i2c_*_ms fields) and the ADC's conversion waits (delays); the fake's conversions "
        "finish at once, so each single-shot channel is polled once (a real ADC running "
        "slow can take more polls: the traffic's transfers_per_tick)"
    )
    return out


def main() -> None:
    rec = measure()
    if rec is None:
        sys.exit("drivers_cm4: needs qemu-system-arm, arm-none-eabi-gcc and cmake")
    print(json.dumps(rec, indent=2))


if __name__ == "__main__":
    main()
