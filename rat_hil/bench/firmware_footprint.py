"""Flash, RAM and stack of the firmware image on a Cortex-M4F (firmware/ports/cortex-m).

    python -m rat_hil.bench.firmware_footprint [--policy POLICY.onnx] [--no-policy]

Builds the `cortex-m4` image with arm-none-eabi-gcc (-mcpu=cortex-m4 -mthumb
-mfpu=fpv4-sp-d16 -mfloat-abi=hard -Os, -ffunction-sections + --gc-sections, newlib nano):
the core with each choice of host links (RATFW_LINKS: MAVLink + CAN, MAVLink only, CAN only)
and the core (both links) with an on-board policy (default: the shipped plane policy,
translated with rat_hil.policy.to_c). Reports the image's flash (.isr_vector + .text/.rodata +
.data initialisers) and static RAM (.data + .bss) from `arm-none-eabi-size`, per module from
the linker map, sizeof(ratfw_t) on the target, and the worst-case stack from GCC's
-fstack-usage / -fcallgraph-info call graphs (main's deepest path plus the deepest interrupt
entry point and the exception frame). Writes docs/results/firmware_footprint.{md,json}.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from rat_hil.bench.common import write_result
from rat_hil.native.build import ARM_TOOLCHAIN_FILE, CROSS_GCC

REPO = Path(__file__).resolve().parents[2]
FIRMWARE = REPO / "firmware"
#: the ports/cortex-m entry points that a board's interrupt handlers call (an image has those
#: of its links)
ISR_ENTRIES = (
    "ratfw_port_uart_rx_isr",
    "ratfw_port_uart_tx_isr",
    "ratfw_port_timer_isr",
    "ratfw_port_can_rx_isr",
    "ratfw_port_can_tx_isr",
)
#: Cortex-M4F exception entry with the FPU context (lazy stacking reserves it): 26 words
EXCEPTION_FRAME = 104


def _run(cmd: list[str]) -> str:
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}")
    return proc.stdout


#: RATFW_LINKS of the images: both host links (board_link_can picks one at boot), or one
BOTH_LINKS = "mavlink;can"


def build(build_dir: Path, policy_dir: Path | None = None, links: str = BOTH_LINKS) -> Path:
    """Configure and build ratfw_cm4.elf (fresh) with the host links `links` (RATFW_LINKS);
    returns its path."""
    if shutil.which(CROSS_GCC) is None:
        raise RuntimeError(f"{CROSS_GCC} not found (apt-get install gcc-arm-none-eabi)")
    shutil.rmtree(build_dir, ignore_errors=True)
    cmd = [
        "cmake",
        "-S",
        str(FIRMWARE),
        "-B",
        str(build_dir),
        "--toolchain",
        str(ARM_TOOLCHAIN_FILE),
        "-DCMAKE_BUILD_TYPE=MinSizeRel",
        "-DRATFW_BUILD_TESTS=OFF",
        "-DRATFW_BUILD_HOST=OFF",
        "-DRATFW_BUILD_CORTEX_M=ON",
        "-DRATFW_STACK_USAGE=ON",
        f"-DRATFW_LINKS={links}",
        f"-DPython3_EXECUTABLE={sys.executable}",
    ]
    if policy_dir is not None:
        cmd += ["-DRATFW_WITH_POLICY=ON", f"-DRATFW_POLICY_DIR={policy_dir}"]
    _run(cmd)
    _run(["cmake", "--build", str(build_dir), "--target", "ratfw_cm4", "--parallel"])
    return build_dir / "ports" / "cortex-m" / "ratfw_cm4.elf"


def elf_sizes(elf: Path) -> dict[str, int]:
    out = _run(["arm-none-eabi-size", "-A", str(elf)])
    sec = {m.group(1): int(m.group(2)) for m in re.finditer(r"^(\.\S+)\s+(\d+)", out, re.M)}
    flash_code = sum(v for k, v in sec.items() if k in (".isr_vector", ".text", ".ARM.exidx"))
    data, bss = sec.get(".data", 0), sec.get(".bss", 0)
    return {
        "flash": flash_code + data,
        "code_rodata": flash_code,
        "data": data,
        "bss": bss,
        "ram_static": data + bss,
        "stack_reserve": sec.get(".stack_reserve", 0),
    }


def symbol_size(elf: Path, name: str) -> int | None:
    out = _run(["arm-none-eabi-nm", "-S", str(elf)])
    m = re.search(rf"^[0-9a-f]+ ([0-9a-f]+) \w {re.escape(name)}$", out, re.M)
    return int(m.group(1), 16) if m else None


def _module(path: str) -> str:
    """A readable module name for an input file of the linker map."""
    m = re.search(r"\(([^)]+)\)$", path)
    member = m.group(1) if m else None
    base = Path(path.split("(")[0]).name
    if base.startswith("libc"):
        return "newlib libc"
    if base.startswith("libm"):
        return "newlib libm"
    if base.startswith("libgcc") or base.startswith("libnosys"):
        return "libgcc"
    name = (member or base).removesuffix(".obj").removesuffix(".o")
    if "ratfw_policy" in path or name == "policy.c":
        return f"policy/{name}"
    if "cortex-m" in path or "ratfw_cm4" in path:
        return f"ports/cortex-m/{name}"
    return f"core/{name}"


def map_by_module(map_file: Path) -> dict[str, dict[str, int]]:
    """Flash and RAM bytes per module from the kept input sections of the linker map."""
    text = map_file.read_text()
    text = text[text.index("Linker script and memory map") :]
    pat = re.compile(
        r"^ (\.[\w.$-]+|COMMON)\s*\n?\s+0x([0-9a-f]+)\s+0x([0-9a-f]+)\s+(\S[^\n]*)$", re.M
    )
    out: dict[str, dict[str, int]] = {}
    for m in pat.finditer(text):
        section, size, path = m.group(1), int(m.group(3), 16), m.group(4).strip()
        if size == 0 or section.startswith((".debug", ".comment", ".ARM.attributes")):
            continue
        row = out.setdefault(_module(path), {"flash": 0, "ram": 0})
        if section.startswith((".bss", "COMMON")):
            row["ram"] += size
        elif section.startswith(".data"):
            row["flash"] += size
            row["ram"] += size
        else:
            row["flash"] += size
    return dict(sorted(out.items(), key=lambda kv: -kv[1]["flash"]))


def call_graph(build_dir: Path) -> tuple[dict[str, int], dict[str, set[str]], dict[str, str]]:
    """Stack frame per function and call edges from every .ci file (GCC -fcallgraph-info=su)."""
    frames: dict[str, int] = {}
    edges: dict[str, set[str]] = {}
    qualifiers: dict[str, str] = {}
    for ci in build_dir.rglob("*.ci"):
        text = ci.read_text()
        nodes = r'node: \{ title: "([^"]+)" label: "[^"]*\\n(\d+) bytes \((\w+)'
        for m in re.finditer(nodes, text):
            frames[m.group(1)] = int(m.group(2))
            qualifiers[m.group(1)] = m.group(3)
        for m in re.finditer(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"', text):
            edges.setdefault(m.group(1), set()).add(m.group(2))
    # weak functions are named like static ones ("file:name"); calls name them plainly
    by_name: dict[str, list[str]] = {}
    for title in frames:
        if ":" in title:
            by_name.setdefault(title.rsplit(":", 1)[1], []).append(title)
    for callees in edges.values():
        for name in [c for c in callees if c not in frames and len(by_name.get(c, ())) == 1]:
            callees.discard(name)
            callees.add(by_name[name][0])
    # a call through a pointer: the core calls its transport through the link-ops table;
    # each core function's pointer calls go to the slots it names, in the table of every
    # transport built into the image (RATFW_LINKS: one with no function in the graph is not)
    built = [
        tb for tb in link_ops_tables() if any(fn in frames or fn in by_name for fn in tb.values())
    ]
    slots = core_slot_calls(built)
    for caller, callees in edges.items():
        if INDIRECT not in callees:
            continue
        name = caller.rsplit(":", 1)[-1]
        if name in slots:
            callees.discard(INDIRECT)
            for fn in slots[name]:
                callees.update([fn] if fn in frames else by_name.get(fn, [fn]))
    return frames, edges, qualifiers


#: GCC's call-graph node of a call through a function pointer
INDIRECT = "__indirect_call"
_SRC = FIRMWARE / "core" / "src"


def core_sources() -> list[Path]:
    """The core's own files (firmware/core/src/ratfw*.c and its private header), without the
    transports (ratfw_link_*.c)."""
    files = [p for p in sorted(_SRC.glob("ratfw*.c")) if not p.name.startswith("ratfw_link_")]
    return [*files, _SRC / "ratfw_internal.h"]


def link_ops_tables() -> list[dict[str, str]]:
    """Every transport's link-ops table: slot -> function (the positional initialisers of
    `const ratfw_link_ops_t` in firmware/core/src/ratfw_link_*.c, in the struct's order)."""
    api = (_SRC / "ratfw_link_api.h").read_text()
    struct = api[api.index("struct ratfw_link_ops {") :]
    fields = re.findall(r"\(\s*\*\s*(\w+)\s*\)", struct[: struct.index("}")])
    tables = []
    for src in sorted(_SRC.glob("ratfw_link_*.c")):
        for body in re.findall(r"const ratfw_link_ops_t \w+ = \{([^}]*)\}", src.read_text()):
            tables.append(dict(zip(fields, re.findall(r"[A-Za-z_]\w*", body), strict=True)))
    return tables


def core_slot_calls(tables: list[dict[str, str]] | None = None) -> dict[str, set[str]]:
    """For each function of the core that calls `fw->link_ops->SLOT(...)`: the functions those
    slots hold in any of the transports' tables (default: all, link_ops_tables())."""
    text = "\n".join(p.read_text() for p in core_sources())
    if tables is None:
        tables = link_ops_tables()
    # a function: its name before "(" at the start of a line, its body up to a "}" line
    bodies = {
        m.group(1): m.group(2)
        for m in re.finditer(
            r"^[A-Za-z_][\w \*]*?\b(\w+)\([^;{]*\)\s*\{(.*?)^\}", text, re.M | re.S
        )
    }
    used = {fn: set(re.findall(r"link_ops->(\w+)\s*\(", body)) for fn, body in bodies.items()}
    # GCC inlines the small static senders, so a caller's own node makes their pointer
    # calls: give each function the slots of the core functions it calls, transitively
    callees = {
        fn: {c for c in re.findall(r"\b(\w+)\s*\(", body) if c in bodies and c != fn}
        for fn, body in bodies.items()
    }
    changed = True
    while changed:
        changed = False
        for fn in bodies:
            more = set().union(*(used[c] for c in callees[fn])) - used[fn]
            if more:
                used[fn] |= more
                changed = True
    return {fn: {t[slot] for t in tables for slot in slots} for fn, slots in used.items() if slots}


def worst_path(
    root: str, frames: dict[str, int], edges: dict[str, set[str]]
) -> tuple[int, list[str], set[str]]:
    """Deepest stack from root: (bytes, path, callees without a frame: library functions)."""
    unknown: set[str] = set()
    memo: dict[str, tuple[int, list[str]]] = {}

    def visit(fn: str, active: tuple[str, ...]) -> tuple[int, list[str], bool]:
        """(bytes, path, whether a table function was skipped as already on the path)."""
        if fn in memo:
            return (*memo[fn], False)
        if fn in active:
            raise RuntimeError(f"recursion through {fn}: no static stack bound")
        own = frames.get(fn)
        if own is None:
            unknown.add(fn.split(":")[-1])
            own = 0
        best: tuple[int, list[str]] = (0, [])
        skipped = False
        for callee in edges.get(fn, ()):
            b, p, s = visit(callee, (*active, fn))
            skipped |= s
            best = max(best, (b, p), key=lambda t: t[0])
        result = (own + best[0], [fn.split(":")[-1], *best[1]])
        if not skipped:
            memo[fn] = result
        return (*result, skipped)

    total, path, _ = visit(root, ())
    return total, path, unknown


def stack(build_dir: Path) -> dict[str, Any]:
    frames, edges, qualifiers = call_graph(build_dir)
    main_bytes, main_path, unknown = worst_path("main", frames, edges)
    isr = []
    for entry in [e for e in ISR_ENTRIES if e in frames]:
        b, p, u = worst_path(entry, frames, edges)
        isr.append((b, p))
        unknown |= u
    isr_bytes, isr_path = max(isr)
    not_static = sorted(fn for fn, q in qualifiers.items() if q != "static")
    return {
        "main": main_bytes,
        "main_path": main_path,
        "isr": isr_bytes,
        "isr_path": isr_path,
        "exception_frame": EXCEPTION_FRAME,
        "worst": main_bytes + isr_bytes + EXCEPTION_FRAME,
        "unmeasured_callees": sorted(unknown),
        "not_static": not_static,
        "unresolved_pointer_calls": sorted(
            c.rsplit(":", 1)[-1] for c, v in edges.items() if INDIRECT in v
        ),
    }


#: the images without a policy: name, RATFW_LINKS, build directory under firmware/build
LINK_IMAGES = (
    ("core + port, MAVLink + CAN", BOTH_LINKS, "cortex-m4"),
    ("core + port, MAVLink only", "mavlink", "cortex-m4-mavlink"),
    ("core + port, CAN only", "can", "cortex-m4-can"),
)


def measure(build_dir: Path, policy_dir: Path | None, links: str = BOTH_LINKS) -> dict[str, Any]:
    elf = build(build_dir, policy_dir, links)
    return {
        "links": links.split(";"),
        "sizes": elf_sizes(elf),
        "ratfw_t": symbol_size(elf, "g_fw"),
        "modules": map_by_module(elf.with_suffix(".map")),
        "stack": stack(build_dir),
    }


def _markdown(results: dict[str, Any], policy: str | None) -> str:
    lines = [
        "# Firmware footprint on a Cortex-M4F",
        "",
        "`firmware/ports/cortex-m` (minimal port: UART or CAN rings, frame hook, main loop, "
        "the calibration record in flash, startup, weak board stubs; no vendor HAL), "
        "arm-none-eabi-gcc "
        "`-mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard -Os -ffunction-sections "
        "-fdata-sections`, `--gc-sections`, newlib nano, the firmware's warning set and "
        "`-ffp-contract=off`. Flash = vector table + code + read-only data + .data "
        "initialisers; static RAM = .data + .bss (the firmware state `ratfw_t` with its 2 KiB "
        "TX ring, the port's 2 KiB RX and 1 KiB TX rings); the 4 KiB stack reserve of the "
        "linker script is extra. The host links are a build choice, `-DRATFW_LINKS=` "
        '`"mavlink;can"` (the default: `board_link_can()` picks one at boot), `mavlink` or '
        "`can` (a board with one host link). Build: `cmake --preset cortex-m4 && cmake "
        "--build --preset cortex-m4` (one link: add `-DRATFW_LINKS=mavlink`; with a policy: "
        "`-DRATFW_WITH_POLICY=ON -DRATFW_POLICY_DIR=DIR`). Limits checked by "
        "tests/test_firmware_core.py: a single-link image < 32 KiB flash (a small MCU), the "
        "both-links image < 48 KiB; static RAM < 16 KiB.",
        "",
        "| image | links | flash | static RAM | sizeof(ratfw_t) "
        "| worst stack (main + ISR + frame) |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in results.items():
        s, st = r["sizes"], r["stack"]
        lines.append(
            f"| {name} | {' + '.join(r['links'])} | {s['flash']:,} B | {s['ram_static']:,} B | "
            f"{r['ratfw_t']:,} B | "
            f"{st['worst']} B ({st['main']} + {st['isr']} + {st['exception_frame']}) |"
        )
    for name, r in results.items():
        lines += ["", f"## {name}: per module", "", "| module | flash | RAM |", "|---|---|---|"]
        for mod, row in r["modules"].items():
            lines.append(f"| {mod} | {row['flash']:,} B | {row['ram']:,} B |")
        st = r["stack"]
        lines += [
            "",
            "(main.c's RAM is the firmware state `g_fw`, a `ratfw_t`, and the rings.)",
            "",
            f"Deepest stack path from main ({st['main']} B): "
            + " -> ".join(st["main_path"])
            + f"; deepest interrupt entry ({st['isr']} B): "
            + " -> ".join(st["isr_path"])
            + ". Callees without a frame in the call graph, counted as 0 B: "
            + (", ".join(st["unmeasured_callees"]) or "none")
            + " (newlib leaf functions"
            + (
                " and `__indirect_call`, the pointer calls left in "
                + ", ".join(st["unresolved_pointer_calls"])
                + ": MAVLink's accept_unsigned_callback, never set"
                if st["unresolved_pointer_calls"]
                else ""
            )
            + "). The core's calls through the link-ops table (`fw->link_ops->SLOT`) count as "
            "the deepest of that slot's functions in the table of every transport in the "
            "image.",
        ]
        if st["not_static"]:
            lines.append("Functions with a dynamic frame: " + ", ".join(st["not_static"]) + ".")
    if policy:
        lines += ["", f"Policy: `{policy}` (rat_hil.policy.to_c, own tanh without libm)."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument(
        "--policy",
        type=Path,
        help="ONNX policy for the on-board image (default: the shipped plane policy)",
    )
    p.add_argument("--no-policy", action="store_true", help="only the core image")
    args = p.parse_args(argv)
    results: dict[str, Any] = {}
    root = FIRMWARE / "build"
    for name, links, sub in LINK_IMAGES:
        results[name] = measure(root / sub, None, links)
    policy = None
    if not args.no_policy:
        from rat_hil.policies import shipped_policy

        onnx = args.policy or shipped_policy("plane")
        if onnx is not None:
            from rat_hil.policy.to_c import onnx_to_c

            resolved = Path(onnx).resolve()
            policy = str(resolved.relative_to(REPO) if resolved.is_relative_to(REPO) else onnx)
            with tempfile.TemporaryDirectory() as tmp:
                onnx_to_c(onnx, tmp)
                results["core + port + on-board policy, MAVLink + CAN"] = measure(
                    root / "cortex-m4-policy", Path(tmp)
                )
    command = "python -m rat_hil.bench.firmware_footprint" + (
        f" --policy {args.policy}" if args.policy else ""
    )
    path = write_result(
        "firmware_footprint",
        command,
        {"images": results, "policy": policy},
        _markdown(results, policy),
    )
    for name, r in results.items():
        s = r["sizes"]
        print(
            f"{name}: flash {s['flash']} B, static RAM {s['ram_static']} B, "
            f"stack {r['stack']['worst']} B"
        )
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
