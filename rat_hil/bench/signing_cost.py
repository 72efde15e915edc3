"""Cost of MAVLink 2 signing on the firmware's receive path: instructions and time per frame.

    python -m rat_hil.bench.signing_cost [--frames 5000]

Builds firmware/tools/ratfw_signbench (host, Release -O2, the core as the SITL runs it) and runs
it under valgrind's callgrind with collection only inside ratfw_rx(): N RAT_ACTION frames into
an open session, unsigned to an unpaired firmware and signed (SHA-256 over key, header,
payload, CRC and timestamp; timestamp check) to a paired one. Instructions are x86-64
instructions of the host build, not Cortex-M4 cycles (the Cortex-M4F flash and RAM of the
image with signing are in firmware_footprint.md). Also reports the wall time per frame outside
valgrind and the link bytes a signature adds. Writes docs/results/signing_cost.{md,json}.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

from rat_hil.bench.common import write_result

REPO = Path(__file__).resolve().parents[2]
FIRMWARE = REPO / "firmware"
BUILD = FIRMWARE / "build" / "bench-signing"


def build() -> Path:
    import sys

    subprocess.run(
        [
            "cmake",
            "-S",
            str(FIRMWARE),
            "-B",
            str(BUILD),
            "-DCMAKE_BUILD_TYPE=Release",
            "-DRATFW_BUILD_TESTS=OFF",
            "-DRATFW_BUILD_HOST=OFF",
            f"-DPython3_EXECUTABLE={sys.executable}",
        ],
        check=True,
        capture_output=True,
    )
    subprocess.run(
        ["cmake", "--build", str(BUILD), "--target", "ratfw_signbench", "-j", "2"],
        check=True,
        capture_output=True,
    )
    return BUILD / "tools" / "ratfw_signbench"


def callgrind_ir(tool: Path, mode: str, frames: int) -> int:
    """Instructions executed inside ratfw_rx() (and what it calls) for `frames` frames."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "callgrind.out"
        subprocess.run(
            [
                "valgrind",
                "--tool=callgrind",
                "--toggle-collect=ratfw_rx",
                f"--callgrind-out-file={out}",
                str(tool),
                mode,
                str(frames),
            ],
            check=True,
            capture_output=True,
        )
        text = out.read_text()
    m = re.search(r"^(?:summary|totals):\s+(\d+)", text, re.M)
    if m is None:
        raise RuntimeError("no totals in the callgrind output")
    return int(m.group(1))


def wall(tool: Path, mode: str, frames: int, repeats: int = 5) -> dict[str, Any]:
    runs = [
        json.loads(
            subprocess.run(
                [str(tool), mode, str(frames)], check=True, capture_output=True, text=True
            ).stdout
        )
        for _ in range(repeats)
    ]
    best = min(r["ns_per_frame"] for r in runs)
    return {"ns_per_frame_best": round(best, 1), "frame_bytes": runs[0]["frame_bytes"]}


def _row(name: str, r: dict[str, Any]) -> str:
    return (
        f"| {name} | {r['frame_bytes']} | {r['instructions_per_frame']:,} "
        f"| {r['ns_per_frame_best']:,} |"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=5000)
    args = parser.parse_args(argv)
    if shutil.which("valgrind") is None:
        raise SystemExit("valgrind is needed (apt-get install valgrind)")
    tool = build()
    n = args.frames
    res: dict[str, Any] = {"frames": n}
    for mode in ("unsigned", "signed"):
        ir = callgrind_ir(tool, mode, n)
        res[mode] = {"instructions_per_frame": round(ir / n, 1), **wall(tool, mode, n)}
    u, s = res["unsigned"], res["signed"]
    res["signing_instructions_per_frame"] = round(
        s["instructions_per_frame"] - u["instructions_per_frame"], 1
    )
    res["signing_bytes_per_frame"] = s["frame_bytes"] - u["frame_bytes"]
    per_s = 12 * res["signing_instructions_per_frame"] / 1e6
    md = f"""# Cost of MAVLink 2 signing on the firmware's receive path

{n} RAT_ACTION frames into an open session through `ratfw_rx()` (parser, signature check,
session check, the action into the pending slot), host build of the core (x86-64, gcc -O2,
Release), `firmware/tools/ratfw_signbench`. Instructions: valgrind callgrind, collected only
inside `ratfw_rx()`; these are x86-64 instructions, **not** Cortex-M4 cycles. Wall time: best
of 5 runs outside valgrind on this (shared, loaded) machine.

| frames | bytes/frame | instructions/frame | ns/frame (best) |
|---|---|---|---|
{_row("unsigned, unpaired firmware", u)}
{_row("signed (SHA-256 + timestamp), paired", s)}

Signing adds **{res["signing_instructions_per_frame"]:,} instructions** and
**{res["signing_bytes_per_frame"]} bytes** (link id, 48-bit timestamp, 48-bit signature) per host
frame; the SHA-256 runs over {s["frame_bytes"] - 6 + 32} bytes (key, header, payload, CRC,
link id and timestamp: two 64-byte blocks). A robot's host sends about 12 frames per second
(one action per cluster, a heartbeat now and then): {per_s:.2f} million x86-64
instructions per second. On a 168 MHz Cortex-M4 that is of the order of
{100 * 12 * res["signing_instructions_per_frame"] / 168e6:.2f} % of the core if one of its
instructions per x86-64 one is assumed (not measured on the MCU: an estimate). The extra bytes
are {13 * 12} B/s on the link ({100 * 13 * 12 * 10 / 115200:.1f} % of 115200 baud).
"""
    write_result("signing_cost", "python -m rat_hil.bench.signing_cost", res, md)
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
