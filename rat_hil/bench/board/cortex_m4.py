"""The drivers on the Cortex-M4F: flash and RAM per driver object (`cortex_m4`), the
Cortex-M port's image with and without them (`cortex_m4_images`), and their instructions per
tick on QEMU (`cortex_m4_instructions`, rat_hil.bench.drivers_cm4)."""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

from rat_hil.native.build import BUILD_ROOT, cross_build

CM4_BUILD = BUILD_ROOT / "bench-board-cm4"
_SIZES_C = """#include "ratdrv/ratdrv_board.h"
#include <stdint.h>
extern const uint32_t ratdrv_arm_sizes[7];
const uint32_t ratdrv_arm_sizes[7] = {sizeof(ratdrv_i2c_t), sizeof(ratdrv_pca9685_t),
    sizeof(ratdrv_mpu6050_t), sizeof(ratdrv_ads1x15_t), sizeof(ratdrv_gpio_feet_t),
    sizeof(ratdrv_board_t), sizeof(ratdrv_board_sample_t)};
"""
_STATE_NAMES = ("i2c", "pca9685", "mpu6050", "ads1x15", "gpio_feet", "board", "board_sample")


def cortex_m4() -> dict[str, Any] | None:
    """Flash and static RAM per driver object and the caller-owned state's sizes, built by
    the firmware's CMake with its Cortex-M4F toolchain file (MinSizeRel, the core's flags);
    None without arm-none-eabi-gcc."""
    import json
    import shlex

    tools = {t: shutil.which(f"arm-none-eabi-{t}") for t in ("gcc", "size", "objcopy")}
    if any(v is None for v in tools.values()):
        return None
    cross_build(CM4_BUILD, ["ratdrv"])
    out: dict[str, Any] = {"objects": {}}
    for obj in sorted((CM4_BUILD / "drivers").rglob("ratdrv_*.c.obj")):
        cols = (
            subprocess.run([tools["size"], str(obj)], check=True, capture_output=True, text=True)
            .stdout.splitlines()[1]
            .split()
        )
        text, data, bss = (int(c) for c in cols[:3])
        name = obj.name.removesuffix(".c.obj")
        out["objects"][name] = {"flash_bytes": text + data, "static_ram_bytes": data + bss}
    # the state sizes: sizes.c compiled with the very command CMake uses for the drivers
    commands = json.loads((CM4_BUILD / "compile_commands.json").read_text())
    (entry,) = [c for c in commands if c["file"].endswith("drivers/src/ratdrv_i2c.c")]
    argv = shlex.split(entry["command"])
    out["flags"] = " ".join(
        dict.fromkeys(a for a in argv[1:] if a.startswith(("-m", "-O", "-std", "-f", "-W")))
    )
    with tempfile.TemporaryDirectory() as tmp:
        src, obj, blob = (Path(tmp) / n for n in ("sizes.c", "sizes.o", "sizes.bin"))
        src.write_text(_SIZES_C)
        cmd, skip = [], False
        for a in argv:
            if skip:
                skip = False
                continue
            if a in ("-o", "-c", "-MF", "-MT"):
                skip = True
                continue
            if a.endswith("ratdrv_i2c.c") or a.startswith("-MD"):
                continue
            cmd.append(a)
        subprocess.run(
            [*cmd, "-c", str(src), "-o", str(obj)],
            check=True,
            capture_output=True,
            cwd=entry["directory"],
        )
        subprocess.run(
            [
                tools["objcopy"],
                "-O",
                "binary",
                "-j",
                ".rodata.ratdrv_arm_sizes",
                str(obj),
                str(blob),
            ],
            check=True,
            capture_output=True,
        )
        raw = blob.read_bytes()
    out["state_bytes"] = {
        n: int.from_bytes(raw[4 * i : 4 * i + 4], "little") for i, n in enumerate(_STATE_NAMES)
    }
    out["flash_bytes_total"] = sum(o["flash_bytes"] for o in out["objects"].values())
    out["static_ram_bytes_total"] = sum(o["static_ram_bytes"] for o in out["objects"].values())
    st = out["state_bytes"]
    # one board: the bus handle, the three drivers on it and the board
    out["caller_ram_bytes_board_with_adc"] = sum(
        st[k] for k in ("i2c", "pca9685", "mpu6050", "ads1x15", "board")
    )
    return out


def cortex_m4_images() -> dict[str, Any] | None:
    """ports/cortex-m's image with the drivers behind its board hooks (ratfw_cm4_drivers.elf)
    beside the one without (ratfw_cm4.elf), the same build (MinSizeRel, both links)."""

    size = shutil.which("arm-none-eabi-size")
    if size is None:
        return None
    build = BUILD_ROOT / "bench-board-cm4-images"
    cross_build(build, ["ratfw_cm4", "ratfw_cm4_drivers"], "-DRATFW_BUILD_CORTEX_M=ON")
    out: dict[str, Any] = {}
    for name in ("ratfw_cm4", "ratfw_cm4_drivers"):
        elf = build / "ports" / "cortex-m" / f"{name}.elf"
        cols = (
            subprocess.run([size, str(elf)], check=True, capture_output=True, text=True)
            .stdout.splitlines()[1]
            .split()
        )
        text, data, bss = (int(c) for c in cols[:3])
        out[name] = {"flash_bytes": text + data, "static_ram_bytes": data + bss}
    out["drivers_flash_bytes"] = (
        out["ratfw_cm4_drivers"]["flash_bytes"] - out["ratfw_cm4"]["flash_bytes"]
    )
    out["drivers_static_ram_bytes"] = (
        out["ratfw_cm4_drivers"]["static_ram_bytes"] - out["ratfw_cm4"]["static_ram_bytes"]
    )
    return out


def cortex_m4_instructions(command: str = "python -m rat_hil.bench.board") -> dict[str, Any] | None:
    """The drivers' instructions per tick on the Cortex-M4F (rat_hil.bench.drivers_cm4);
    None without qemu-system-arm / arm-none-eabi-gcc."""
    from datetime import UTC, datetime

    from rat_hil.bench import drivers_cm4

    rec = drivers_cm4.measure()
    if rec is None:
        return None
    return {"command": command, "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"), **rec}
