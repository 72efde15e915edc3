"""The board's I2C traffic per tick, the agreement with Adafruit's drivers, and fault cases:
the C drivers (firmware/drivers, through rat_hil.devices.driver_lib) against the register
models (rat_hil.devices) on the simulated bus.

    python -m rat_hil.bench.board [--ticks 240]
    python -m rat_hil.bench.board --only cortex_m4_instructions   # one section, the rest kept

Traffic: every transfer the C drivers make in a tick (the PCA9685's MODE1 check and its
one burst, the MPU-6050's INT_STATUS, FIFO_COUNT and FIFO read, the foot ADC's
conversions) as the bus counts it: bytes on the wire (address bytes included) and bus time
in SCL periods (9 per byte, 1 per START / repeated START / STOP: rat_hil.devices.bus) at
100 and 400 kHz, beside the ADC's conversion waits and the 60 Hz tick. Reference: the
same registers set and read by Adafruit's CircuitPython PCA9685, MPU6050 and ADS1x15
drivers (the [test] extra) through a busio.I2C adapter. Faults: each case injected into a
running armed board and the state the drivers and the board ended in. Instructions per tick
on the Cortex-M4F: rat_hil.bench.drivers_cm4 (the drivers and the board layer against fake
chips in a bare image on QEMU netduinoplus2, -icount shift=0).
Writes docs/results/board.{md,json}.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from rat_hil.bench.board.cortex_m4 import cortex_m4, cortex_m4_images, cortex_m4_instructions
from rat_hil.bench.board.faults import faults
from rat_hil.bench.board.ports import deploys, linux_jitter
from rat_hil.bench.board.reference import reference
from rat_hil.bench.board.report import markdown
from rat_hil.bench.board.traffic import traffic


def update_section(key: str) -> Path:
    """Re-measure one section of docs/results/board.json and rewrite board.{json,md}; every
    other field, the record's command and date included, stays as the full run wrote it
    (the section carries its own command and date)."""
    import json

    from rat_hil.bench.common import RESULTS_DIR, result_header

    path = RESULTS_DIR / "board.json"
    record = json.loads(path.read_text())
    if key == "cortex_m4_instructions":
        record[key] = cortex_m4_instructions(f"python -m rat_hil.bench.board --only {key}")
    path.write_text(json.dumps(record, indent=2) + "\n")
    md = RESULTS_DIR / "board.md"
    md.write_text(result_header(record) + markdown(record))
    return md


def main(argv: list[str] | None = None) -> None:
    from rat_hil.bench.common import write_result

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=240)
    ap.add_argument("--jitter-s", type=float, default=30.0, help="seconds of the jitter run")
    ap.add_argument(
        "--only",
        choices=["cortex_m4_instructions"],
        help="measure this section alone; the other fields of board.json are kept",
    )
    args = ap.parse_args(argv)
    if args.only:
        print(update_section(args.only))
        return
    try:
        ref: dict[str, Any] | None = reference()
    except ImportError:
        ref = None
    data = {
        "traffic": traffic(args.ticks),
        "reference": ref,
        "faults": faults(),
        "cortex_m4": cortex_m4(),
        "cortex_m4_images": cortex_m4_images(),
        "cortex_m4_instructions": cortex_m4_instructions(),
        "linux_port": [
            linux_jitter("linux-native", args.jitter_s),
            linux_jitter("linux-aarch64", min(args.jitter_s, 10.0)),
        ],
        "deploys": deploys(),
    }
    cmd = "python -m rat_hil.bench.board" + (f" --ticks {args.ticks}" if args.ticks != 240 else "")
    print(write_result("board", cmd, data, markdown(data)))


if __name__ == "__main__":
    main()
