"""The estimator's cost (a part of `python -m rat_hil.bench.estimator`): instructions per tick
on the host under valgrind (a C driver replaying a trace through ratfw_estimator.c) and the
Cortex-M4F footprint of ratfw_estimator.c (flash, the state's RAM)."""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
CORE = REPO / "firmware" / "core"
M4_FLAGS = [
    "-mcpu=cortex-m4",
    "-mthumb",
    "-mfpu=fpv4-sp-d16",
    "-mfloat-abi=hard",
    "-Os",
    "-ffunction-sections",
    "-fdata-sections",
    "-ffp-contract=off",
    "-std=c99",
]

DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "ratfw/ratfw_estimator.h"
/* replays a trace (float32 records: acc 3, gyro 3, angles 8, contacts as float) */
int main(int argc, char **argv)
{
    FILE *f = fopen(argv[1], "rb");
    float rec[15];
    ratfw_est_t e;
    ratfw_est_out_t o;
    double sink = 0.0;
    long n = 0;
    (void)argc;
    ratfw_est_init(&e, 60.0f);
    while (fread(rec, sizeof rec, 1, f) == 1) {
        ratfw_est_step(&e, rec, rec + 3, (uint8_t)rec[14], rec + 6, &o);
        sink += (double)o.vel[0];
        n++;
    }
    fclose(f);
    printf("%ld %g\n", n, sink);
    return 0;
}
"""


def host_instructions(trace: Any) -> dict[str, Any] | None:
    """Instructions per ratfw_est_step call (callgrind, x86-64, gcc -O2)."""
    if shutil.which("valgrind") is None or shutil.which("cc") is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        bits = trace.contact @ (1 << np.arange(4))
        recs = np.hstack([trace.acc, trace.gyro, trace.angles, bits[:, None]]).astype(np.float32)
        recs.tofile(d / "trace.bin")
        (d / "drv.c").write_text(DRIVER)
        exe = d / "drv"
        subprocess.run(
            [
                "cc",
                "-O2",
                "-ffp-contract=off",
                "-std=c99",
                f"-I{CORE / 'include'}",
                str(d / "drv.c"),
                str(CORE / "src" / "ratfw_estimator.c"),
                str(CORE / "src" / "ratfw_servo.c"),  # ratfw_fnv1a, the leg table's hash
                "-lm",
                "-o",
                str(exe),
            ],
            check=True,
        )
        out = d / "cg.out"
        subprocess.run(
            [
                "valgrind",
                "--tool=callgrind",
                f"--callgrind-out-file={out}",
                "--toggle-collect=ratfw_est_step",
                str(exe),
                str(d / "trace.bin"),
            ],
            check=True,
            capture_output=True,
        )
        text = out.read_text()
        total = sum(int(x) for x in re.findall(r"^summary:\s+(\d+)", text, re.M))
        return {
            "instructions_per_tick": round(total / len(recs)),
            "ticks": len(recs),
            "tool": "valgrind callgrind, x86-64, cc -O2",
        }


def m4_footprint() -> dict[str, Any] | None:
    if shutil.which("arm-none-eabi-gcc") is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        obj = Path(tmp) / "est.o"
        subprocess.run(
            [
                "arm-none-eabi-gcc",
                *M4_FLAGS,
                f"-I{CORE / 'include'}",
                "-c",
                str(CORE / "src" / "ratfw_estimator.c"),
                "-o",
                str(obj),
            ],
            check=True,
        )
        size = subprocess.run(
            ["arm-none-eabi-size", "-A", str(obj)], check=True, capture_output=True, text=True
        ).stdout
        flash = sum(
            int(m.group(2)) for m in re.finditer(r"^(\.text\S*|\.rodata\S*)\s+(\d+)", size, re.M)
        )
        probe = Path(tmp) / "probe.c"
        probe.write_text(
            '#include "ratfw/ratfw_estimator.h"\nchar size_of_est[sizeof(ratfw_est_t)];\n'
        )
        subprocess.run(
            [
                "arm-none-eabi-gcc",
                *M4_FLAGS,
                f"-I{CORE / 'include'}",
                "-c",
                str(probe),
                "-o",
                str(Path(tmp) / "probe.o"),
            ],
            check=True,
        )
        nm = subprocess.run(
            ["arm-none-eabi-nm", "-S", str(Path(tmp) / "probe.o")],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        ram = int(re.search(r"^\S+\s+(\S+)\s+\w\s+size_of_est", nm, re.M).group(1), 16)
        ver = subprocess.run(
            ["arm-none-eabi-gcc", "--version"], capture_output=True, text=True
        ).stdout.splitlines()[0]
        return {
            "flash_bytes": flash,
            "ram_bytes_state": ram,
            "compiler": ver,
            "flags": " ".join(M4_FLAGS),
        }


# ---- policies -----------------------------------------------------------------------------------
