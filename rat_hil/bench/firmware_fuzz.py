"""Fuzzing of the firmware's receive path: long runs, numbers to docs/results/firmware_fuzz.md.

    python -m rat_hil.bench.firmware_fuzz [--inputs 1000000] [--libfuzzer-runs 100000]

Runs the seeded mutation driver firmware/tests/fuzz_rx (firmware/tests/fuzz_common.h: valid
frames mutated by bit flips, random bytes, inserted garbage and start bytes, deletions,
duplications, truncation and splices, fed in random chunks with a tick after each chunk)
under ASan + UBSan (gcc, -fno-sanitize-recover) and without sanitizers (gcc -O2), and the
libFuzzer target fuzz_libfuzzer (clang, ASan + UBSan, empty start corpus). Invariants checked
on every input (abort on violation): no sanitizer report, every byte the firmware sends
parses as valid frames, state, TX ring and parser buffers in range, servo pulses zero or
within the servo's limits, and after the input, once the parser is idle, a good frame is
received. ctest repeats short runs of the same drivers on every test run.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from rat_hil.bench.common import write_result
from rat_hil.native.build import FIRMWARE_DIR, cmake_build

BUILD = FIRMWARE_DIR / "build"
#: the run before the partial-frame timeout, repeated-action drop and autonomous mode
EARLIER = (
    "Earlier libFuzzer run (core at commit 2462d10, before the partial-frame timeout, the "
    "repeated-action drop and autonomous mode): `fuzz_libfuzzer -runs=1000000 -seed=1 "
    "-max_len=4096`, no crash, no invariant violation, 409 edges, 2310 features, 3341 s."
)


def _fuzz_rx(build_dir: Path, inputs: int, seed: int) -> dict[str, Any]:
    exe = build_dir / "tests" / "fuzz_rx"
    t0 = time.monotonic()
    proc = subprocess.run([str(exe), str(inputs), str(seed)], capture_output=True, text=True)
    wall = time.monotonic() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{exe} {inputs} {seed} failed:\n{proc.stdout}\n{proc.stderr[-3000:]}")
    line = proc.stdout.strip().splitlines()[-1]
    nums: dict[str, int] = {}
    for v, k in re.findall(
        r"(\d+) (inputs|bytes|valid frames accepted|parser errors|"
        r"clusters|TX bytes re-parsed|flush bytes)",
        line,
    ):
        nums.setdefault(k, int(v))  # the first: "... inputs/s" comes last
    return {"output": line, "wall_s": round(wall, 1), **nums}


def _libfuzzer(runs: int, seed: int) -> dict[str, Any]:
    build_dir = cmake_build(
        BUILD / "bench-fuzz",
        build_type="Debug",
        sanitize=True,
        targets=("fuzz_libfuzzer",),
        extra=("-DCMAKE_C_COMPILER=clang", "-DRATFW_LIBFUZZER=ON"),
    )
    exe = build_dir / "tests" / "fuzz_libfuzzer"
    with tempfile.TemporaryDirectory() as corpus:
        t0 = time.monotonic()
        proc = subprocess.run(
            [str(exe), f"-runs={runs}", f"-seed={seed}", "-max_len=4096", corpus],
            capture_output=True,
            text=True,
        )
        wall = time.monotonic() - t0
        n_corpus = len(list(Path(corpus).iterdir()))
    if proc.returncode != 0:
        raise RuntimeError(f"{exe} failed:\n{proc.stderr[-4000:]}")
    stats = re.findall(r"cov: (\d+) ft: (\d+) corp: (\d+)", proc.stderr)
    cov, ft, _ = stats[-1] if stats else ("?", "?", "?")
    return {
        "runs": runs,
        "seed": seed,
        "edges": int(cov),
        "features": int(ft),
        "corpus": n_corpus,
        "wall_s": round(wall, 1),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--inputs", type=int, default=1_000_000, help="fuzz_rx inputs per build")
    p.add_argument("--seed-asan", type=int, default=20240613)
    p.add_argument("--seed-release", type=int, default=7)
    p.add_argument("--libfuzzer-runs", type=int, default=100_000, help="0: skip libFuzzer")
    args = p.parse_args(argv)

    asan = cmake_build(
        BUILD / "bench-asan", build_type="Debug", sanitize=True, targets=("fuzz_rx",)
    )
    release = cmake_build(BUILD / "bench-release", build_type="Release", targets=("fuzz_rx",))
    rows: list[dict[str, Any]] = []
    r = _fuzz_rx(asan, args.inputs, args.seed_asan)
    rows.append(
        {"driver": f"fuzz_rx {args.inputs} {args.seed_asan}", "build": "gcc -O0, ASan + UBSan", **r}
    )
    r = _fuzz_rx(release, args.inputs, args.seed_release)
    rows.append({"driver": f"fuzz_rx {args.inputs} {args.seed_release}", "build": "gcc -O2", **r})
    lib = None
    if args.libfuzzer_runs > 0 and shutil.which("clang"):
        lib = _libfuzzer(args.libfuzzer_runs, 1)

    md = [
        "# Fuzzing the firmware's receive path",
        "",
        "Drivers: `firmware/tests/fuzz_rx.c` (seeded mutations of valid frames, any compiler) "
        "and `firmware/tests/fuzz_libfuzzer.c` (libFuzzer), both on `fuzz_common.h`: every "
        "input is fed in random chunks with a firmware tick after each chunk (so the "
        "partial-frame timeout, lockstep/free-running timing and the watchdog run too), with "
        "the invariants of docs/protocol.md section 10 checked on every input. All runs "
        "below held every invariant (a violation aborts the run).",
        "",
        "| driver | build | inputs | bytes fed | valid frames | parser errors | clusters "
        "| firmware TX re-parsed | wall |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        md.append(
            f"| `{row['driver']}` | {row['build']} | {row.get('inputs', 0):,} | "
            f"{row.get('bytes', 0) / 1e6:.0f} MB | {row.get('valid frames accepted', 0):,} | "
            f"{row.get('parser errors', 0):,} | {row.get('clusters', 0):,} | "
            f"{row.get('TX bytes re-parsed', 0) / 1e6:.0f} MB | {row['wall_s']} s |"
        )
    if lib is not None:
        md += [
            "",
            f"libFuzzer (clang, ASan + UBSan, empty start corpus, inputs up to 4 KiB): "
            f"`fuzz_libfuzzer -runs={lib['runs']} -seed={lib['seed']} -max_len=4096 CORPUS`: "
            f"no crash, no invariant violation; coverage {lib['edges']} edges, "
            f"{lib['features']} features, corpus {lib['corpus']} inputs; {lib['wall_s']} s.",
        ]
    md += [
        "",
        EARLIER,
        "",
        "Commands (what this script runs):",
        "",
        "    cmake --preset host-asan && cmake --build --preset host-asan --target fuzz_rx",
        f"    firmware/build/host-asan/tests/fuzz_rx {args.inputs} {args.seed_asan}",
        "    cmake --preset host-release && cmake --build --preset host-release --target fuzz_rx",
        f"    firmware/build/host-release/tests/fuzz_rx {args.inputs} {args.seed_release}",
        "    cmake --preset host-fuzz && cmake --build --preset host-fuzz --target fuzz_libfuzzer",
        f"    firmware/build/host-fuzz/tests/fuzz_libfuzzer -runs={args.libfuzzer_runs} -seed=1 "
        "-max_len=4096 CORPUS_DIR",
        "",
        "ctest's short runs (`fuzz_rx_short`, `fuzz_rx_short_seed2`: 20000 inputs each; "
        "`fuzz_libfuzzer_short`: 20000 runs with the host-fuzz preset) repeat this on every "
        "test run.",
    ]
    cmd = "python -m rat_hil.bench.firmware_fuzz" + "".join(
        f" {a}" for a in (argv if argv is not None else sys.argv[1:])
    )
    path = write_result(
        "firmware_fuzz", cmd, {"fuzz_rx": rows, "libfuzzer": lib}, "\n".join(md) + "\n"
    )
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
